//! `infer`: tracks a panoramic data set with a trained OmniTrack++ network, writes the result
//! files, evaluates them when ground truth is present, and optionally draws the tracks.
//!
//! Checks run cheapest first — the input data set, then the checkpoint, then loading the
//! network — so a mistyped path fails before any slow work.

mod cli;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use omnitrack_data::dataset::{self, Format, ReadOptions};
use omnitrack_data::sequence::Sequence;
use omnitrack_data::synth::{self, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_infer::run_dir::{self, RUNS_DIR, ResolvedCheckpoint};
use omnitrack_infer::{
    Branch, FrameModel, InferError, ManagerConfig, Mode, network, track_dataset, visualize, writer,
};
use omnitrack_infer::{FrameEvent, TrackOptions};

use crate::cli::Cli;

/// Sub-folder of the output folder that receives the generated synthetic test split.
const SYNTH_DIR: &str = "synth-test";
/// The thresholds a run used, in the output folder.
const TRACKER_FILE: &str = "tracker.json";

fn main() -> ExitCode {
    match run(&Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A data set to track: its root, layout and the selected sequences.
#[derive(Debug)]
struct Input {
    root: PathBuf,
    format: Format,
    sequences: Vec<Sequence>,
}

fn run(cli: &Cli) -> Result<()> {
    let given_config = cli
        .tracker_config
        .as_deref()
        .map(|path| ManagerConfig::from_json_file(path).map(|config| (path, config)))
        .transpose()?;
    let given = cli
        .input
        .as_deref()
        .map(|root| read_input(root, cli.format, &cli.seqs, cli.skip_bad_frames))
        .transpose()?;
    if given.is_none() && cli.format == Some(Format::Jrdb) {
        bail!(
            "--format jrdb needs --input: the synthetic test split is in the MOTChallenge layout"
        );
    }
    let runs = Path::new(RUNS_DIR);
    let checkpoint = run_dir::resolve_checkpoint(cli.checkpoint.as_deref(), runs)?;
    let (config, thresholds) = thresholds(given_config, &checkpoint, cli.mode)?;
    let mut model = network::load(&checkpoint, cli.norm)?;
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| run_dir::default_out_dir(runs));
    writer::prepare_out_dir(&out).context("the output folder cannot be written")?;
    let input = match given {
        Some(input) => input,
        None => synthetic_input(&out.join(SYNTH_DIR), &cli.seqs)?,
    };
    let options = TrackOptions {
        config,
        mode: cli.mode,
        skip_bad_frames: cli.skip_bad_frames,
    };
    write_tracker_config(&out, &options.config_for(model.as_ref()))?;
    eprintln!(
        "checkpoint {checkpoint}, mode {}, thresholds {thresholds}, {} sequence(s) from {}",
        cli.mode,
        input.sequences.len(),
        input.root.display()
    );
    track_and_report(&input, model.as_mut(), &options, cli.visualize, &out)
}

/// The thresholds to track with and where they come from: `given` (`--tracker-config`), else
/// the file `checkpoint` ships for `mode`, else the built-in ones.
fn thresholds(
    given: Option<(&Path, ManagerConfig)>,
    checkpoint: &ResolvedCheckpoint,
    mode: Mode,
) -> Result<(ManagerConfig, String)> {
    if let Some((path, config)) = given {
        return Ok((config, path.display().to_string()));
    }
    Ok(match checkpoint.tracker_config(mode)? {
        Some((path, config)) => {
            let source = format!("{} (tuned for this network)", path.display());
            (config, source)
        }
        None => (ManagerConfig::default(), "built in".to_string()),
    })
}

/// Writes the thresholds of this run to `<out>/tracker.json`, a `--tracker-config` file that
/// reproduces it.
fn write_tracker_config(out: &Path, used: &ManagerConfig) -> Result<()> {
    let path = out.join(TRACKER_FILE);
    let json = serde_json::to_string_pretty(used)?;
    omnitrack_data::durable::write_atomic(&path, format!("{json}\n").as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Tracks `input` with `model`, writes the result files (and, with `visualize`, the drawn
/// frames) under `out`, and evaluates them when there is ground truth.
fn track_and_report(
    input: &Input,
    model: &mut dyn FrameModel,
    options: &TrackOptions,
    visualize: bool,
    out: &Path,
) -> Result<()> {
    let started = Instant::now();
    let bar = progress_bar(frame_count(&input.sequences));
    let mut tally = Tally::default();
    let mut observe = |e: &FrameEvent<'_>| -> omnitrack_infer::Result<()> {
        if e.index == 0 {
            bar.set_message(e.sequence.name.clone());
        }
        bar.inc(1);
        tally.count(e, &bar);
        if visualize {
            visualize::write_event(out, e)?;
        }
        Ok(())
    };
    let written = track_dataset(
        model,
        &input.sequences,
        options,
        out,
        input.format,
        &mut observe,
    )
    .map_err(|e| stopped_by(e, out))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let frames: usize = written.iter().map(|w| w.frames).sum();
    println!(
        "tracked {frames} frames of {} sequence(s) in {secs:.1} s ({:.2} frames/s); results in {}",
        written.len(),
        frames as f64 / secs.max(1e-9),
        out.display()
    );
    tally.print(options.mode);
    evaluate(input, out)?;
    if visualize {
        println!("drawn frames in {}", visualize::vis_dir(out).display());
    }
    Ok(())
}

/// What the frames of a run add up to, for the lines after it.
#[derive(Debug, Default)]
struct Tally {
    /// Frames per branch: E2E, TBD, ensemble.
    branches: [usize; 3],
    /// Frames whose image could not be read.
    unreadable: usize,
    /// The first of them.
    first_unreadable: Option<String>,
}

impl Tally {
    /// Counts frame `e`; names the first frame that could not be read as it happens.
    fn count(&mut self, e: &FrameEvent<'_>, bar: &ProgressBar) {
        if let Some(branch) = e.result.branch {
            self.branches[match branch {
                Branch::E2e => 0,
                Branch::Tbd => 1,
                Branch::Ensemble => 2,
            }] += 1;
        }
        let Err(error) = e.image else {
            return;
        };
        self.unreadable += 1;
        if self.first_unreadable.is_none() {
            // `suspend`, not `println`: a hidden bar (stderr not a terminal) drops its lines.
            bar.suspend(|| {
                eprintln!(
                    "warning: {error}; tracked as a frame in which nothing was seen (only the \
                     first such frame is named)"
                );
            });
            self.first_unreadable = Some(error.to_string());
        }
    }

    fn print(&self, mode: Mode) {
        if let Some(first) = &self.first_unreadable {
            println!(
                "{} frame(s) could not be read and were tracked unseen; the first: {first}",
                self.unreadable
            );
        }
        if mode == Mode::Auto {
            let [e2e, tbd, ensemble] = self.branches;
            println!("branches chosen: e2e {e2e}, tbd {tbd}, ensemble {ensemble} frames");
        }
    }
}

/// The error that stopped tracking; for a frame that could not be read, with what was kept and
/// how to go on.
fn stopped_by(error: InferError, out: &Path) -> anyhow::Error {
    match error {
        InferError::Frame { .. } => anyhow::anyhow!(
            "{error}; the sequences finished before it have their result files in {}; to track \
             such a frame as one in which nothing was seen, run again with --skip-bad-frames",
            out.display()
        ),
        other => other.into(),
    }
}

/// Reads the sequences of the data-set root `root` (only `seqs` when not empty). With
/// `skip_bad_frames` a frame whose image is missing is left out, with a warning line.
fn read_input(
    root: &Path,
    format: Option<Format>,
    seqs: &[String],
    skip_bad_frames: bool,
) -> Result<Input> {
    if !root.is_dir() {
        bail!("{}: input folder not found", root.display());
    }
    let format = format.unwrap_or_else(|| dataset::split::detect_format(root));
    let options = ReadOptions {
        require_labels: false,
        skip_bad_frames,
        ..ReadOptions::default()
    };
    let names = dataset::split::select_sequences(root, format, &options, seqs)?;
    let sequences = names
        .iter()
        .map(|name| {
            let loaded = dataset::split::read_sequence(root, name, format, &options)?;
            if !loaded.warnings.is_empty() {
                eprintln!("warning: {name}: {}", loaded.warnings);
            }
            let mut sequence = loaded.sequence;
            sequence.validate(&root.join(name))?;
            // Result files are named after the folder, as the evaluators look them up.
            sequence.name.clone_from(name);
            Ok(sequence)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Input {
        root: root.to_path_buf(),
        format,
        sequences,
    })
}

/// Generates the default synthetic test split into `dir` (MOTChallenge layout) and reads it.
fn synthetic_input(dir: &Path, seqs: &[String]) -> Result<Input> {
    let config = SynthConfig::default();
    let count = synth::DEFAULT_TEST_SEQUENCES;
    let bar = progress_bar(config.frames as u64 * u64::from(count));
    for index in 0..count {
        let seq = SynthSequence::for_split(&config, synth::DEFAULT_SEED, SynthSplit::Test, index)?;
        bar.set_message(format!("generating {}", seq.name()));
        let done = bar.position();
        seq.write_mot(&dir.join(seq.name()), &|n| {
            bar.set_position(done + n as u64)
        })?;
    }
    bar.finish_and_clear();
    read_input(dir, Some(Format::Mot), seqs, false)
}

/// A progress bar over `frames` frames showing the rate in frames/s (hidden when stderr is not
/// a terminal).
fn progress_bar(frames: u64) -> ProgressBar {
    let bar = ProgressBar::new(frames);
    let template = "{msg} [{bar:30}] {pos}/{len} frames, {per_sec}, ETA {eta}";
    if let Ok(style) = ProgressStyle::with_template(template) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

fn frame_count(sequences: &[Sequence]) -> u64 {
    sequences.iter().map(|s| s.len() as u64).sum()
}

/// Prints the metrics table of the sequences that have ground truth and writes
/// `<out>/metrics.json`; says which sequences it leaves out for having none.
fn evaluate(input: &Input, out: &Path) -> Result<()> {
    let (scored, unscored): (Vec<&Sequence>, Vec<&Sequence>) = input
        .sequences
        .iter()
        .partition(|s| has_ground_truth(input, &s.name));
    if scored.is_empty() {
        println!("no ground truth: not evaluated");
        return Ok(());
    }
    if let Some(first) = unscored.first() {
        println!(
            "no ground truth for {} of {} sequence(s) (first: {}): the metrics cover the other {}",
            unscored.len(),
            input.sequences.len(),
            first.name,
            scored.len()
        );
    }
    let options = omnitrack_eval::Options {
        format: input.format.into(),
        preproc: None,
        seqs: scored.iter().map(|s| s.name.clone()).collect(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let jobs = omnitrack_eval::discover_selected(&input.root, out, &options)?;
    let evaluation = omnitrack_eval::evaluate_jobs(&jobs, &options)?;
    println!("{}", evaluation.table());
    let path = out.join("metrics.json");
    omnitrack_data::durable::write_atomic(&path, evaluation.to_json().as_bytes())?;
    println!("metrics written to {}", path.display());
    Ok(())
}

/// Whether sequence `name` of the input has a ground-truth file.
fn has_ground_truth(input: &Input, name: &str) -> bool {
    match input.format {
        Format::Mot => input.root.join(name).join("gt").join("gt.txt").is_file(),
        Format::Jrdb => dataset::jrdb::label_path(&input.root, name).is_file(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnitrack_infer::GroundTruthModel;

    /// A data-set root with one small synthetic sequence; returns its name.
    fn dataset(root: &Path) -> String {
        add_sequence(root, 0)
    }

    /// Writes the small synthetic test sequence `index` under `root`; returns its name.
    fn add_sequence(root: &Path, index: u32) -> String {
        let config = SynthConfig {
            width: 256,
            height: 64,
            frames: 10,
            ..SynthConfig::default()
        };
        let seq = SynthSequence::for_split(&config, synth::DEFAULT_SEED, SynthSplit::Test, index)
            .unwrap();
        seq.write_mot(&root.join(seq.name()), &|_| {}).unwrap();
        seq.name().to_string()
    }

    #[test]
    fn tracks_evaluates_and_draws_a_data_set() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("data");
        let name = dataset(&root);
        let input = read_input(&root, None, &[], false).unwrap();
        assert_eq!(input.format, Format::Mot);
        let mut model = GroundTruthModel::new(&input.sequences, 0.03);
        let out = dir.path().join("out");
        track_and_report(
            &input,
            &mut model,
            &TrackOptions::new(Mode::Auto),
            true,
            &out,
        )
        .unwrap();
        assert!(out.join(format!("{name}.txt")).is_file());
        let metrics = std::fs::read_to_string(out.join("metrics.json")).unwrap();
        assert!(metrics.contains("\"COMBINED\"") && metrics.contains("\"HOTA\""));
        let frames = std::fs::read_dir(out.join("vis").join(&name))
            .unwrap()
            .count();
        assert_eq!(frames, 10);
        assert!(visualize::frame_path(&out, &name, 1).is_file());
    }

    #[test]
    fn without_ground_truth_nothing_is_evaluated() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("data");
        let name = dataset(&root);
        std::fs::remove_file(root.join(&name).join("gt").join("gt.txt")).unwrap();
        let input =
            read_input(&root, Some(Format::Mot), std::slice::from_ref(&name), false).unwrap();
        assert_eq!(input.sequences[0].annotation_count(), 0);
        let mut model = GroundTruthModel::new(&input.sequences, 0.0);
        let out = dir.path().join("out");
        track_and_report(
            &input,
            &mut model,
            &TrackOptions::new(Mode::Tbd),
            false,
            &out,
        )
        .unwrap();
        assert!(out.join(format!("{name}.txt")).is_file());
        assert!(!out.join("metrics.json").exists());
        assert!(!out.join("vis").exists());
    }

    #[test]
    fn sequences_with_ground_truth_are_evaluated_without_those_lacking_it() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("data");
        let (with, without) = (add_sequence(&root, 0), add_sequence(&root, 1));
        std::fs::remove_file(root.join(&without).join("gt").join("gt.txt")).unwrap();
        let input = read_input(&root, Some(Format::Mot), &[], false).unwrap();
        let mut model = GroundTruthModel::new(&input.sequences, 0.0);
        let out = dir.path().join("out");
        let options = TrackOptions::new(Mode::Tbd);
        track_and_report(&input, &mut model, &options, false, &out).unwrap();
        assert!(out.join(format!("{without}.txt")).is_file());
        let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
        let metrics: serde_json::Value = serde_json::from_str(&text).unwrap();
        let mut keys: Vec<&str> = metrics
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        keys.sort_unstable();
        assert_eq!(keys, ["COMBINED", with.as_str()]);
    }

    #[test]
    fn an_unreadable_frame_stops_the_run_or_is_tracked_unseen() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("data");
        let name = dataset(&root);
        let bad = root.join(&name).join("img1").join("000004.jpg");
        std::fs::write(&bad, b"not an image").unwrap();
        let input = read_input(&root, None, &[], false).unwrap();
        let out = dir.path().join("out");
        let mut model = GroundTruthModel::new(&input.sequences, 0.03);
        let stop = TrackOptions::new(Mode::Auto);
        let err = track_and_report(&input, &mut model, &stop, false, &out).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("000004.jpg") && msg.contains("--skip-bad-frames"),
            "{msg}"
        );
        let skip = TrackOptions {
            skip_bad_frames: true,
            ..stop
        };
        let mut model = GroundTruthModel::new(&input.sequences, 0.03);
        track_and_report(&input, &mut model, &skip, true, &out).unwrap();
        let rows = std::fs::read_to_string(out.join(format!("{name}.txt"))).unwrap();
        assert!(!rows.is_empty() && rows.lines().all(|l| !l.starts_with("4,")));
        assert!(out.join("metrics.json").is_file());
        let drawn = std::fs::read_dir(out.join("vis").join(&name)).unwrap();
        assert_eq!(drawn.count(), 9);
        assert!(!visualize::frame_path(&out, &name, 4).exists());
    }

    #[test]
    fn a_missing_image_stops_the_reading_unless_bad_frames_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let name = dataset(dir.path());
        std::fs::remove_file(dir.path().join(&name).join("img1/000004.jpg")).unwrap();
        let err = read_input(dir.path(), None, &[], false).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("000004.jpg") && msg.contains("missing image"),
            "{msg}"
        );
        let input = read_input(dir.path(), None, &[], true).unwrap();
        let numbers: Vec<u32> = input.sequences[0].frames.iter().map(|f| f.number).collect();
        assert_eq!(numbers, [1, 2, 3, 5, 6, 7, 8, 9, 10]);
    }

    #[test]
    fn unknown_sequences_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let name = dataset(dir.path());
        let err = read_input(dir.path(), None, &["other".into()], false).unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains("other") && msg.contains(&name), "{msg}");
    }
}
