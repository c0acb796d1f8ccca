//! `eval`: scores tracker results against ground truth with HOTA, CLEAR, Identity (as
//! TrackEval) and OSPA(2) (as the JRDB toolkit).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use omnitrack_eval::{
    Evaluation, Format, Options, PairedComparison, Preproc, discover, evaluate_jobs,
};

/// Scores multi-object tracking results: HOTA, DetA, AssA, LocA, MOTA, MOTP, IDF1, … exactly as
/// TrackEval computes them, and OSPA(2) as the JRDB toolkit does.
#[derive(Debug, Parser)]
#[command(name = "eval", version)]
struct Args {
    /// Ground-truth root: MOTChallenge sequence folders (SEQ/gt/gt.txt and SEQ/seqinfo.ini)
    /// or, with --format jrdb, a JRDB root (labels/labels_2d_stitched/SEQ.json).
    #[arg(long)]
    gt: PathBuf,
    /// Folder of result files, one SEQ.txt per sequence; a missing file means the tracker
    /// output nothing for that sequence.
    #[arg(long)]
    pred: PathBuf,
    /// File layout: mot (frames from 1, `frame,id,x,y,w,h,conf,-1,-1,-1`) or jrdb (stitched
    /// label JSON, KITTI-like results with frames from 0).
    #[arg(long, value_enum, default_value_t = FormatArg::Mot)]
    format: FormatArg,
    /// Also write the metrics as JSON: {"SEQ": {...}, ..., "COMBINED": {...}}.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// A second folder of result files (another tracker or mode) to compare with --pred: after
    /// the table, per-sequence differences of HOTA, DetA, AssA, IDF1, MOTA and OSPA, their mean
    /// ± standard error, and the sequences that got better or worse.
    #[arg(long, value_name = "DIR")]
    baseline: Option<PathBuf>,
    /// Evaluate only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    seqs: Vec<String>,
    /// MOTChallenge ground-truth preprocessing. auto (default): mot17 for a sequence whose
    /// ground truth has every class in 1-13 and every visibility between 0 and 1 (MOT16/17/20,
    /// DanceTrack), none otherwise (MOT15/TUD-style, class -1 or world coordinates);
    /// mot17/mot20: TrackEval's distractor removal and pedestrian-only ground truth;
    /// none: only rows with flag 0 are ignored. JRDB ground truth is always filtered as the
    /// JRDB toolkit does.
    #[arg(long, value_enum, default_value_t = PreprocArg::Auto)]
    preproc: PreprocArg,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Do not print the metrics table (a --baseline comparison is still printed).
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FormatArg {
    Mot,
    Jrdb,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum PreprocArg {
    Auto,
    Mot17,
    Mot20,
    None,
}

fn run(args: Args) -> anyhow::Result<()> {
    let format = match args.format {
        FormatArg::Mot => Format::Mot,
        FormatArg::Jrdb => Format::Jrdb,
    };
    let preproc = match args.preproc {
        PreprocArg::Auto => None,
        PreprocArg::Mot17 => Some(Preproc::Mot17),
        PreprocArg::Mot20 => Some(Preproc::Mot20),
        PreprocArg::None => Some(Preproc::None),
    };
    if format == Format::Jrdb && preproc.is_some() {
        bail!("--preproc applies to --format mot only");
    }
    let threads = match args.threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let opts = Options {
        format,
        preproc,
        seqs: args.seqs,
        threads,
    };
    let evaluation = evaluate(&args.gt, &args.pred, &opts)?;
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{}: cannot create folder", dir.display()))?;
        }
        std::fs::write(path, evaluation.to_json())
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let comparison = match &args.baseline {
        Some(dir) => {
            let baseline = evaluate(&args.gt, dir, &opts)
                .with_context(|| format!("--baseline {}", dir.display()))?;
            Some(PairedComparison::new(&evaluation, &baseline)?)
        }
        None => None,
    };
    if !args.quiet {
        print!("{}", evaluation.table());
    }
    if let Some(c) = comparison {
        print!("{}", c.table());
    }
    Ok(())
}

/// Scores `pred` against `gt`, with a warning when sequences have no result file: they score as
/// empty outputs, which is right for a tracker that found nothing and wrong for a forgotten file.
fn evaluate(gt: &Path, pred: &Path, opts: &Options) -> anyhow::Result<Evaluation> {
    let jobs = discover(gt, pred, opts)?;
    let evaluation = evaluate_jobs(&jobs, opts)?;
    // After the evaluation, so that a failing run still ends with its one error line.
    let missing: Vec<&str> = jobs
        .iter()
        .filter(|j| !j.has_results())
        .map(|j| j.name.as_str())
        .collect();
    if let Some(first) = missing.first() {
        eprintln!(
            "eval: warning: {}: no result file for {} of {} sequence(s) (first: {first}.txt); \
             scored as empty tracker outputs",
            pred.display(),
            missing.len(),
            jobs.len()
        );
    }
    Ok(evaluation)
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eval: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
