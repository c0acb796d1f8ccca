//! A run's last checkpoint holds BatchNorm statistics re-estimated on training frames
//! (`bn_calibration_frames`), not the running averages of its last steps.

mod common;

use std::path::Path;

use common::{B, Notes, max_difference, on_disk, synthetic_on_disk, tiny_config, trained};
use omnitrack_model::OmniTrack;
use omnitrack_model::ResNet;
use omnitrack_model::recalibrate;
use omnitrack_train::RunData;
use omnitrack_train::config::TrainConfig;
use omnitrack_train::step::image_tensor;
use omnitrack_train::trainer::Trainer;

const FRAMES: usize = 6;

fn config(calibration_frames: usize) -> TrainConfig {
    let mut c = tiny_config(3);
    c.bn_calibration_frames = calibration_frames;
    c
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
    let data = RunData::prepare(&config.data, false, false, dir).unwrap();
    let clip = config.clip_config();
    let (h, w) = (clip.input_height, clip.input_width);
    let frames = data
        .calibration_frames(FRAMES, &clip)
        .map(|f| image_tensor::<B>(&f.unwrap(), h, w, &Default::default()).unwrap());
    assert_eq!(recalibrate(&mut model.backbone, frames), FRAMES);
    statistics(&mut model.backbone)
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

#[test]
fn a_frame_that_cannot_be_read_is_left_out_of_the_calibration_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let names = synthetic_on_disk(&data, 2, FRAMES);
    let broken = data.join(&names[0]).join("img1/000003.jpg");
    std::fs::write(&broken, b"not an image").unwrap();
    let mut config = config(FRAMES);
    config.data = on_disk(&data, &names[1]);
    config.skip_bad_frames = true;
    let mut notes = Notes::default();
    Trainer::<B>::new(config, &dir.path().join("run"), false, Default::default())
        .unwrap()
        .run(&mut notes)
        .unwrap();
    let calibration: Vec<_> = notes.0.iter().filter(|n| n.contains("BatchNorm")).collect();
    assert!(!calibration.is_empty(), "{:?}", notes.0);
    for n in calibration {
        let expected = format!("re-estimated on {} frames; 1 that could not", FRAMES - 1);
        assert!(n.contains(&expected) && n.contains("000003.jpg"), "{n}");
    }
}
