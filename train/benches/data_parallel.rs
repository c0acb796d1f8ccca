//! Optimizer steps per second with 1 and with N devices (`train --devices`), each device
//! training one clip per step, on the binaries' backend (Flex on the CPU; wgpu or CUDA with
//! the `train/wgpu` or `train/cuda` feature, where the devices are GPUs). The time of a step is
//! the `seconds` column of `train.csv` (clip loading, forward, backward, all-reduce and the
//! update; no checkpoint or validation); the first step is left out.
//!
//! ```text
//! cargo bench -p train --bench data_parallel                        # tiny, 1 and 2 devices
//! cargo bench -p train --bench data_parallel -- --preset small --devices 2 --steps 8
//! ```

use std::path::Path;

use burn::backend::Autodiff;
use omnitrack_data::synth::StyleChoice;
use omnitrack_infer::network::{GPU_BACKEND, InferBackend};
use omnitrack_model::Preset;
use omnitrack_train::ValidationReport;
use omnitrack_train::config::{Budget, DataSource, SyntheticData, TrainConfig};
use omnitrack_train::devices::DeviceSpec;
use omnitrack_train::step::ClipStats;
use omnitrack_train::trainer::{Progress, Trainer};

type B = Autodiff<InferBackend>;

struct Quiet;

impl Progress for Quiet {
    fn step(&mut self, _: u64, _: u64, _: &ClipStats) {}
    fn validated(&mut self, _: u64, _: &ValidationReport) {}
    fn note(&mut self, _: &str) {}
}

/// Mean seconds per step over steps 2.. of a run of `steps + 1` steps on `devices` devices.
fn seconds_per_step(preset: Preset, devices: usize, steps: u64, dir: &Path) -> Result<f64, String> {
    let mut config = TrainConfig::for_preset(preset);
    config.budget = Budget::Steps(steps + 1);
    config.devices = devices;
    config.bn_calibration_frames = 0;
    config.checkpoint_every = steps + 1;
    config.data = DataSource::Synthetic(SyntheticData {
        train: 2,
        val: 0,
        frames: 30,
        seed: omnitrack_data::synth::DEFAULT_SEED,
        heldout: 0,
        style: StyleChoice::Classic,
        classic_share: 0.0,
    });
    let list = DeviceSpec::Count(devices)
        .devices::<B>(GPU_BACKEND)
        .map_err(|e| e.to_string())?;
    Trainer::<B>::on_devices(config, dir, false, list)
        .and_then(|t| t.run(&mut Quiet))
        .map_err(|e| e.to_string())?;
    let log = dir.join("train.csv");
    let mut reader = csv::Reader::from_path(&log).map_err(|e| format!("{}: {e}", log.display()))?;
    let column = reader
        .headers()
        .map_err(|e| e.to_string())?
        .iter()
        .position(|h| h == "seconds")
        .ok_or("train.csv has no seconds column")?;
    let seconds: Vec<f64> = reader
        .records()
        .skip(1)
        .filter_map(|r| r.ok()?.get(column)?.parse().ok())
        .collect();
    Ok(seconds.iter().sum::<f64>() / seconds.len().max(1) as f64)
}

fn main() {
    let mut preset = Preset::Tiny;
    let mut devices = 2;
    let mut steps = 6;
    // `cargo bench` passes `--bench` to every bench binary.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    for pair in args.chunks(2) {
        match (pair[0].as_str(), pair.get(1)) {
            ("--preset", Some(p)) => preset = p.parse().unwrap_or_else(|e| fail(&format!("{e}"))),
            ("--devices", Some(n)) => {
                devices = n
                    .parse()
                    .unwrap_or_else(|_| fail("--devices needs a number"))
            }
            ("--steps", Some(n)) => {
                steps = n.parse().unwrap_or_else(|_| fail("--steps needs a number"))
            }
            (other, _) => fail(&format!("unknown argument {other}")),
        }
    }
    let backend = GPU_BACKEND.unwrap_or("flex (CPU)");
    let dir = tempfile::tempdir().unwrap_or_else(|e| fail(&e.to_string()));
    let mut baseline = None;
    for n in [1, devices.max(2)] {
        let s = seconds_per_step(preset, n, steps.max(1), &dir.path().join(format!("d{n}")))
            .unwrap_or_else(|e| fail(&e));
        let clips = n as f64 / s;
        let ratio = clips / *baseline.get_or_insert(clips);
        println!(
            "{preset:>5} on {backend}, {n} device(s): {s:.3} s per step, {:.2} steps/s, \
             {clips:.2} clips/s ({ratio:.2}x the clips/s of 1 device)",
            1.0 / s
        );
    }
}

fn fail(message: &str) -> ! {
    eprintln!("error: {message}");
    std::process::exit(1);
}
