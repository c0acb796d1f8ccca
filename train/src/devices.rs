//! Which devices a run trains on (`train --devices`): a count or a list of device indices,
//! checked against what the backend has.

use std::str::FromStr;

use burn::prelude::DeviceOps;
use burn::tensor::backend::{Backend, DeviceId};

use crate::TrainError;

/// The devices a run asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceSpec {
    /// The first N devices; on the CPU, N training threads on the one CPU device.
    Count(usize),
    /// These device indices of a GPU backend, the first holding the network.
    List(Vec<usize>),
}

impl FromStr for DeviceSpec {
    type Err = String;

    /// `N` (at least 1) or a comma-separated list of distinct indices such as `0,2`.
    fn from_str(s: &str) -> Result<Self, String> {
        let number = |part: &str| {
            part.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{part}` is not a device count or index"))
        };
        if !s.contains(',') {
            return match number(s)? {
                0 => Err("at least one device".to_string()),
                n => Ok(Self::Count(n)),
            };
        }
        let list = s.split(',').map(number).collect::<Result<Vec<_>, _>>()?;
        for (i, index) in list.iter().enumerate() {
            if list[..i].contains(index) {
                return Err(format!("device {index} is listed twice"));
            }
        }
        Ok(Self::List(list))
    }
}

impl DeviceSpec {
    /// The devices of backend `B`. `gpu` names a GPU backend (`wgpu`, `cuda`), `None` the CPU:
    /// there a count is a number of threads on the CPU device, at most one per core, and a list
    /// is refused. On a GPU backend every index must exist; one device is the backend's default
    /// device, as without the flag.
    pub fn devices<B: Backend>(&self, gpu: Option<&str>) -> Result<Vec<B::Device>, TrainError> {
        let Some(backend) = gpu else {
            return self.cpu_devices::<B>();
        };
        let indices = match self {
            Self::Count(1) => return Ok(vec![B::Device::default()]),
            Self::Count(n) => (0..*n).collect(),
            Self::List(list) => list.clone(),
        };
        // Type 0: discrete GPUs on wgpu, the devices of CUDA.
        let available = B::device_count(0);
        match indices.iter().find(|&&i| i >= available) {
            Some(missing) => Err(TrainError::InvalidInput(format!(
                "--devices: the {backend} backend has {available} device(s); device {missing} \
                 does not exist"
            ))),
            None => Ok(indices
                .into_iter()
                .map(|i| B::Device::from_id(DeviceId::new(0, i as u16)))
                .collect()),
        }
    }

    fn cpu_devices<B: Backend>(&self) -> Result<Vec<B::Device>, TrainError> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        match self {
            Self::List(_) => Err(TrainError::InvalidInput(
                "--devices: the CPU backend has one device; give a count (--devices N trains \
                 on N threads of it)"
                    .to_string(),
            )),
            Self::Count(n) if *n > cores => Err(TrainError::InvalidInput(format!(
                "--devices {n}: this machine has {cores} CPU core(s), one per training thread"
            ))),
            Self::Count(n) => Ok(vec![B::Device::default(); *n]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    #[test]
    fn counts_and_lists_parse_and_nonsense_is_refused() {
        assert_eq!("2".parse(), Ok(DeviceSpec::Count(2)));
        assert_eq!("0,2".parse(), Ok(DeviceSpec::List(vec![0, 2])));
        for bad in ["0", "x", "1,1", "0,", "-1"] {
            assert!(bad.parse::<DeviceSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn the_cpu_takes_a_count_up_to_its_cores_and_no_list() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let one = DeviceSpec::Count(1).devices::<NdArray>(None).unwrap();
        assert_eq!(one.len(), 1);
        let err = DeviceSpec::Count(cores + 1)
            .devices::<NdArray>(None)
            .unwrap_err();
        assert!(err.to_string().contains("CPU core"), "{err}");
        let err = DeviceSpec::List(vec![0, 1])
            .devices::<NdArray>(None)
            .unwrap_err();
        assert!(err.to_string().contains("one device"), "{err}");
    }
}
