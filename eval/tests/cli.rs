//! The `eval` binary end to end: the TUD fixtures, the JSON interface, and one clear error line
//! with a non-zero exit for each kind of bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tud")
}

fn eval(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_eval"))
        .args(args)
        .output()
        .unwrap()
}

fn run(gt: &Path, pred: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "--gt".as_ref(),
        gt.as_os_str(),
        "--pred".as_ref(),
        pred.as_os_str(),
    ];
    args.extend(extra.iter().map(|a| std::ffi::OsStr::new(*a)));
    eval(&args)
}

/// A copy of the TUD fixtures that a test may break.
fn scratch() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    for seq in ["TUD-Campus", "TUD-Stadtmitte"] {
        let gt = dir.path().join("gt").join(seq);
        std::fs::create_dir_all(gt.join("gt")).unwrap();
        std::fs::create_dir_all(dir.path().join("pred")).unwrap();
        for f in ["gt/gt.txt", "seqinfo.ini"] {
            std::fs::copy(fixtures().join("gt").join(seq).join(f), gt.join(f)).unwrap();
        }
        let p = format!("{seq}.txt");
        std::fs::copy(
            fixtures().join("pred").join(&p),
            dir.path().join("pred").join(&p),
        )
        .unwrap();
    }
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    (dir, gt, pred)
}

/// Exit status non-zero and exactly one stderr line containing every piece of `want`.
fn assert_one_line_error(out: &Output, want: &[&str]) {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    for w in want {
        assert!(err.contains(w), "{err:?} lacks {w:?}");
    }
}

#[test]
fn tud_fixtures_table_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("out/metrics.json");
    let out = run(
        &fixtures().join("gt"),
        &fixtures().join("pred"),
        &["--json", json.to_str().unwrap()],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    for row in ["TUD-Campus", "TUD-Stadtmitte", "COMBINED"] {
        assert_eq!(table.matches(row).count(), 3, "{table}");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let obj = doc.as_object().unwrap();
    let mut seqs: Vec<&String> = obj.keys().collect();
    seqs.sort();
    assert_eq!(seqs, ["COMBINED", "TUD-Campus", "TUD-Stadtmitte"]);
    let floats = [
        "HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr", "MOTA", "MOTP", "IDF1",
        "IDP", "IDR", "OSPA",
    ];
    let ints = [
        "IDSW", "Frag", "MT", "PT", "ML", "CLR_TP", "CLR_FN", "CLR_FP", "IDTP", "IDFN", "IDFP",
    ];
    for m in obj.values().map(|v| v.as_object().unwrap()) {
        assert_eq!(m.len(), floats.len() + ints.len());
        floats
            .iter()
            .for_each(|k| assert!(m[*k].as_f64().is_some_and(|v| v.abs() <= 1.0), "{k}"));
        ints.iter().for_each(|k| assert!(m[*k].is_u64(), "{k}"));
    }
    assert!((obj["COMBINED"]["HOTA"].as_f64().unwrap() - 0.3999570913).abs() < 1e-9);
    assert!((obj["TUD-Campus"]["MOTA"].as_f64().unwrap() - 0.526462).abs() < 1e-6);
    assert_eq!(obj["COMBINED"]["CLR_FN"], 602);
    assert!((obj["COMBINED"]["OSPA"].as_f64().unwrap() - 0.727599).abs() < 1e-6);
}

#[test]
fn seqs_option_and_a_missing_result_file() {
    let (_dir, gt, pred) = scratch();
    let out = run(
        &gt,
        &pred,
        &[
            "--seqs",
            "TUD-Campus",
            "--quiet",
            "--json",
            pred.join("../m.json").to_str().unwrap(),
        ],
    );
    assert!(out.status.success());
    assert!(out.stdout.is_empty() && out.stderr.is_empty());
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pred.join("../m.json")).unwrap()).unwrap();
    assert_eq!(doc.as_object().unwrap().len(), 2);
    std::fs::remove_file(pred.join("TUD-Stadtmitte.txt")).unwrap();
    let json = pred.join("../n.json");
    let out = run(&gt, &pred, &["--json", json.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // Scored, but with a warning: a forgotten file and a tracker that found nothing look alike.
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains(&format!("{}: no result file for 1 of 2", pred.display()))
            && err.contains("TUD-Stadtmitte.txt"),
        "{err}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let s = &doc["TUD-Stadtmitte"];
    assert_eq!(
        (s["CLR_FN"].as_u64(), s["CLR_TP"].as_u64(), s["ML"].as_u64()),
        (Some(1156), Some(0), Some(10))
    );
    assert_eq!(
        (s["HOTA"].as_f64(), s["LocA"].as_f64(), s["OSPA"].as_f64()),
        (Some(0.0), Some(1.0), Some(1.0))
    );
}

/// The `better` and `worse` counts of one metric's row in the paired block.
fn paired_counts(stdout: &str, metric: &str) -> (usize, usize) {
    let block = stdout
        .split("Paired per sequence")
        .nth(1)
        .expect("no paired block");
    let row = block
        .lines()
        .find(|l| l.starts_with(metric))
        .expect("no row");
    let cells: Vec<usize> = row
        .split_whitespace()
        .rev()
        .take(2)
        .map(|c| c.parse().unwrap())
        .collect();
    (cells[1], cells[0])
}

#[test]
fn baseline_compares_per_sequence() {
    let (dir, gt, pred) = scratch();
    let same = run(&gt, &pred, &["--baseline", pred.to_str().unwrap()]);
    assert!(same.status.success());
    let text = String::from_utf8_lossy(&same.stdout);
    assert!(text.contains("over 2 sequences"), "{text}");
    for m in ["HOTA", "DetA", "AssA", "IDF1", "MOTA", "OSPA"] {
        assert_eq!(paired_counts(&text, m), (0, 0), "{m}");
    }
    // A baseline without the Stadtmitte results scores 0 there: --pred is better on it, in
    // every metric including the lower-is-better OSPA.
    let base = dir.path().join("base");
    std::fs::create_dir_all(&base).unwrap();
    std::fs::copy(pred.join("TUD-Campus.txt"), base.join("TUD-Campus.txt")).unwrap();
    let out = run(&gt, &pred, &["--baseline", base.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    for m in ["HOTA", "DetA", "AssA", "IDF1", "OSPA"] {
        assert_eq!(paired_counts(&text, m), (1, 0), "{m}");
    }
    // --quiet drops the metrics table, not the comparison that --baseline asks for.
    let quiet = run(
        &gt,
        &pred,
        &["--quiet", "--baseline", base.to_str().unwrap()],
    );
    let text = String::from_utf8_lossy(&quiet.stdout);
    assert!(text.starts_with("Paired per sequence"), "{text}");
    assert_eq!(paired_counts(&text, "HOTA"), (1, 0));
    let bad = run(&gt, &pred, &["--baseline", "/nonexistent/results"]);
    assert_one_line_error(&bad, &["--baseline", "/nonexistent/results"]);
}

/// Replaces line `n` (1-based) of `path` with `line`.
fn set_line(path: &Path, n: usize, line: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[n - 1] = line;
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn bad_result_lines_name_file_and_line() {
    let cases = [
        ("1,3,113.84,274.5,57.307", "expected at least 6 fields"),
        (
            "1,3,113.84,274.5,-57.307,130.05,-1,-1,-1,-1",
            "negative box size",
        ),
        ("1,3,113.84,nan,57.307,130.05,-1,-1,-1,-1", "non-finite"),
        ("1,3,113.84,274.5,57.307,inf,-1,-1,-1,-1", "non-finite"),
        ("1,x,113.84,274.5,57.307,130.05,-1,-1,-1,-1", "not a number"),
        (
            "72,3,113.84,274.5,57.307,130.05,-1,-1,-1,-1",
            "frame outside the sequence (71 frames",
        ),
        ("1,10,1,1,1,1,-1,-1,-1,-1", "tracker id 10 appears twice"),
    ];
    for (line, what) in cases {
        let (_dir, gt, pred) = scratch();
        let file = pred.join("TUD-Campus.txt");
        set_line(&file, 2, line);
        assert_one_line_error(
            &run(&gt, &pred, &[]),
            &[&format!("{}:", file.display()), what],
        );
        if what.contains("twice") {
            // Line 2 is frame 1's id 6 row replaced by a second id 10 (line 3 holds the first).
            let err = String::from_utf8_lossy(&run(&gt, &pred, &[]).stderr).to_string();
            assert!(err.contains("TUD-Campus.txt:3: frame 1:"), "{err}");
        } else {
            assert!(
                String::from_utf8_lossy(&run(&gt, &pred, &[]).stderr).contains("TUD-Campus.txt:2:")
            );
        }
    }
}

#[test]
fn bad_ground_truth_and_layout() {
    let (_dir, gt, pred) = scratch();
    let gt_file = gt.join("TUD-Campus/gt/gt.txt");
    set_line(&gt_file, 3, "1,2,282,201,92,184,1,-1,-1,-1");
    assert_one_line_error(
        &run(&gt, &pred, &[]),
        &[&format!(
            "{}:3: frame 1: ground truth id 2 appears twice",
            gt_file.display()
        )],
    );

    let (_dir, gt, pred) = scratch();
    let ini = gt.join("TUD-Campus/seqinfo.ini");
    std::fs::remove_file(&ini).unwrap();
    assert_one_line_error(
        &run(&gt, &pred, &[]),
        &[&ini.display().to_string(), "missing seqinfo.ini"],
    );
    std::fs::write(&ini, "[Sequence]\nname=TUD-Campus\n").unwrap();
    assert_one_line_error(
        &run(&gt, &pred, &[]),
        &[&ini.display().to_string(), "no seqLength"],
    );

    let (_dir, gt, pred) = scratch();
    let stray = pred.join("MOT17-02.txt");
    std::fs::write(&stray, "").unwrap();
    assert_one_line_error(
        &run(&gt, &pred, &[]),
        &[&stray.display().to_string(), "unknown sequence `MOT17-02`"],
    );
    std::fs::remove_file(&stray).unwrap();

    let empty = tempfile::tempdir().unwrap();
    assert_one_line_error(
        &run(empty.path(), &pred, &[]),
        &[&empty.path().display().to_string(), "no sequences found"],
    );
    assert_one_line_error(
        &run(&gt, empty.path(), &[]),
        &[&empty.path().display().to_string(), "no result files"],
    );
    let nowhere = empty.path().join("nowhere");
    assert_one_line_error(
        &run(&nowhere, &pred, &[]),
        &[&nowhere.display().to_string()],
    );
    assert_one_line_error(
        &run(&gt, &pred, &["--seqs", "TUD-Nowhere"]),
        &["no ground truth for sequence `TUD-Nowhere`"],
    );
    // MOT17 preprocessing rejects MOT15-style classes instead of silently dropping them.
    assert_one_line_error(
        &run(&gt, &pred, &["--preproc", "mot17"]),
        &["gt.txt:1: frame 1: class -1 is not a MOTChallenge class"],
    );
}

#[test]
fn jrdb_format_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let labels = dir.path().join("jrdb/labels/labels_2d_stitched");
    std::fs::create_dir_all(&labels).unwrap();
    // Frame 0: person 3 crosses the seam (x + w > 3760); person 4 is fully occluded (not evaluated).
    let json = r#"{"labels": {
        "000000.jpg": [{"label_id": "pedestrian:3", "box": [3700, 100, 120, 300], "attributes": {"occlusion": "Fully_visible"}},
                       {"label_id": "pedestrian:4", "box": [500, 100, 100, 300], "attributes": {"occlusion": "Fully_occluded"}}],
        "000001.jpg": [{"label_id": "pedestrian:3", "box": [3710, 100, 120, 300], "attributes": {"occlusion": "Mostly_visible"}}]}}"#;
    std::fs::write(labels.join("bytes-cafe-2019-02-07_0.json"), json).unwrap();
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    let rows = "0 1 Pedestrian 0 0 -1 3700 100 120 300 -1 -1 -1 -1 -1 -1 -1 0.9\n\
                0 2 Pedestrian 0 0 -1 500 100 100 300 -1 -1 -1 -1 -1 -1 -1 0.8\n\
                1 1 Pedestrian 0 0 -1 3710 100 120 300 -1 -1 -1 -1 -1 -1 -1 0.9\n";
    std::fs::write(pred.join("bytes-cafe-2019-02-07_0.txt"), rows).unwrap();
    let json_out = dir.path().join("m.json");
    let gt = dir.path().join("jrdb");
    let out = run(
        &gt,
        &pred,
        &["--format", "jrdb", "--json", json_out.to_str().unwrap()],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_out).unwrap()).unwrap();
    let s = &doc["bytes-cafe-2019-02-07_0"];
    // The prediction on the fully occluded person counts as a false positive, as in JRDB2DBox.
    assert_eq!(
        (
            s["CLR_TP"].as_u64(),
            s["CLR_FP"].as_u64(),
            s["CLR_FN"].as_u64()
        ),
        (Some(2), Some(1), Some(0))
    );
    assert_eq!(s["IDTP"].as_u64(), Some(2));
    assert_one_line_error(
        &run(&gt, &pred, &["--format", "jrdb", "--preproc", "mot17"]),
        &["--preproc applies to --format mot only"],
    );
    std::fs::write(
        pred.join("bytes-cafe-2019-02-07_0.txt"),
        "0 1 Pedestrian 0 0 -1 1 2 3\n",
    )
    .unwrap();
    assert_one_line_error(
        &run(&gt, &pred, &["--format", "jrdb"]),
        &["bytes-cafe-2019-02-07_0.txt:1: expected at least 10 fields"],
    );
}
