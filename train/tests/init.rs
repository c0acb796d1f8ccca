//! A run started from a checkpoint's network (`TrainConfig::init`, `train --init`) begins with
//! exactly its weights, and one with another architecture is refused before anything is written.

mod common;

use std::path::Path;

use common::{B, flatten, tiny_config, trained};
use omnitrack_train::TrainError;
use omnitrack_train::config::TrainConfig;
use omnitrack_train::trainer::Trainer;

/// A tiny run of `steps` steps from `seed`, without BatchNorm re-estimation (which would
/// change the statistics of the saved network).
fn config(steps: u64, seed: u64) -> TrainConfig {
    let mut c = tiny_config(steps);
    c.seed = seed;
    c.bn_calibration_frames = 0;
    c
}

/// Runs `config` in `dir` and returns the weights of its last checkpoint.
fn trained_weights(config: &TrainConfig, dir: &Path) -> Vec<f32> {
    flatten(&trained(config, dir))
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
