//! A resumed run with a new budget: the schedule is fitted to the new total (the decay ends at
//! the new end, a finished warm-up is not repeated), the progress shows that total, and the
//! summary counts the whole run and the part since the resume.

mod common;

use std::path::Path;

use common::{B, tiny_config};
use omnitrack_train::Schedule;
use omnitrack_train::checkpoint::{self, CHECKPOINT_DIR, STATE_FILE};
use omnitrack_train::config::{Budget, TrainConfig};
use omnitrack_train::step::ClipStats;
use omnitrack_train::trainer::{Progress, RunSummary, Trainer};
use omnitrack_train::{LogTable, ValidationReport};

/// Keeps the `(step, total)` of every step.
#[derive(Default)]
struct Totals(Vec<(u64, u64)>);

impl Progress for Totals {
    fn step(&mut self, step: u64, total: u64, _: &ClipStats) {
        self.0.push((step, total));
    }
    fn validated(&mut self, _: u64, _: &ValidationReport) {}
    fn note(&mut self, message: &str) {
        panic!("unexpected notice: {message}");
    }
}

fn run(config: &TrainConfig, dir: &Path, resume: bool) -> (RunSummary, Totals) {
    let mut totals = Totals::default();
    let summary = Trainer::<B>::new(config.clone(), dir, resume, Default::default())
        .unwrap()
        .run(&mut totals)
        .unwrap();
    (summary, totals)
}

/// The learning rate of every step in the run's training log.
fn logged_rates(dir: &Path) -> Vec<f64> {
    let log = LogTable::read(&dir.join("train.csv")).unwrap();
    log.column("lr")
        .unwrap()
        .into_iter()
        .map(|(_, lr)| lr)
        .collect()
}

#[test]
fn a_run_resumed_with_more_steps_decays_to_its_new_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny_config(4);
    config.bn_calibration_frames = 0;
    let (first, totals) = run(&config, dir.path(), false);
    assert_eq!(first.steps, 4);
    assert!(
        totals.0.iter().all(|&(_, total)| total == 4),
        "{:?}",
        totals.0
    );
    assert_eq!(first.since_resume, None);

    config.budget = Budget::Steps(10);
    let (second, totals) = run(&config, dir.path(), true);
    let steps: Vec<u64> = totals.0.iter().map(|s| s.0).collect();
    assert_eq!(steps, (5..=10).collect::<Vec<_>>());
    assert!(
        totals.0.iter().all(|&(_, total)| total == 10),
        "{:?}",
        totals.0
    );

    let planned = Schedule::new(config.schedule, 4)
        .unwrap()
        .refit(4, 10)
        .unwrap();
    let rates = logged_rates(dir.path());
    assert_eq!(rates.len(), 10);
    for (step, &lr) in rates.iter().enumerate().skip(4) {
        assert!(
            (lr - planned.lr_at(step as u64)).abs() <= 1e-12 * lr,
            "step {step}: {lr}"
        );
    }
    // Not at the floor: the decay runs over the six new steps.
    let floor = config.schedule.base_lr * config.schedule.min_lr_ratio;
    assert!(rates[4] > 0.5 * config.schedule.base_lr, "{rates:?}");
    assert!(rates[9] > floor && rates[9] < rates[4], "{rates:?}");

    assert_eq!(second.steps, 10);
    // A later resume without a budget goes on with this one.
    let state = checkpoint::read_state(&dir.path().join(CHECKPOINT_DIR).join(STATE_FILE)).unwrap();
    assert_eq!(state.config.budget, Budget::Steps(10));
    let (from, part) = second.since_resume.unwrap();
    assert_eq!((from, part.steps), (4, 6));
    assert!(second.seconds > part.seconds, "{second:?}");
}

#[test]
fn a_run_resumed_with_more_epochs_trains_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny_config(0);
    config.bn_calibration_frames = 0;
    config.budget = Budget::Epochs(1);
    // 12 frames in clips of 2: 6 steps an epoch.
    let (first, totals) = run(&config, dir.path(), false);
    assert_eq!(first.steps, 6);
    assert_eq!(totals.0.last(), Some(&(6, 6)));

    config.budget = Budget::Epochs(2);
    let (second, totals) = run(&config, dir.path(), true);
    assert_eq!(second.steps, 12);
    assert_eq!(totals.0.last(), Some(&(12, 12)));
}
