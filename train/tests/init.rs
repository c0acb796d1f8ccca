//! A run started from a checkpoint's network (`TrainConfig::init`, `train --init`) begins with
//! exactly its weights, and one with another architecture is refused before anything is written.

use std::path::Path;

use burn::backend::{Autodiff, NdArray};
use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use omnitrack_model::omnitrack::OmniTrack;
use omnitrack_model::preset::Preset;
use omnitrack_train::TrainError;
use omnitrack_train::checkpoint;
use omnitrack_train::config::{Budget, DataSource, TrainConfig};
use omnitrack_train::log::ValidationMetrics;
use omnitrack_train::optim::TrainOptimizer;
use omnitrack_train::step::ClipStats;
use omnitrack_train::trainer::{Progress, Trainer};

type B = Autodiff<NdArray<f32>>;

struct Silent;

impl Progress for Silent {
    fn step(&mut self, _: u64, _: u64, _: &ClipStats) {}
    fn validated(&mut self, _: u64, _: &ValidationMetrics) {}
    fn note(&mut self, message: &str) {
        panic!("unexpected notice: {message}");
    }
}

/// A tiny run of `steps` steps from `seed`, without BatchNorm re-estimation (which would
/// change the statistics of the saved network).
fn config(steps: u64, seed: u64) -> TrainConfig {
    let mut c = TrainConfig::for_preset(Preset::Tiny);
    c.budget = Budget::Steps(steps);
    c.seed = seed;
    c.data = DataSource::Synthetic {
        train: 1,
        val: 0,
        frames: 12,
        seed: omnitrack_data::synth::DEFAULT_SEED,
    };
    c.workers = 1;
    c.bn_calibration_frames = 0;
    c
}

/// Every float parameter and statistic of a network, concatenated.
struct Flatten(Vec<f32>);

impl ModuleVisitor<B> for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        self.0
            .extend(param.val().into_data().to_vec::<f32>().unwrap());
    }
}

/// Runs `config` in `dir` and returns the weights of its last checkpoint.
fn trained_weights(config: &TrainConfig, dir: &Path) -> Vec<f32> {
    let device = Default::default();
    Trainer::<B>::new(config.clone(), dir, false, device)
        .unwrap()
        .run(&mut Silent)
        .unwrap();
    let loaded = checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(dir, &device).unwrap();
    let model = config
        .model
        .init::<B>(&device)
        .unwrap()
        .load_record(loaded.model);
    let mut all = Flatten(Vec::new());
    model.visit(&mut all);
    all.0
}

#[test]
fn a_run_from_a_checkpoint_starts_with_its_network() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source");
    let trained = trained_weights(&config(2, 7), &source);

    // Zero steps: the run's only checkpoint is the network it started from.
    let mut from = config(0, 8);
    from.init = Some(source.join("checkpoint"));
    assert_eq!(trained_weights(&from, &dir.path().join("from")), trained);

    let fresh = trained_weights(&config(0, 8), &dir.path().join("fresh"));
    assert_ne!(
        fresh, trained,
        "another seed must give another initialisation"
    );
}

#[test]
fn another_architecture_is_refused_before_the_run_folder_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source");
    trained_weights(&config(1, 7), &source);

    let mut other = config(1, 7);
    other.model.use_dssm = false;
    other.init = Some(source.join("checkpoint"));
    let target = dir.path().join("other");
    let err = Trainer::<B>::new(other, &target, false, Default::default())
        .err()
        .expect("a network of another architecture must be refused");
    assert!(matches!(err, TrainError::InvalidInput(_)), "{err}");
    assert!(err.to_string().contains("differs from this run's"), "{err}");
    assert!(!target.exists());
}
