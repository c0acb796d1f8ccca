//! The `infer` binary: its help, and bad input failing with one line naming the path.

use std::path::Path;
use std::process::{Command, Output};

use omnitrack_data::synth::{self, SynthConfig, SynthSequence, SynthSplit};

fn infer(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_infer"))
        .current_dir(cwd)
        .args(args)
        .output()
        .unwrap()
}

/// Asserts a failure whose stderr is one line containing every string of `needles`.
fn assert_fails_naming(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "succeeded: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "`{n}` not in: {stderr}");
    }
}

/// A data-set root with one small synthetic sequence in the MOTChallenge layout.
fn dataset(root: &Path) -> String {
    let config = SynthConfig {
        width: 256,
        height: 64,
        frames: 5,
        ..SynthConfig::default()
    };
    let seq = SynthSequence::for_split(&config, synth::DEFAULT_SEED, SynthSplit::Test, 0).unwrap();
    seq.write_mot(&root.join(seq.name()), &|_| {}).unwrap();
    seq.name().to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn help_explains_every_flag() {
    let dir = tempfile::tempdir().unwrap();
    let out = infer(dir.path(), &["--help"]);
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--checkpoint",
        "--input",
        "--format",
        "--out",
        "--mode",
        "--visualize",
        "--seqs",
        "--tracker-config",
    ] {
        assert!(help.contains(flag), "{flag} missing from:\n{help}");
    }
    for word in [
        "e2e",
        "tbd",
        "ensemble",
        "auto",
        "synthetic",
        "metrics.json",
    ] {
        assert!(help.contains(word), "{word} missing from:\n{help}");
    }
}

#[test]
fn missing_input_folder_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-data");
    let out = infer(dir.path(), &["--input", s(&missing)]);
    assert_fails_naming(&out, &[s(&missing), "not found"]);
}

#[test]
fn bad_checkpoint_paths_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    let missing = dir.path().join("no-such-run");
    let out = infer(
        dir.path(),
        &["--input", s(&data), "--checkpoint", s(&missing)],
    );
    assert_fails_naming(&out, &[s(&missing)]);
    // A folder that is neither a run nor a checkpoint.
    let out = infer(dir.path(), &["--input", s(&data), "--checkpoint", s(&data)]);
    assert_fails_naming(&out, &[s(&data), "state.json"]);
}

#[test]
fn no_checkpoint_anywhere_says_to_train_first() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    let out = infer(dir.path(), &["--input", s(&data)]);
    assert_fails_naming(&out, &["cargo run --release -p train"]);
}

#[test]
fn malformed_ground_truth_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let name = dataset(&data);
    let gt = data.join(&name).join("gt").join("gt.txt");
    let mut text = std::fs::read_to_string(&gt).unwrap();
    let first_line_end = text.find('\n').unwrap() + 1;
    text.insert_str(first_line_end, "2,7,ten,5,20,40,1,1,1\n");
    std::fs::write(&gt, text).unwrap();
    let out = infer(dir.path(), &["--input", s(&data)]);
    assert_fails_naming(&out, &[&format!("{}:2:", gt.display())]);
}

#[test]
fn unknown_sequence_and_format_misuse_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let name = dataset(&data);
    let out = infer(dir.path(), &["--input", s(&data), "--seqs", "nope"]);
    assert_fails_naming(&out, &[s(&data), "nope", &name]);
    let out = infer(dir.path(), &["--format", "jrdb"]);
    assert_fails_naming(&out, &["--input"]);
    let out = infer(dir.path(), &["--mode", "fast"]);
    assert!(!out.status.success());
}

#[test]
fn a_bad_tracker_config_is_named_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tracker.json");
    std::fs::write(&config, "{\n  \"ensemble\": {\"support_iou\": 2.0}\n}\n").unwrap();
    let out = infer(dir.path(), &["--tracker-config", s(&config)]);
    assert_fails_naming(&out, &[s(&config), "ensemble.support_iou"]);
    std::fs::write(&config, "{\"tbd\": {\"high\": 0.5}}").unwrap();
    let out = infer(dir.path(), &["--tracker-config", s(&config)]);
    assert_fails_naming(&out, &[s(&config), "unknown field `high`", "line 1"]);
}
