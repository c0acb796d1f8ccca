//! A long fuzz campaign over every parser of the workspace (`tests::fuzz`).
//!
//! `cargo run --release -p tests --example fuzz -- [--cases N] [--seed S] [--target NAME]`
//! `cargo run --release -p tests --example fuzz -- --target NAME --replay FILE`
//!
//! Each parser runs in a child process of its own, so that an abort (which no `catch_unwind`
//! sees) is found and counted, and so that each peak resident memory (`VmHWM`) is the parser's.
//! A child that runs past its time limit is killed and counted as a hang; a single input that
//! takes over a second is counted as a hang too. Inputs that panic, hang or are refused without
//! naming their file are written to the temporary folder to be replayed.

use std::io::Write as _;
use std::panic::AssertUnwindSafe;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use proptest::strategy::{Strategy, ValueTree};
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use tests::fuzz::{Scratch, Target, targets};

/// An input slower than this is a hang.
const SLOW: Duration = Duration::from_secs(1);

struct Args {
    cases: u64,
    seed: u64,
    target: Option<String>,
    replay: Option<std::path::PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        cases: 100_000,
        seed: 1,
        target: None,
        replay: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let number = || {
            value
                .parse::<u64>()
                .map_err(|_| format!("{flag}: not a number: {value}"))
        };
        match flag.as_str() {
            "--cases" => args.cases = number()?,
            "--seed" => args.seed = number()?,
            "--target" => args.target = Some(value),
            "--replay" => args.replay = Some(value.into()),
            _ => return Err(format!("unknown option {flag}")),
        }
    }
    Ok(args)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = match (&args.target, &args.replay) {
        (Some(name), Some(file)) => replay(name, file),
        (Some(name), None) => child(&args, name),
        (None, None) => parent(&args),
        (None, Some(_)) => Err("--replay needs --target".into()),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What one child found, as it prints it on its last line.
#[derive(Debug, Default)]
struct Found {
    cases: u64,
    panics: u64,
    unnamed: u64,
    hangs: u64,
    slowest_ms: f64,
    peak_kib: u64,
    seconds: f64,
}

impl Found {
    fn line(&self, name: &str) -> String {
        format!(
            "RESULT {name} {} {} {} {} {:.2} {} {:.1}",
            self.cases,
            self.panics,
            self.unnamed,
            self.hangs,
            self.slowest_ms,
            self.peak_kib,
            self.seconds
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.strip_prefix("RESULT ")?.split(' ').collect();
        Some(Self {
            cases: f.get(1)?.parse().ok()?,
            panics: f.get(2)?.parse().ok()?,
            unnamed: f.get(3)?.parse().ok()?,
            hangs: f.get(4)?.parse().ok()?,
            slowest_ms: f.get(5)?.parse().ok()?,
            peak_kib: f.get(6)?.parse().ok()?,
            seconds: f.get(7)?.parse().ok()?,
        })
    }
}

/// Runs every target in a child process and prints a table; `Ok(false)` when anything was
/// found.
fn parent(args: &Args) -> Result<bool, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    println!(
        "| parser | inputs | panics | aborts | hangs | unnamed refusals | slowest input | peak RSS | time |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut clean = true;
    for target in targets() {
        let mut child = Command::new(&exe)
            .args(["--target", target.name])
            .args(["--cases", &args.cases.to_string()])
            .args(["--seed", &args.seed.to_string()])
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| e.to_string())?;
        // Generous: the slowest parser takes well under 10 ms an input.
        let limit = Duration::from_millis(args.cases.saturating_mul(10)) + Duration::from_secs(120);
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
                break Some(status);
            }
            if start.elapsed() > limit {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut out = String::new();
        if let Some(mut stdout) = child.stdout.take() {
            let _ = std::io::Read::read_to_string(&mut stdout, &mut out);
        }
        let found = out.lines().rev().find_map(Found::parse);
        let (aborts, hangs) = match (&status, &found) {
            (None, _) => (0, 1),
            (Some(s), Some(f)) if s.success() || s.code() == Some(1) => (0, f.hangs),
            _ => (1, 0),
        };
        let f = found.unwrap_or_default();
        clean &= f.panics == 0 && f.unnamed == 0 && aborts == 0 && hangs == 0;
        println!(
            "| {} | {} | {} | {aborts} | {hangs} | {} | {:.2} ms | {:.1} MiB | {:.0} s |",
            target.name,
            f.cases,
            f.panics,
            f.unnamed,
            f.slowest_ms,
            f.peak_kib as f64 / 1024.0,
            f.seconds
        );
        let _ = std::io::stdout().flush();
    }
    Ok(clean)
}

/// Runs `args.cases` inputs of one target in this process.
fn child(args: &Args, name: &str) -> Result<bool, String> {
    let (index, target) = targets()
        .into_iter()
        .enumerate()
        .find(|(_, t)| t.name == name)
        .ok_or_else(|| format!("no target {name}"))?;
    std::panic::set_hook(Box::new(|_| {}));
    let scratch = Scratch::new().map_err(|e| e.to_string())?;
    let mut seed = [0u8; 32];
    seed[..8].copy_from_slice(&args.seed.to_le_bytes());
    seed[8..16].copy_from_slice(&(index as u64).to_le_bytes());
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &seed),
    );
    let inputs = target.inputs();
    let mut found = Found::default();
    let start = Instant::now();
    for case in 0..args.cases {
        let input = inputs
            .new_tree(&mut runner)
            .map_err(|e| e.to_string())?
            .current();
        let t0 = Instant::now();
        let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| target.check(&scratch, &input)));
        let took = t0.elapsed();
        found.slowest_ms = found.slowest_ms.max(took.as_secs_f64() * 1e3);
        let kind = match outcome {
            Err(_) => {
                found.panics += 1;
                Some("panic")
            }
            Ok(Err(message)) => {
                eprintln!("{message}");
                found.unnamed += 1;
                Some("unnamed")
            }
            Ok(Ok(())) => None,
        };
        if let Some(kind) = kind {
            keep(&target, kind, case, &input);
        }
        if took > SLOW {
            found.hangs += 1;
            keep(&target, "hang", case, &input);
        }
        found.cases += 1;
    }
    found.seconds = start.elapsed().as_secs_f64();
    found.peak_kib = peak_kib();
    println!("{}", found.line(name));
    Ok(found.panics + found.unnamed + found.hangs == 0)
}

/// Runs one kept input again, and prints how it ended and how long it took.
fn replay(name: &str, file: &std::path::Path) -> Result<bool, String> {
    let target = targets()
        .into_iter()
        .find(|t| t.name == name)
        .ok_or_else(|| format!("no target {name}"))?;
    let input = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    let scratch = Scratch::new().map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| target.check(&scratch, &input)));
    let took = t0.elapsed();
    println!("{name}: {outcome:?} in {:.2} ms", took.as_secs_f64() * 1e3);
    Ok(matches!(outcome, Ok(Ok(()))) && took <= SLOW)
}

/// Writes an input that found something to the temporary folder, and says where.
fn keep(target: &Target, kind: &str, case: u64, input: &[u8]) {
    let dir = std::env::temp_dir().join("omnitrack-fuzz");
    let path = dir.join(format!("{}-{kind}-{case}.bin", target.name));
    if std::fs::create_dir_all(&dir)
        .and_then(|()| std::fs::write(&path, input))
        .is_ok()
    {
        eprintln!("{}: {kind}: input kept in {}", target.name, path.display());
    }
}

/// Peak resident memory of this process in KiB (`VmHWM`), 0 where unknown.
fn peak_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}
