//! The `infer` binary: its help, and bad input failing with one line naming the path.

use std::path::Path;
use std::process::{Command, Output};

use omnitrack_data::synth::{self, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_infer::ManagerConfig;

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

/// Asserts a success and returns its stderr.
fn assert_succeeds(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    stderr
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
    assert_succeeds(&out);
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
fn the_shipped_network_is_found_from_any_working_folder() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let name = dataset(&data);
    let results = dir.path().join("results");
    // The working folder has neither `runs/` nor `checkpoints/`.
    let args = ["--input", s(&data), "--out", s(&results), "--visualize"];
    let out = infer(dir.path(), &args);
    let stderr = assert_succeeds(&out);
    assert!(
        stderr.contains("checkpoints/small-synth (shipped, built in)"),
        "{stderr}"
    );
    // `auto` keeps the built-in thresholds: the shipped ones are for `--mode e2e`.
    assert!(
        stderr.contains("mode auto, thresholds built in, "),
        "{stderr}"
    );
    assert!(results.join(format!("{name}.txt")).is_file());
    // The last line names where the drawn frames are.
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.trim_end().lines().last().unwrap_or_default();
    assert_eq!(
        last,
        format!("drawn frames in {}", results.join("vis").display())
    );
}

/// Makes `dir` unwritable for this process: read-only permissions, and for root (whom
/// permissions do not stop) the immutable attribute; undone on drop.
struct Unwritable<'a>(&'a Path);

impl<'a> Unwritable<'a> {
    fn new(dir: &'a Path) -> Self {
        let mut perms = std::fs::metadata(dir).unwrap().permissions();
        perms.set_readonly(true);
        std::fs::set_permissions(dir, perms).unwrap();
        let probe = dir.join("probe");
        if std::fs::write(&probe, b"").is_ok() {
            std::fs::remove_file(&probe).unwrap();
            let made = Command::new("chattr").arg("+i").arg(dir).status();
            assert!(
                made.is_ok_and(|s| s.success()),
                "cannot make {dir:?} read-only"
            );
            assert!(
                std::fs::write(&probe, b"").is_err(),
                "{dir:?} is still writable"
            );
        }
        Self(dir)
    }
}

impl Drop for Unwritable<'_> {
    fn drop(&mut self) {
        let _ = Command::new("chattr").arg("-i").arg(self.0).status();
        let mut perms = std::fs::metadata(self.0).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        perms.set_readonly(false);
        std::fs::set_permissions(self.0, perms).unwrap();
    }
}

#[test]
fn a_read_only_output_folder_is_refused_before_tracking() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let name = dataset(&data);
    let results = dir.path().join("results");
    std::fs::create_dir(&results).unwrap();
    let _read_only = Unwritable::new(&results);
    let out = infer(dir.path(), &["--input", s(&data), "--out", s(&results)]);
    assert_fails_naming(&out, &[s(&results), "cannot be written"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!stdout.contains("tracked"), "{stdout}");
    assert!(!results.join(format!("{name}.txt")).exists());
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

#[test]
fn the_thresholds_a_checkpoint_ships_apply_to_their_mode_unless_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    let results = dir.path().join("results");
    let args = ["--input", s(&data), "--out", s(&results), "--mode", "e2e"];
    let out = infer(dir.path(), &args);
    let stderr = assert_succeeds(&out);
    let shipped = "thresholds checkpoints/small-synth/tracker-e2e.json (tuned for this network)";
    assert!(stderr.contains(shipped), "{stderr}");
    // The output folder records the thresholds used, as a file `--tracker-config` reads back.
    let used = ManagerConfig::from_json_file(&results.join("tracker.json")).unwrap();
    assert_eq!(
        (used.e2e.init_thresh, used.lifecycle.confirm_hits),
        (0.7, 1)
    );
    let config = dir.path().join("empty.json");
    std::fs::write(&config, "{}").unwrap();
    let out = infer(
        dir.path(),
        &[&args[..], &["--tracker-config", s(&config)]].concat(),
    );
    let stderr = assert_succeeds(&out);
    assert!(
        stderr.contains(&format!("thresholds {}, ", s(&config))),
        "{stderr}"
    );
    let used = ManagerConfig::from_json_file(&results.join("tracker.json")).unwrap();
    let built_in = ManagerConfig::default();
    assert_eq!(
        (used.e2e, used.lifecycle),
        (built_in.e2e, built_in.lifecycle)
    );
    // A checkpoint's own file is checked before the network loads.
    let checkpoint = dir.path().join("ck");
    std::fs::create_dir(&checkpoint).unwrap();
    std::fs::write(checkpoint.join("state.json"), "{}").unwrap();
    let bad = checkpoint.join("tracker-e2e.json");
    std::fs::write(&bad, r#"{"e2e": {"init_thresh": 1.5}}"#).unwrap();
    let out = infer(
        dir.path(),
        &["--checkpoint", s(&checkpoint), "--mode", "e2e"],
    );
    assert_fails_naming(&out, &[s(&bad), "init_thresh"]);
}
