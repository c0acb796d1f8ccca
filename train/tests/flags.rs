//! The `train` flags of the paper's ablations, input size, loss weight and backbone weights on
//! bad input:
//! one clear line, and no run folder left behind; a resumed run refuses a flag that would change
//! its network, naming it. And the `paper` network trains a few steps at a small input size.

use std::path::Path;
use std::process::{Command, Output};
use std::time::Instant;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/fixtures");

/// `train` on the tiny preset for `steps` steps on one short synthetic sequence, into `out`,
/// with `extra` flags.
fn train(out: &Path, steps: &str, extra: &[&str]) -> Output {
    train_preset(out, "tiny", steps, extra)
}

/// `train` on `preset` for `steps` steps on one short synthetic sequence, into `out`, with
/// `extra` flags.
fn train_preset(out: &Path, preset: &str, steps: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_train"))
        .args(["--preset", preset, "--max-steps", steps])
        .args([
            "--train-sequences",
            "1",
            "--val-sequences",
            "0",
            "--frames",
            "6",
        ])
        .args(["--bn-calibration-frames", "0", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// The run failed with one line on stderr, which is returned.
fn one_line_error(output: &Output) -> String {
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

/// Runs `extra` into a fresh folder, expects one error line containing every `needle`, and no
/// run folder.
fn refused(extra: &[&str], needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let output = train(&out, "1", extra);
    let err = String::from_utf8_lossy(&output.stderr).to_string();
    assert!(!output.status.success(), "{extra:?} was accepted: {err}");
    for needle in needles {
        assert!(err.contains(needle), "{extra:?}: {err}");
    }
    assert!(!out.exists(), "{extra:?} left {}", out.display());
}

#[test]
fn an_unknown_or_empty_dssm_stage_is_refused() {
    refused(
        &["--dssm-at", "s4,s6"],
        &["unknown DynamicSSM stage `s6`", "s3, s4 or s5"],
    );
    refused(&["--dssm-at", ""], &["names no stage"]);
    refused(&["--dssm-at", ","], &["names no stage"]);
}

#[test]
fn an_input_size_that_is_not_hxw_in_multiples_of_32_is_refused() {
    refused(&["--input-size", "32x100"], &["32x100", "multiples of 32"]);
    refused(&["--input-size", "0x128"], &["multiples of 32"]);
    refused(&["--input-size", "128"], &["is not HxW"]);
    refused(&["--input-size", "ax128"], &["is not HxW"]);
}

#[test]
fn a_zero_accumulation_or_devices_that_do_not_exist_are_refused() {
    refused(&["--grad-accum", "0"], &["--grad-accum", "at least 1"]);
    refused(&["--devices", "0"], &["--devices", "at least one device"]);
    refused(&["--devices", "1,1"], &["listed twice"]);
    // The CPU backend: one device, one training thread per core.
    refused(&["--devices", "0,1"], &["the CPU backend has one device"]);
    refused(&["--devices", "100000"], &["--devices 100000", "CPU core"]);
}

#[test]
fn a_class_weight_and_a_classic_share_are_saved_with_the_run_and_bad_values_are_refused() {
    for bad in ["0", "-1", "nan", "two"] {
        let flag = format!("--class-weight={bad}");
        refused(&[&flag], &["--class-weight", &format!("`{bad}`")]);
    }
    for bad in ["-0.1", "1.5", "nan", "half"] {
        let flag = format!("--classic-share={bad}");
        refused(&[&flag], &["--classic-share", &format!("`{bad}`")]);
    }
    refused(
        &["--style", "wall", "--classic-share", "0.2"],
        &["--classic-share", "--style random"],
    );
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let output = train(&run, "1", &["--class-weight", "2", "--classic-share", "1"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let state = std::fs::read_to_string(run.join("checkpoint/state.json")).unwrap();
    let state: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(state["config"]["criterion"]["loss"]["class_weight"], 2.0);
    assert_eq!(state["config"]["data"]["Synthetic"]["classic_share"], 1.0);
}

#[test]
fn backbone_weights_of_another_depth_or_truncated_name_the_file_and_leave_no_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    // The tiny preset is a ResNet-18: the ResNet-50 fixture differs at its first bottleneck.
    let deeper = format!("{FIXTURES}/resnet50_w2_torchvision.safetensors");
    let out = dir.path().join("deeper");
    let err = one_line_error(&train(&out, "1", &["--backbone-weights", &deeper]));
    assert!(err.contains(&deeper), "{err}");
    assert!(err.contains("tensor `"), "{err}");
    assert!(!out.exists());

    let bytes = std::fs::read(format!("{FIXTURES}/resnet18_w2_torchvision.pth")).unwrap();
    let truncated = dir.path().join("truncated.pth");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("truncated");
    let err = one_line_error(&train(
        &out,
        "1",
        &["--backbone-weights", truncated.to_str().unwrap()],
    ));
    assert!(err.contains(truncated.to_str().unwrap()), "{err}");
    assert!(!out.exists());

    let out = dir.path().join("missing");
    let err = one_line_error(&train(
        &out,
        "1",
        &["--backbone-weights", "/nonexistent/r18.pth"],
    ));
    assert!(err.contains("/nonexistent/r18.pth"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_resumed_run_refuses_a_flag_that_changes_its_network_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let first = train(&run, "1", &["--no-memory"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let state = std::fs::read_to_string(run.join("checkpoint/state.json")).unwrap();
    for (flags, named) in [
        (&["--dssm-at", "s3"][..], "--dssm-at"),
        (&["--no-dynamic-ssm"][..], "--no-dssm"),
        (
            &["--no-memory", "--no-query-selection"][..],
            "--no-query-selection",
        ),
        (&["--input-size", "64x128"][..], "--input-size"),
        (&["--freeze-backbone-bn"][..], "--freeze-backbone-bn"),
    ] {
        let resumed = Command::new(env!("CARGO_BIN_EXE_train"))
            .args(["--resume", "--max-steps", "2", "--quiet", "--out"])
            .arg(&run)
            .args(flags)
            .output()
            .unwrap();
        let err = one_line_error(&resumed);
        let expected = format!(
            "cannot resume {}: {named} would change the network",
            run.display()
        );
        assert!(err.contains(&expected), "{flags:?}: {err}");
        let now = std::fs::read_to_string(run.join("checkpoint/state.json")).unwrap();
        assert_eq!(now, state, "{flags:?} touched the checkpoint");
    }
    // The network it already has is no change: the run goes on.
    let resumed = Command::new(env!("CARGO_BIN_EXE_train"))
        .args([
            "--resume",
            "--max-steps",
            "2",
            "--quiet",
            "--no-memory",
            "--dssm-at",
            "s4",
        ])
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
}

#[test]
fn every_ablation_and_scale_flag_is_explained_in_help() {
    let help = Command::new(env!("CARGO_BIN_EXE_train"))
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    for flag in [
        "--no-dssm",
        "--no-memory",
        "--no-flexitrack",
        "--no-denoising",
        "--dssm-at <STAGES>",
        "--no-dconv",
        "--no-ssm",
        "--no-fusion",
        "--no-query-selection",
        "--input-size <HxW>",
        "--backbone-weights <FILE>",
        "--freeze-backbone-bn [<BOOL>]",
        "--grad-accum <K>",
        "--devices <N|LIST>",
    ] {
        assert!(help.contains(flag), "{flag} is not in --help:\n{help}");
    }
}

/// The `paper` network (ResNet-50, 6 + 6 layers, d_model 256, 300 instances) at the smallest
/// input its backbone takes, 32×32, for two steps: it builds, trains and checkpoints, and warns
/// once that it starts without ImageNet weights. About 80 s in the dev profile on two busy
/// cores, so it runs on request: `cargo test -p train --test flags -- --ignored`.
#[test]
#[ignore = "about 80 s in the dev profile"]
fn the_paper_network_trains_at_a_small_input_size() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("paper");
    let started = Instant::now();
    let output = train_preset(&run, "paper", "2", &["--input-size", "32x32"]);
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{err}");
    eprintln!(
        "paper network, 2 steps at 32x32: {:.1} s",
        started.elapsed().as_secs_f64()
    );
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(warnings[0].contains("--backbone-weights"), "{err}");
    let state = std::fs::read_to_string(run.join("checkpoint/state.json")).unwrap();
    let state: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(state["step"], 2);
    assert_eq!(
        state["config"]["model"]["input_size"],
        serde_json::json!([32, 32])
    );
    assert_eq!(state["config"]["model"]["backbone"]["depth"], "R50");
}
