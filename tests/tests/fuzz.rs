//! Every parser over mutated whole files: no panic, and every refusal names the file.
//! 256 inputs per parser; `PROPTEST_CASES=N` runs N.

use proptest::test_runner::{Config, TestCaseError, TestRunner};
use tests::fuzz::{Scratch, targets};

fn fuzz(name: &str) {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256);
    let target = targets()
        .into_iter()
        .find(|t| t.name == name)
        .expect("a target of that name");
    let scratch = Scratch::new().expect("a scratch folder");
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    let result = TestRunner::new(config).run(&target.inputs(), |input| {
        target.check(&scratch, &input).map_err(TestCaseError::fail)
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

#[test]
fn every_target_is_fuzzed_here() {
    let mut names: Vec<&str> = targets().iter().map(|t| t.name).collect();
    names.sort_unstable();
    assert_eq!(
        names,
        [
            "jpeg",
            "jrdb-labels",
            "jrdb-results",
            "mot-gt",
            "mot-results",
            "mot-sequence-gt",
            "mot-sequence-seqinfo",
            "network-record",
            "seqinfo",
            "state-json",
            "tracker-config",
        ]
    );
}

#[test]
fn mot_gt() {
    fuzz("mot-gt");
}

#[test]
fn mot_results() {
    fuzz("mot-results");
}

#[test]
fn seqinfo() {
    fuzz("seqinfo");
}

#[test]
fn mot_sequence_gt() {
    fuzz("mot-sequence-gt");
}

#[test]
fn mot_sequence_seqinfo() {
    fuzz("mot-sequence-seqinfo");
}

#[test]
fn jrdb_labels() {
    fuzz("jrdb-labels");
}

#[test]
fn jrdb_results() {
    fuzz("jrdb-results");
}

#[test]
fn tracker_config() {
    fuzz("tracker-config");
}

#[test]
fn state_json() {
    fuzz("state-json");
}

#[test]
fn jpeg() {
    fuzz("jpeg");
}

#[test]
fn network_record() {
    fuzz("network-record");
}
