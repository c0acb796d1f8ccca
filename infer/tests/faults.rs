//! The `infer` binary killed with SIGKILL at random moments while it tracks and writes its
//! results: every result file then in the output folder is whole (the bytes an uninterrupted
//! run writes) or absent.
//!
//! `OMNITRACK_FAULT_KILLS` sets the number of kills (default 20), `OMNITRACK_FAULT_SEED` the
//! seed of the kill moments (default: the clock; the test prints it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use omnitrack_data::rng::Rng;
use omnitrack_data::synth::{self, SynthConfig, SynthSequence, SynthSplit};

/// Sequences tracked by each run.
const SEQUENCES: u32 = 2;

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The shipped network: trained, so the result files have rows.
fn shipped_checkpoint() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../checkpoints/small-synth")
}

/// Small synthetic test sequences in the MOTChallenge layout, of the classic world the shipped
/// network was first trained on, so that it finds people in every one.
fn dataset(root: &Path) {
    let config = SynthConfig {
        width: 256,
        height: 64,
        frames: 3,
        style: synth::StyleChoice::Classic,
        ..SynthConfig::default()
    };
    for i in 0..SEQUENCES {
        let seq =
            SynthSequence::for_split(&config, synth::DEFAULT_SEED, SynthSplit::Test, i).unwrap();
        seq.write_mot(&root.join(seq.name()), &|_| {}).unwrap();
    }
}

fn infer(checkpoint: &Path, data: &Path, out: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_infer"));
    cmd.arg("--checkpoint")
        .arg(checkpoint)
        .arg("--input")
        .arg(data)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    cmd
}

/// The files of a folder by name.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .map(|e| e.unwrap().path())
                .filter(|p| p.is_file())
                .map(|p| {
                    let name = p.file_name().unwrap().to_string_lossy().into_owned();
                    (name, std::fs::read(&p).unwrap())
                })
                .collect()
        })
        .unwrap_or_default()
}

/// How many entries `out` holds, temporary files included.
fn entries(out: &Path) -> usize {
    std::fs::read_dir(out).map_or(0, |d| d.count())
}

/// Kills `child` at `deadline`, or, when `on_write`, as soon as a file appears in `out` (a
/// result file just written, or one being written); returns whether it was still running.
fn kill_at(child: &mut Child, out: &Path, deadline: Instant, on_write: bool) -> bool {
    loop {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        if Instant::now() >= deadline || (on_write && entries(out) > 0) {
            child.kill().unwrap(); // SIGKILL on Unix
            child.wait().unwrap();
            return true;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

#[test]
fn a_killed_run_leaves_each_result_file_whole_or_absent() {
    let kills = env_or("OMNITRACK_FAULT_KILLS", 20);
    let clock = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    let seed = env_or("OMNITRACK_FAULT_SEED", clock.as_millis() as u64);
    eprintln!("{kills} kills, OMNITRACK_FAULT_SEED={seed}");
    let mut rng = Rng::new(seed);
    let dir = tempfile::tempdir().unwrap();
    let (ckpt, data) = (shipped_checkpoint(), dir.path().join("data"));
    dataset(&data);

    let started = Instant::now();
    let whole = dir.path().join("whole");
    assert!(infer(&ckpt, &data, &whole).status().unwrap().success());
    let took = started.elapsed();
    let reference = files(&whole);
    let results = reference.keys().filter(|n| n.ends_with(".txt")).count();
    assert_eq!(results, SEQUENCES as usize, "{:?}", reference.keys());
    // A result file with no rows would be whole even if cut short.
    assert!(reference.values().all(|bytes| !bytes.is_empty()));
    assert!(reference.contains_key("metrics.json"));

    let (mut killed, mut partial) = (0, 0);
    for i in 0..kills {
        let out = dir.path().join(format!("killed-{i}"));
        let mut child = infer(&ckpt, &data, &out).spawn().unwrap();
        // Every other kill strikes at a random moment of the run, the rest at its first write.
        let on_write = i % 2 == 0;
        let delay = took.mul_f64(if on_write { 2.0 } else { rng.unit() });
        let deadline = Instant::now() + delay;
        killed += u64::from(kill_at(&mut child, &out, deadline, on_write));
        let left = files(&out);
        for (name, bytes) in &left {
            if name.ends_with(".tmp") {
                continue;
            }
            assert!(
                reference.get(name) == Some(bytes),
                "{name} is not whole after kill {i}"
            );
        }
        partial += usize::from(!left.is_empty() && left.len() < reference.len());
    }
    eprintln!(
        "{killed} of {kills} runs killed before their end ({took:?} each), {partial} of them \
         with some result files written"
    );
    assert!(killed > 0, "no run was killed before its end");
}
