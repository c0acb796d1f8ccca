//! What the library-level training tests share: a silent progress sink, a tiny synthetic run and
//! the network of its last checkpoint.

use std::path::Path;

use burn::backend::{Autodiff, NdArray};
use burn::prelude::*;
use omnitrack_model::omnitrack::OmniTrack;
use omnitrack_model::preset::Preset;
use omnitrack_train::checkpoint;
use omnitrack_train::config::{Budget, DataSource, TrainConfig};
use omnitrack_train::log::ValidationMetrics;
use omnitrack_train::optim::TrainOptimizer;
use omnitrack_train::step::ClipStats;
use omnitrack_train::trainer::{Progress, Trainer};

pub type B = Autodiff<NdArray<f32>>;

/// Reports nothing, and fails the test on any notice (none is expected of these runs).
pub struct Silent;

impl Progress for Silent {
    fn step(&mut self, _: u64, _: u64, _: &ClipStats) {}
    fn validated(&mut self, _: u64, _: &ValidationMetrics) {}
    fn note(&mut self, message: &str) {
        panic!("unexpected notice: {message}");
    }
}

/// The tiny preset for `steps` steps on one synthetic training sequence of 12 frames, no
/// validation, one data worker.
pub fn tiny_config(steps: u64) -> TrainConfig {
    let mut c = TrainConfig::for_preset(Preset::Tiny);
    c.budget = Budget::Steps(steps);
    c.data = DataSource::Synthetic {
        train: 1,
        val: 0,
        frames: 12,
        seed: omnitrack_data::synth::DEFAULT_SEED,
    };
    c.workers = 1;
    c
}

/// Trains `config` in `dir` and returns the network of its last checkpoint.
pub fn trained(config: &TrainConfig, dir: &Path) -> OmniTrack<B> {
    let device = Default::default();
    Trainer::<B>::new(config.clone(), dir, false, device)
        .unwrap()
        .run(&mut Silent)
        .unwrap();
    let model = config.model.init::<B>(&device).unwrap();
    let loaded =
        checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(dir, &model, &device).unwrap();
    model.load_record(loaded.model)
}
