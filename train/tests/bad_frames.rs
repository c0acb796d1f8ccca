//! Bad training data: a frame that cannot be read stops the run with a checkpoint of the steps
//! done, and the run resumes from there, leaving such clips out with `skip_bad_frames`; training
//! sequences with no box are refused before anything is written.

mod common;

use common::{B, Notes, on_disk, synthetic_on_disk, tiny_config};
use omnitrack_train::TrainError;
use omnitrack_train::checkpoint::{CHECKPOINT_DIR, STATE_FILE, read_state};
use omnitrack_train::config::Budget;
use omnitrack_train::trainer::Trainer;

#[test]
fn an_unreadable_frame_stops_the_run_with_its_steps_saved_and_it_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    // Two training sequences, the first with no readable image, and one to validate on.
    let names = synthetic_on_disk(&data, 3, 6);
    for entry in std::fs::read_dir(data.join(&names[0]).join("img1")).unwrap() {
        std::fs::write(entry.unwrap().path(), b"not an image").unwrap();
    }
    let mut config = tiny_config(40);
    config.data = on_disk(&data, &names[2]);
    // No checkpoint on the way: what the failed run leaves is its own save.
    config.checkpoint_every = 1000;
    config.bn_calibration_frames = 0;

    let device = Default::default();
    let err = Trainer::<B>::new(config.clone(), &run, false, device)
        .unwrap()
        .run(&mut Notes::default())
        .unwrap_err();
    let TrainError::UnreadableFrame { step, .. } = &err else {
        panic!("{err}");
    };
    let msg = err.to_string();
    assert!(
        msg.contains(&names[0]) && msg.contains("--skip-bad-frames"),
        "{msg}"
    );
    assert!(
        *step > 0,
        "the first clip already met the broken sequence; pick another seed"
    );
    let saved = read_state(&run.join(CHECKPOINT_DIR).join(STATE_FILE)).unwrap();
    assert_eq!(saved.step, *step);

    config.skip_bad_frames = true;
    config.budget = Budget::Steps(step + 4);
    let mut notes = Notes::default();
    let summary = Trainer::<B>::new(config, &run, true, device)
        .unwrap()
        .run(&mut notes)
        .unwrap();
    assert_eq!(summary.steps, step + 4);
    assert!(summary.unreadable_clips > 0);
    assert!(
        notes
            .0
            .iter()
            .any(|n| n.contains("left out") && n.contains(&names[0])),
        "{:?}",
        notes.0
    );
}

#[test]
fn training_data_without_a_box_is_refused_and_leaves_no_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    let names = synthetic_on_disk(&data, 2, 4);
    std::fs::write(data.join(&names[0]).join("gt/gt.txt"), "").unwrap();
    let mut config = tiny_config(4);
    config.data = on_disk(&data, &names[1]);

    let Err(err) = Trainer::<B>::new(config, &run, false, Default::default()) else {
        panic!("a run on training sequences without a box started");
    };
    let msg = err.to_string();
    assert!(
        msg.contains(&data.display().to_string()) && msg.contains("no ground-truth box"),
        "{msg}"
    );
    assert!(!run.exists(), "the refused run left {}", run.display());
}
