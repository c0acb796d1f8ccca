//! What the library-level training tests share: progress sinks, a tiny synthetic run, synthetic
//! data on disk and the network of a run's last checkpoint.
#![allow(dead_code, reason = "each test file uses a part of it")]

use std::path::Path;

use burn::backend::{Autodiff, NdArray};
use burn::module::{ModuleVisitor, Param};
use burn::prelude::*;
use omnitrack_data::synth::StyleChoice;
use omnitrack_data::synth::{DEFAULT_SEED, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_model::OmniTrack;
use omnitrack_model::Preset;
use omnitrack_train::ValidationReport;
use omnitrack_train::checkpoint;
use omnitrack_train::config::{Budget, DataSource, SyntheticData, TrainConfig};
use omnitrack_train::optim::TrainOptimizer;
use omnitrack_train::step::ClipStats;
use omnitrack_train::trainer::{Progress, Trainer};

pub type B = Autodiff<NdArray<f32>>;

/// Reports nothing, and fails the test on any notice (none is expected of these runs).
pub struct Silent;

impl Progress for Silent {
    fn step(&mut self, _: u64, _: u64, _: &ClipStats) {}
    fn validated(&mut self, _: u64, _: &ValidationReport) {}
    fn note(&mut self, message: &str) {
        panic!("unexpected notice: {message}");
    }
}

/// Keeps every notice, for the tests that expect some.
#[derive(Default)]
pub struct Notes(pub Vec<String>);

impl Progress for Notes {
    fn step(&mut self, _: u64, _: u64, _: &ClipStats) {}
    fn validated(&mut self, _: u64, _: &ValidationReport) {}
    fn note(&mut self, message: &str) {
        self.0.push(message.to_string());
    }
}

/// Writes `n` synthetic training-split sequences of `frames` frames under `root` in the
/// MOTChallenge layout; returns their names.
pub fn synthetic_on_disk(root: &Path, n: u32, frames: usize) -> Vec<String> {
    let synth = SynthConfig {
        frames,
        ..SynthConfig::default()
    };
    (0..n)
        .map(|i| {
            let s = SynthSequence::for_split(&synth, DEFAULT_SEED, SynthSplit::Train, i).unwrap();
            s.write_mot(&root.join(s.name()), &|_| {}).unwrap();
            s.name().to_string()
        })
        .collect()
}

/// The MOTChallenge data set at `root`, validated on the sequence `val`.
pub fn on_disk(root: &Path, val: &str) -> DataSource {
    DataSource::Dir {
        path: root.to_path_buf(),
        format: "mot".into(),
        val: vec![val.to_string()],
    }
}

/// The tiny preset for `steps` steps on one synthetic training sequence of 12 frames, no
/// validation, one data worker.
pub fn tiny_config(steps: u64) -> TrainConfig {
    let mut c = TrainConfig::for_preset(Preset::Tiny);
    c.budget = Budget::Steps(steps);
    c.data = DataSource::Synthetic(SyntheticData {
        train: 1,
        val: 0,
        frames: 12,
        seed: omnitrack_data::synth::DEFAULT_SEED,
        heldout: 0,
        style: StyleChoice::Classic,
        classic_share: 0.0,
    });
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
    load_network(config, dir)
}

/// The network of the last checkpoint of `config`'s run in `dir`.
pub fn load_network(config: &TrainConfig, dir: &Path) -> OmniTrack<B> {
    let device = Default::default();
    let model = config.model.init::<B>(&device).unwrap();
    let loaded =
        checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(dir, &model, &device).unwrap();
    model.load_record(loaded.model)
}

/// The float parameters (and statistics, unless `trainable_only`) of a module, concatenated.
struct Flatten {
    values: Vec<f32>,
    trainable_only: bool,
}

impl ModuleVisitor<B> for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let value = param.val();
        if !self.trainable_only || value.is_require_grad() {
            self.values
                .extend(value.into_data().to_vec::<f32>().unwrap());
        }
    }
}

fn flattened<M: Module<B>>(module: &M, trainable_only: bool) -> Vec<f32> {
    let mut all = Flatten {
        values: Vec::new(),
        trainable_only,
    };
    module.visit(&mut all);
    all.values
}

/// Every float parameter and statistic of `module`, in visiting order.
pub fn flatten<M: Module<B>>(module: &M) -> Vec<f32> {
    flattened(module, false)
}

/// Every trainable parameter of `module` (no BatchNorm statistics), in visiting order.
pub fn flatten_trainable<M: Module<B>>(module: &M) -> Vec<f32> {
    flattened(module, true)
}

/// The largest absolute difference between two equally long vectors.
pub fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
