//! Data-parallel training against gradient accumulation: two CPU devices, each training one
//! of a step's two clips, take the same three steps as one device accumulating both clips.

mod common;

use std::path::Path;

use common::{B, Silent, flatten, flatten_trainable, load_network, max_difference, tiny_config};
use omnitrack_train::config::TrainConfig;
use omnitrack_train::trainer::Trainer;

/// The tiny network's trainable parameters, and all of its values, after three steps of
/// `devices × grad_accum` clips each.
fn three_steps(dir: &Path, devices: usize, grad_accum: usize) -> (Vec<f32>, Vec<f32>) {
    let config = TrainConfig {
        devices,
        grad_accum,
        bn_calibration_frames: 0,
        ..tiny_config(3)
    };
    let device = Default::default();
    Trainer::<B>::on_devices(config.clone(), dir, false, vec![device; devices])
        .unwrap()
        .run(&mut Silent)
        .unwrap();
    let network = load_network(&config, dir);
    (flatten_trainable(&network), flatten(&network))
}

#[test]
fn two_devices_take_the_steps_of_one_device_accumulating_two_clips() {
    let dir = tempfile::tempdir().unwrap();
    let parallel = three_steps(&dir.path().join("parallel"), 2, 1);
    let accumulated = three_steps(&dir.path().join("accumulated"), 1, 2);
    let single = three_steps(&dir.path().join("single"), 1, 1);
    // BatchNorm's running statistics are not gradients: with two devices only the first
    // device's clip updates them (parallel.rs), so they are left out of the comparison.
    assert!(
        parallel.0.len() < parallel.1.len(),
        "no statistics were left out"
    );
    let difference = max_difference(&parallel.0, &accumulated.0);
    assert!(
        difference <= 1e-5,
        "parameters differ by up to {difference}"
    );
    // Two clips per step is a different run from one: the comparison above can fail. (Three
    // AdamW steps at the warm-up's learning rate move a parameter by a few 1e-4 at most.)
    let apart = max_difference(&accumulated.0, &single.0);
    assert!(
        apart > 1e-4,
        "one clip per step gave the same network ({apart})"
    );
}

#[test]
fn a_zero_accumulation_or_a_wrong_device_count_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let zero = TrainConfig {
        grad_accum: 0,
        ..tiny_config(1)
    };
    let out = dir.path().join("zero");
    let err = Trainer::<B>::new(zero, &out, false, Default::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("--grad-accum"), "{err}");
    assert!(!out.exists());
    let two = TrainConfig {
        devices: 2,
        ..tiny_config(1)
    };
    let err = Trainer::<B>::new(two, &dir.path().join("two"), false, Default::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("2 training devices"), "{err}");
}
