//! A run's last checkpoint holds BatchNorm statistics re-estimated on training frames
//! (`bn_calibration_frames`), not the running averages of its last steps.

use std::path::Path;

use burn::backend::{Autodiff, NdArray};
use burn::prelude::*;
use omnitrack_model::backbone::ResNet;
use omnitrack_model::backbone::precise_stats::recalibrate;
use omnitrack_model::omnitrack::OmniTrack;
use omnitrack_model::preset::Preset;
use omnitrack_train::checkpoint;
use omnitrack_train::config::{Budget, DataSource, TrainConfig};
use omnitrack_train::data::RunData;
use omnitrack_train::log::ValidationMetrics;
use omnitrack_train::optim::TrainOptimizer;
use omnitrack_train::step::{ClipStats, image_tensor};
use omnitrack_train::trainer::{Progress, Trainer};

type B = Autodiff<NdArray<f32>>;

const FRAMES: usize = 6;

struct Silent;

impl Progress for Silent {
    fn step(&mut self, _: u64, _: u64, _: &ClipStats) {}
    fn validated(&mut self, _: u64, _: &ValidationMetrics) {}
    fn note(&mut self, message: &str) {
        panic!("unexpected notice: {message}");
    }
}

fn config(calibration_frames: usize) -> TrainConfig {
    let mut c = TrainConfig::for_preset(Preset::Tiny);
    c.budget = Budget::Steps(3);
    c.data = DataSource::Synthetic {
        train: 1,
        val: 0,
        frames: 12,
        seed: omnitrack_data::synth::DEFAULT_SEED,
    };
    c.workers = 1;
    c.bn_calibration_frames = calibration_frames;
    c
}

/// Trains `config` in `dir` and returns the network of its last checkpoint.
fn trained(config: &TrainConfig, dir: &Path) -> OmniTrack<B> {
    let device = Default::default();
    Trainer::<B>::new(config.clone(), dir, false, device)
        .unwrap()
        .run(&mut Silent)
        .unwrap();
    let loaded = checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(dir, &device).unwrap();
    config
        .model
        .init::<B>(&device)
        .unwrap()
        .load_record(loaded.model)
}

/// Every running mean and variance of the backbone, concatenated.
fn statistics(net: &mut ResNet<B>) -> Vec<f32> {
    net.norms_mut()
        .flat_map(|bn| [bn.running_mean.value_sync(), bn.running_var.value_sync()])
        .flat_map(|t| t.into_data().to_vec::<f32>().unwrap())
        .collect()
}

/// The backbone's statistics after re-estimating them on the run's calibration frames.
fn recalibrated(mut model: OmniTrack<B>, config: &TrainConfig, dir: &Path) -> Vec<f32> {
    let data = RunData::prepare(&config.data, dir).unwrap();
    let clip = config.clip_config();
    let (h, w) = (clip.input_height, clip.input_width);
    let frames = data
        .calibration_frames(FRAMES, &clip)
        .map(|f| image_tensor::<B>(&f.unwrap(), h, w, &Default::default()).unwrap());
    assert_eq!(recalibrate(&mut model.backbone, frames), FRAMES);
    statistics(&mut model.backbone)
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_last_checkpoint_holds_recalibrated_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let config = config(FRAMES);
    let mut model = trained(&config, dir.path());
    let saved = statistics(&mut model.backbone);
    let again = recalibrated(model, &config, dir.path());
    assert!(max_difference(&saved, &again) < 1e-4);
}

#[test]
fn without_recalibration_the_checkpoint_keeps_the_running_averages() {
    let dir = tempfile::tempdir().unwrap();
    let config = config(0);
    let mut model = trained(&config, dir.path());
    let saved = statistics(&mut model.backbone);
    let estimated = recalibrated(model, &config, dir.path());
    assert!(max_difference(&saved, &estimated) > 1e-2);
}
