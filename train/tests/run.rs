//! The `train` binary end to end on the tiny preset: a run killed (SIGKILL) after a checkpoint
//! and resumed with `--resume` continues exactly, on one device and on two data-parallel ones,
//! and a diverging run stops on non-finite losses with a clear message and its last checkpoint
//! intact; a resume whose data set has gone names the run and the data set's folder.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const STEPS: &str = "16";

fn train(out: &Path) -> Command {
    train_steps(out, STEPS, "0")
}

/// A tiny run of `steps` steps on one 24-frame training sequence and `val_sequences` held-out
/// ones.
fn train_steps(out: &Path, steps: &str, val_sequences: &str) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_train"));
    cmd.args([
        "--preset",
        "tiny",
        "--max-steps",
        steps,
        "--checkpoint-every",
        "4",
        "--train-sequences",
        "1",
        "--val-sequences",
        val_sequences,
        "--frames",
        "24",
        "--quiet",
        "--out",
    ])
    .arg(out)
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    cmd
}

/// `(step, loss)` of every row of a run's training log.
fn losses(run: &Path) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(run.join("train.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let mut f = l.split(',');
            let step = f.next().unwrap().parse().unwrap();
            let _lr = f.next();
            (step, f.next().unwrap().parse().unwrap())
        })
        .collect()
}

fn checkpoint_step(run: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(run.join("checkpoint/state.json")).ok()?;
    let value: serde_json::Value = serde_json::from_str(&text).ok()?;
    value.get("step")?.as_u64()
}

#[test]
fn a_killed_run_resumes_exactly() {
    killed_run_resumes_exactly(1);
}

#[test]
fn a_killed_data_parallel_run_resumes_exactly() {
    killed_run_resumes_exactly(2);
}

/// Kills a run of `devices` devices after its first checkpoint, resumes it, and compares every
/// step's loss with the same run left alone.
fn killed_run_resumes_exactly(devices: u32) {
    let on_devices = |out: &Path| {
        let mut cmd = train(out);
        cmd.args(["--devices", &devices.to_string()]);
        cmd
    };
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let status = on_devices(&whole).status().unwrap();
    assert!(status.success());
    let reference = losses(&whole);
    assert_eq!(reference.len(), 16);

    let killed = dir.path().join("killed");
    let mut child = on_devices(&killed).spawn().unwrap();
    let start = Instant::now();
    while checkpoint_step(&killed).is_none_or(|s| s < 4) {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "no checkpoint written"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let resumed_from = checkpoint_step(&killed).unwrap();
    assert!(resumed_from < 16, "killed after the end");

    // Without --devices: the resumed run keeps its own number of devices.
    let mut resume = train(&killed);
    resume.arg("--resume");
    let out = resume.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resumed = losses(&killed);
    assert_eq!(
        resumed.len(),
        16,
        "one row per step after resuming: {resumed:?}"
    );
    for ((s1, a), (s2, b)) in reference.iter().zip(&resumed) {
        assert_eq!(s1, s2);
        assert!(
            (a - b).abs() <= 1e-5 * a.abs().max(1.0),
            "step {s1}: {a} vs {b} (resumed from {resumed_from})"
        );
    }
}

#[test]
fn a_diverging_run_stops_with_its_checkpoint_intact() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("diverging");
    // A learning rate of 1e30 blows the weights up after the first update.
    let out = train_steps(&run, "200", "0")
        .args(["--lr", "1e30"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("non-finite loss") && stderr.contains("last good checkpoint"),
        "{stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "one clear line: {stderr}");
    let rows = losses(&run);
    assert!(rows.len() < 200);
    assert!(
        rows.iter().rev().take(20).all(|(_, l)| !l.is_finite()),
        "{rows:?}"
    );
    // The checkpoint on disk is a complete one that a resume can read.
    assert!(checkpoint_step(&run).is_some());
}

#[test]
fn a_validated_run_keeps_its_best_network_for_inference() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // A validation after every step: with equal scores the best is the latest of them.
    let mut cmd = train_steps(&run, "4", "1");
    let out = cmd.args(["--validate-every", "0"]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let best = run.join("best");
    assert!(best.join("model.mpk").is_file());
    assert!(
        !best.join("optimizer.mpk").exists(),
        "best/ is not for resuming"
    );
    let text = std::fs::read_to_string(best.join("state.json")).unwrap();
    let state: serde_json::Value = serde_json::from_str(&text).unwrap();
    let val = std::fs::read_to_string(run.join("val.csv")).unwrap();
    let rows: Vec<(u64, f64)> = val
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[1].parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len(), 4, "{val}");
    let top = rows.iter().map(|r| r.1).fold(f64::MIN, f64::max);
    let latest_top = rows.iter().filter(|r| r.1 == top).map(|r| r.0).max();
    assert_eq!(state["best"]["step"].as_u64(), latest_top);
    assert_eq!(state["best"]["hota"].as_f64(), Some(top));
}

#[test]
fn budgets_that_cannot_end_a_run_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    for budget in [
        &["--minutes", "NaN"][..],
        &["--minutes", "inf"],
        &["--minutes", "0"],
        &["--minutes=-1"],
        &["--epochs", "0"],
        &["--max-steps", "0"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_train"))
            .args(["--preset", "tiny", "--quiet", "--out"])
            .arg(&run)
            .args(budget)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Before the fix `--minutes NaN` trained for ever.
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if start.elapsed() > Duration::from_secs(60) {
                child.kill().unwrap();
                panic!("{budget:?} did not stop");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert_eq!(status.code(), Some(2), "{budget:?}: {err}");
        let first = err.lines().next().unwrap_or_default();
        let flag = budget[0].split('=').next().unwrap();
        assert!(
            first.starts_with("error: invalid value") && first.contains(flag),
            "{budget:?}: {err}"
        );
        assert!(!run.exists(), "{budget:?} made a run folder");
    }
}

#[test]
fn a_resume_whose_data_set_is_gone_names_the_run_and_the_data_set() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    common::synthetic_on_disk(&data, 2, 6);
    let first = Command::new(env!("CARGO_BIN_EXE_train"))
        .args(["--preset", "tiny", "--max-steps", "1", "--quiet", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    std::fs::rename(&data, dir.path().join("moved")).unwrap();

    let resumed = Command::new(env!("CARGO_BIN_EXE_train"))
        .args(["--resume", "--max-steps", "2", "--quiet", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(!resumed.status.success());
    let err = String::from_utf8_lossy(&resumed.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let expected = format!("cannot resume {}: {}", run.display(), data.display());
    assert!(err.contains(&expected), "{err}");
    assert_eq!(
        checkpoint_step(&run),
        Some(1),
        "the checkpoint is untouched"
    );
}
