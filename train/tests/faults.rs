//! The `train` binary killed with SIGKILL at random moments, again and again, and resumed each
//! time: during a checkpoint write, during a validation, during the copy of the best network,
//! or at any moment. After every kill the run folder holds a complete checkpoint (and a complete
//! `best/` when it has one), the resume goes on from it, and the final network equals that of
//! an uninterrupted run.
//!
//! `OMNITRACK_FAULT_KILLS` sets the number of kills (default 20), `OMNITRACK_FAULT_SEED` the
//! seed of the kill moments (default: the clock; the test prints it).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use common::B;
use omnitrack_data::rng::Rng;
use omnitrack_model::OmniTrack;
use omnitrack_model::Preset;
use omnitrack_train::checkpoint::{self, BEST_DIR, CHECKPOINT_DIR, STATE_FILE};
use omnitrack_train::optim::TrainOptimizer;

/// When a kill strikes.
#[derive(Debug, Clone, Copy)]
enum Moment {
    /// While `checkpoint.tmp/` is being written.
    CheckpointWrite,
    /// While a validation is under way (its result folder has appeared).
    Validation,
    /// While `best.tmp/` is being written.
    BestCopy,
    /// After a random delay.
    Any,
}

const MOMENTS: [Moment; 4] = [
    Moment::CheckpointWrite,
    Moment::Validation,
    Moment::BestCopy,
    Moment::Any,
];

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A tiny run checkpointing and validating after every step, on one 6-frame training and one
/// 6-frame validation sequence.
fn train(out: &Path, steps: u64, resume: bool) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_train"));
    cmd.args(["--preset", "tiny", "--max-steps", &steps.to_string()])
        .args(["--checkpoint-every", "1", "--validate-every", "0"])
        .args([
            "--train-sequences",
            "1",
            "--val-sequences",
            "1",
            "--frames",
            "6",
        ])
        .args(["--bn-calibration-frames", "4", "--quiet", "--out"])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if resume {
        cmd.arg("--resume");
    }
    cmd
}

fn checkpoint_step(run: &Path) -> Option<u64> {
    checkpoint::read_state(&run.join(CHECKPOINT_DIR).join(STATE_FILE))
        .ok()
        .map(|s| s.step)
}

/// The validation folders written so far.
fn validations(run: &Path) -> usize {
    std::fs::read_dir(run.join("val")).map_or(0, |d| d.count())
}

/// Whether `dir` was made at or after `since` (not left by an earlier kill).
fn made_since(dir: &Path, since: SystemTime) -> bool {
    dir.metadata()
        .and_then(|m| m.modified())
        .is_ok_and(|t| t >= since)
}

/// What a kill waits for.
struct Watch {
    moment: Moment,
    spawned: SystemTime,
    validations_before: usize,
    /// For [`Moment::Any`].
    deadline: Instant,
    /// The checkpoint step at which the run is killed if the moment has not come: one step
    /// on, or two for a moment of the first step's validation.
    last_step: u64,
}

impl Watch {
    fn new(moment: Moment, run: &Path, rng: &mut Rng) -> Self {
        Self {
            moment,
            spawned: SystemTime::now(),
            validations_before: validations(run),
            deadline: Instant::now() + Duration::from_millis(rng.below(4000) as u64),
            last_step: checkpoint_step(run).unwrap_or(0)
                + match moment {
                    Moment::Validation | Moment::BestCopy => 2,
                    Moment::CheckpointWrite | Moment::Any => 1,
                },
        }
    }

    /// Whether the moment has come.
    fn struck(&self, run: &Path) -> bool {
        match self.moment {
            Moment::CheckpointWrite => made_since(&run.join("checkpoint.tmp"), self.spawned),
            Moment::Validation => validations(run) > self.validations_before,
            Moment::BestCopy => made_since(&run.join("best.tmp"), self.spawned),
            Moment::Any => Instant::now() >= self.deadline,
        }
    }

    /// Whether the run has gone as far as a kill may let it.
    fn too_late(&self, run: &Path) -> bool {
        checkpoint_step(run).is_some_and(|s| s >= self.last_step)
    }
}

/// Waits for `watch`'s moment (or, if it does not come, for its last step) and kills `child`;
/// returns whether the moment was caught, or `None` when the run ended first.
fn kill_at(child: &mut Child, watch: &Watch, run: &Path) -> Option<bool> {
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            assert!(status.success(), "the run failed: {err}");
            return None;
        }
        let caught = watch.struck(run);
        if caught || watch.too_late(run) {
            child.kill().unwrap(); // SIGKILL on Unix
            child.wait().unwrap();
            return Some(caught);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// Every float parameter and statistic of a network, concatenated.
struct Flatten(Vec<f32>);

impl ModuleVisitor<B> for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        self.0
            .extend(param.val().into_data().to_vec::<f32>().unwrap());
    }
}

/// The network of the run's checkpoint, loaded as `--resume` loads it (which checks the
/// hashes of its files), as one vector.
fn checkpoint_network(run: &Path) -> Vec<f32> {
    let device = Default::default();
    let model: OmniTrack<B> = Preset::Tiny.config().init(&device).unwrap();
    let loaded = checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(run, &model, &device)
        .unwrap_or_else(|e| panic!("torn checkpoint: {e}"));
    let mut all = Flatten(Vec::new());
    model.load_record(loaded.model).visit(&mut all);
    all.0
}

/// Asserts that `best/`, when there is one, is a whole checkpoint folder.
fn assert_best_whole(run: &Path) {
    let best: PathBuf = run.join(BEST_DIR);
    if !best.exists() {
        return;
    }
    let device = Default::default();
    let model: OmniTrack<B> = Preset::Tiny.config().init(&device).unwrap();
    if let Err(e) = checkpoint::load_network::<B, _>(&best, &model, &device) {
        panic!("torn best/: {e}");
    }
}

fn assert_close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= 1e-5 * x.abs().max(1.0),
            "value {i}: {x} vs {y}"
        );
    }
}

#[test]
fn a_run_killed_again_and_again_ends_like_an_uninterrupted_one() {
    let kills = env_or("OMNITRACK_FAULT_KILLS", 20) as usize;
    let clock = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    let seed = env_or("OMNITRACK_FAULT_SEED", clock.as_millis() as u64);
    eprintln!("{kills} kills, OMNITRACK_FAULT_SEED={seed}");
    let mut rng = Rng::new(seed);
    // A kill lets the run go on by two steps at most, and by none or one when it strikes at
    // its moment (a checkpoint write loses the step being saved).
    let steps = kills as u64 + 6;
    let dir = tempfile::tempdir().unwrap();

    let whole = dir.path().join("whole");
    let out = train(&whole, steps, false).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference = checkpoint_network(&whole);

    let run = dir.path().join("killed");
    let mut caught = [0usize; 4];
    let mut done = 0;
    let mut last_step = 0;
    while done < kills {
        let resume = checkpoint_step(&run).is_some();
        let which = rng.below(MOMENTS.len());
        let watch = Watch::new(MOMENTS[which], &run, &mut rng);
        let mut child = train(&run, steps, resume).spawn().unwrap();
        let Some(hit) = kill_at(&mut child, &watch, &run) else {
            panic!("the run ended after {done} kills; it needs more steps");
        };
        done += 1;
        caught[which] += usize::from(hit);
        // A kill before the first checkpoint leaves nothing to resume: the run starts again.
        if let Some(step) = checkpoint_step(&run) {
            assert!(
                step >= last_step,
                "the checkpoint went back: {step} < {last_step}"
            );
            last_step = step;
            checkpoint_network(&run);
        }
        assert_best_whole(&run);
    }
    eprintln!(
        "kills caught during a checkpoint write {}, a validation {}, the best/ copy {}, at random \
         {}; the run was at step {last_step} of {steps}",
        caught[0], caught[1], caught[2], caught[3]
    );
    let out = train(&run, steps, true).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(checkpoint_step(&run), Some(steps));
    assert_close(&checkpoint_network(&run), &reference);
    assert_best_whole(&run);
}
