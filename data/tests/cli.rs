//! The `data` binary end to end: generate, check and preview a small synthetic data set, and
//! fail with one clear line on bad input.

use std::process::{Command, Output};

fn data() -> Command {
    Command::new(env!("CARGO_BIN_EXE_data"))
}

/// Fails the test with the command's stderr unless it succeeded.
fn assert_success(output: &Output) {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn synth_check_preview_round() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth");
    let args = [
        "synth",
        "--sequences",
        "2",
        "--frames",
        "5",
        "--width",
        "128",
        "--height",
        "32",
        "--split",
        "test",
    ];
    let status = data()
        .args(args)
        .arg("--out")
        .arg(&out)
        .arg("--preview")
        .output()
        .unwrap();
    assert_success(&status);
    for seq in ["synth-test-0000", "synth-test-0001"] {
        assert!(out.join(seq).join("img1/000005.jpg").is_file());
        assert!(out.join(seq).join("gt/gt.txt").is_file());
        assert!(out.join(format!("{seq}.preview.png")).is_file());
    }
    let check = data()
        .arg("check")
        .arg("--data")
        .arg(&out)
        .arg("--decode")
        .output()
        .unwrap();
    assert_success(&check);
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        report.contains("synth-test-0001: 5 frames, 128x32") && report.contains("2 sequences"),
        "{report}"
    );
    let one = data()
        .args(["check", "--seqs", "synth-test-0001", "--data"])
        .arg(&out)
        .output()
        .unwrap();
    assert_success(&one);
    let report = String::from_utf8_lossy(&one.stdout);
    assert!(
        report.contains("synth-test-0001: 5 frames")
            && !report.contains("synth-test-0000")
            && report.contains("1 sequences"),
        "{report}"
    );
    let unknown = data()
        .args(["check", "--seqs", "synth-test-0001,nope", "--data"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&unknown.stderr);
    assert!(
        !unknown.status.success()
            && err.contains("no sequence `nope` (found: synth-test-0000, synth-test-0001)"),
        "{err}"
    );
    let sheets = dir.path().join("sheets");
    let preview = data()
        .arg("preview")
        .arg("--data")
        .arg(&out)
        .arg("--out")
        .arg(&sheets)
        .output()
        .unwrap();
    assert_success(&preview);
    assert!(sheets.join("synth-test-0000.png").is_file());
}

#[test]
fn bad_input_exits_non_zero_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = data()
        .args(["synth", "--width", "4", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("width"), "{err}");

    let seq = dir.path().join("root/seq");
    std::fs::create_dir_all(seq.join("gt")).unwrap();
    std::fs::write(seq.join("seqinfo.ini"), "[Sequence]\nseqLength=2\n").unwrap();
    let missing = data()
        .arg("check")
        .arg("--data")
        .arg(dir.path().join("root"))
        .output()
        .unwrap();
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("img1"), "{err}");
}

/// Writes one synthetic 128×32 test-split sequence of `frames` frames into `out`.
fn synth_one(out: &std::path::Path, frames: u32) {
    let made = data()
        .args([
            "synth",
            "--sequences",
            "1",
            "--width",
            "128",
            "--height",
            "32",
        ])
        .args(["--split", "test", "--frames", &frames.to_string(), "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert_success(&made);
}

/// `check --decode` judges a frame as training and `infer` load it: one of another size than its
/// sequence fails the check naming the file, or, with `--skip-bad-frames`, is counted as left out.
#[test]
fn check_decode_treats_a_wrong_size_frame_as_training_does() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth");
    synth_one(&out, 4);
    let frame = out.join("synth-test-0000/img1/000003.jpg");
    image::RgbImage::new(10, 10).save(&frame).unwrap();
    let check = |skip: bool| {
        let mut c = data();
        c.args(["check", "--decode", "--data"]).arg(&out);
        if skip {
            c.arg("--skip-bad-frames");
        }
        c.output().unwrap()
    };

    let failed = check(false);
    assert!(!failed.status.success());
    let err = String::from_utf8_lossy(&failed.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("000003.jpg") && err.contains("is 10x10, the sequence is 128x32"),
        "{err}"
    );

    let skipped = check(true);
    assert_success(&skipped);
    assert!(String::from_utf8_lossy(&skipped.stderr).contains("000003.jpg"));
    let report = String::from_utf8_lossy(&skipped.stdout);
    assert!(
        report.contains("1 sequences, 1 bad items left out"),
        "{report}"
    );
}

/// A test split has no `gt/gt.txt`: `check` and `preview` read it as `infer` does. With
/// `--skip-bad-frames`, `preview` leaves out a truncated, an empty and a wrong-size image, and
/// counts them, as `check --decode` does.
#[test]
fn check_and_preview_read_a_split_without_ground_truth_and_skip_bad_images() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth");
    synth_one(&out, 6);
    let seq = out.join("synth-test-0000");
    std::fs::remove_file(seq.join("gt/gt.txt")).unwrap();
    let check = data()
        .arg("check")
        .arg("--data")
        .arg(&out)
        .output()
        .unwrap();
    assert_success(&check);
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        report.contains("synth-test-0000: 6 frames, 128x32, 0 boxes"),
        "{report}"
    );

    let img = |n: u32| seq.join(format!("img1/{n:06}.jpg"));
    let full = std::fs::read(img(1)).unwrap();
    std::fs::write(img(1), &full[..full.len() / 2]).unwrap();
    std::fs::write(img(3), b"").unwrap();
    image::RgbImage::new(10, 10).save(img(6)).unwrap();
    let preview = |skip: bool| {
        let mut c = data();
        c.args(["preview", "--frames", "6", "--data"]).arg(&out);
        c.arg("--out").arg(dir.path().join("sheets"));
        if skip {
            c.arg("--skip-bad-frames");
        }
        c.output().unwrap()
    };
    let failed = preview(false);
    assert!(!failed.status.success());
    let err = String::from_utf8_lossy(&failed.stderr);
    assert!(
        err.contains("000001.jpg") && err.contains("truncated"),
        "{err}"
    );
    let skipped = preview(true);
    assert_success(&skipped);
    let err = String::from_utf8_lossy(&skipped.stderr);
    assert!(err.contains("left out 3 bad item(s)"), "{err}");
    let sheet = image::open(dir.path().join("sheets/synth-test-0000.png")).unwrap();
    assert_eq!(
        sheet.height(),
        3 * 32 + 2 * 4,
        "three good frames and two gaps"
    );
}
