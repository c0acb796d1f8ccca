//! Where DynamicSSM blocks sit on the backbone's multi-scale features (Table 7): on any
//! non-empty subset of S3, S4, S5; the paper's default is S4 only.

use std::fmt;
use std::str::FromStr;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::dynamic_ssm::{DynamicSsm, DynamicSsmConfig};
use crate::error::ModelError;
use crate::ops::TrackerBackend;

/// The stage names, in the order of the levels.
const STAGES: [&str; 3] = ["s3", "s4", "s5"];

/// Which of S3, S4, S5 carry a DynamicSSM block; never none. Written as the list of stage
/// names (`["s3", "s4"]`), read as such or as `s3,s4` ([`FromStr`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "Vec<String>", into = "Vec<String>")]
pub struct DssmLevels([bool; 3]);

impl DssmLevels {
    /// The paper's default: S4 only.
    pub const S4: Self = Self([false, true, false]);

    /// The levels that are on, or an error when none is.
    pub fn new(levels: [bool; 3]) -> Result<Self, ModelError> {
        match levels.iter().any(|&on| on) {
            true => Ok(Self(levels)),
            false => Err(ModelError::InvalidConfig(
                "the DynamicSSM placement names no stage: give one or more of s3, s4, s5".into(),
            )),
        }
    }

    /// Whether S3, S4, S5 carry a block.
    pub fn levels(self) -> [bool; 3] {
        self.0
    }
}

impl Default for DssmLevels {
    fn default() -> Self {
        Self::S4
    }
}

impl FromStr for DssmLevels {
    type Err = ModelError;

    /// Parses comma-separated stage names, such as `s3,s5` (case-insensitive).
    fn from_str(s: &str) -> Result<Self, ModelError> {
        let mut levels = [false; 3];
        for name in s.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let level = STAGES
                .iter()
                .position(|stage| stage.eq_ignore_ascii_case(name))
                .ok_or_else(|| ModelError::UnknownStage(name.to_string()))?;
            levels[level] = true;
        }
        Self::new(levels)
    }
}

impl TryFrom<Vec<String>> for DssmLevels {
    type Error = ModelError;

    fn try_from(names: Vec<String>) -> Result<Self, ModelError> {
        names.join(",").parse()
    }
}

impl From<DssmLevels> for Vec<String> {
    fn from(levels: DssmLevels) -> Self {
        STAGES
            .iter()
            .zip(levels.0)
            .filter(|(_, on)| *on)
            .map(|(name, _)| name.to_string())
            .collect()
    }
}

impl fmt::Display for DssmLevels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&Vec::<String>::from(*self).join(","))
    }
}

/// Configuration of the DynamicSSM blocks of a network.
#[derive(Config, Debug)]
pub(crate) struct DynamicSsmPlacementConfig {
    /// Channels of S3, S4, S5.
    pub channels: [usize; 3],
    /// Which of S3, S4, S5 get a block.
    #[config(default = "DssmLevels::S4")]
    pub levels: DssmLevels,
    /// The block's stages and S6 sizes; its `channels` is replaced by each level's width.
    pub block: DynamicSsmConfig,
}

impl DynamicSsmPlacementConfig {
    /// One block per selected level, `None` for the others, in the order S3, S4, S5.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> [Option<DynamicSsm<B>>; 3] {
        std::array::from_fn(|i| {
            self.levels.0[i].then(|| {
                DynamicSsmConfig {
                    channels: self.channels[i],
                    ..self.block.clone()
                }
                .init(device)
            })
        })
    }
}

/// Runs each level through its block, if it has one.
///
/// # Shapes
/// - `features` and output: `[S3, S4, S5]`, level `i` `[batch, channels[i], height_i, width_i]`
pub(crate) fn apply_placed<B: TrackerBackend>(
    blocks: [&Option<DynamicSsm<B>>; 3],
    features: [Tensor<B, 4>; 3],
) -> [Tensor<B, 4>; 3] {
    let mut blocks = blocks.into_iter();
    features.map(|f| match blocks.next() {
        Some(Some(block)) => block.forward(f),
        _ => f,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dssm::dynamic_ssm::tests::{GradientAudit, wake_predictors};
    use burn::backend::{Autodiff, NdArray};
    use burn::module::Module;
    use burn::tensor::Distribution;

    type A = Autodiff<NdArray>;

    #[test]
    fn every_placement_keeps_shapes_and_trains_its_blocks() {
        let dev = Default::default();
        let channels = [4, 6, 8];
        let sizes = [(8, 12), (4, 6), (2, 3)];
        for mask in 1..8usize {
            let levels = [mask & 1 != 0, mask & 2 != 0, mask & 4 != 0];
            let block = DynamicSsmConfig::new(0).with_d_state(2);
            let placed = DynamicSsmPlacementConfig::new(channels, block)
                .with_levels(DssmLevels::new(levels).unwrap())
                .init::<A>(&dev)
                .map(|b| b.map(wake_predictors));
            let features = [0, 1, 2].map(|i| {
                let (h, w) = sizes[i];
                Tensor::<A, 4>::random([1, channels[i], h, w], Distribution::Normal(0.0, 1.0), &dev)
            });
            let [s3, s4, s5] = &placed;
            let out = apply_placed([s3, s4, s5], features.clone());
            let mut loss = Tensor::<A, 1>::zeros([1], &dev);
            for i in 0..3 {
                assert_eq!(out[i].dims(), features[i].dims());
                let same: f32 = (out[i].clone() - features[i].clone())
                    .abs()
                    .max()
                    .into_scalar();
                assert_eq!(same == 0.0, !levels[i], "level {i} of {levels:?}");
                loss = loss + out[i].clone().powf_scalar(2.0).sum().reshape([1]);
            }
            let grads = loss.backward();
            for block in placed.iter().flatten() {
                let mut audit = GradientAudit::<A>::new(&grads);
                block.visit(&mut audit);
                assert!(audit.missing.is_empty(), "{levels:?}: {:?}", audit.missing);
                assert!(audit.total > 0);
            }
        }
    }

    #[test]
    fn stage_lists_parse_in_any_order_and_case_and_are_saved_as_names() {
        let levels: DssmLevels = "S5, s3".parse().unwrap();
        assert_eq!(levels.levels(), [true, false, true]);
        assert_eq!(levels.to_string(), "s3,s5");
        let config =
            DynamicSsmPlacementConfig::new([1, 2, 3], DynamicSsmConfig::new(0)).with_levels(levels);
        let json = config.to_string();
        let compact: String = json.split_whitespace().collect();
        assert!(compact.contains(r#""levels":["s3","s5"]"#), "{json}");
        let read = DynamicSsmPlacementConfig::load_binary(json.as_bytes()).unwrap();
        assert_eq!(read.levels, levels);
        assert_eq!("s4".parse::<DssmLevels>().unwrap(), DssmLevels::S4);
    }

    #[test]
    fn an_unknown_or_empty_stage_list_is_refused() {
        let err = "s4,s6".parse::<DssmLevels>().unwrap_err();
        assert!(
            matches!(&err, ModelError::UnknownStage(s) if s == "s6"),
            "{err}"
        );
        for empty in ["", ",", " "] {
            let err = empty.parse::<DssmLevels>().unwrap_err();
            assert!(
                err.to_string().contains("names no stage"),
                "{empty:?}: {err}"
            );
        }
        let none = r#"{"channels":[1,2,3],"levels":[],"block":{"channels":0,"dconv":true,"ssm":true,"fusion":true,"d_state":16,"expand":2}}"#;
        assert!(DynamicSsmPlacementConfig::load_binary(none.as_bytes()).is_err());
        assert!(DssmLevels::new([false; 3]).is_err());
    }
}
