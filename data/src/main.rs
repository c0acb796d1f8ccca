//! `data`: data-set tools — generate the synthetic panoramic data set, and draw contact sheets
//! of any data set's ground truth.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use omnitrack_data::dataset::split::{detect_format, read_sequence, select_sequences};
use omnitrack_data::dataset::{Format, Loaded, ReadOptions};
use omnitrack_data::synth::{
    DEFAULT_SEED, DEFAULT_TRAIN_SEQUENCES, StyleChoice, SynthConfig, SynthSequence, SynthSplit,
};
use omnitrack_data::write_preview;

/// Data-set tools of OmniTrack++: make the synthetic 360° data set, check and preview any
/// MOTChallenge-layout or JRDB data set.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Generate synthetic 360° panorama sequences in the MOTChallenge layout
    /// (OUT/SEQ/{img1/000001.jpg…, gt/gt.txt, seqinfo.ini}).
    Synth(SynthArgs),
    /// Write contact sheets (a few frames with the ground truth drawn) of a data set's
    /// sequences: OUT/SEQ.png.
    Preview(PreviewArgs),
    /// Read every sequence of a data set and report frames, boxes and identities; exits
    /// non-zero on the first bad file.
    Check(CheckArgs),
}

#[derive(Debug, clap::Args)]
struct CheckArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Also load every image as training does, to find corrupt or wrong-size files (slower).
    #[arg(long)]
    decode: bool,
}

#[derive(Debug, clap::Args)]
struct DataArgs {
    /// Data-set root: MOTChallenge sequence folders, or a JRDB split folder.
    #[arg(long)]
    data: PathBuf,
    /// Format of the root (detected when absent: JRDB if it has images/image_stitched).
    #[arg(long, value_parser = parse_format)]
    format: Option<Format>,
    /// Only these sequences (comma-separated names), as in `infer` and `eval`. Default: all
    /// of them.
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    seqs: Vec<String>,
    /// Leave out bad frames (a missing, truncated, empty, undecodable or wrong-size image) and
    /// bad ground-truth lines, counted in a warning, instead of failing.
    #[arg(long)]
    skip_bad_frames: bool,
    /// JRDB: keep severely and fully occluded boxes too.
    #[arg(long)]
    all_occlusions: bool,
}

#[derive(Debug, clap::Args)]
struct PreviewArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Output folder for the PNG sheets.
    #[arg(long)]
    out: PathBuf,
    /// Frames per sheet, spread over the sequence.
    #[arg(long, default_value_t = 6)]
    frames: usize,
}

#[derive(Debug, clap::Args)]
struct SynthArgs {
    /// Output folder (created if missing); one sub-folder per sequence.
    #[arg(long)]
    out: PathBuf,
    /// Number of sequences (at least 1).
    #[arg(long, default_value_t = DEFAULT_TRAIN_SEQUENCES,
          value_parser = clap::value_parser!(u32).range(1..))]
    sequences: u32,
    /// Frames per sequence.
    #[arg(long, default_value_t = SynthConfig::default().frames)]
    frames: usize,
    /// Image width in pixels (the full 360°).
    #[arg(long, default_value_t = SynthConfig::default().width)]
    width: u32,
    /// Image height in pixels (at most the width).
    #[arg(long, default_value_t = SynthConfig::default().height)]
    height: u32,
    /// Base seed; train and test sequences of one base seed never share a seed.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Which split's sequences to make: train and test share their families of surroundings
    /// and body models (train adds patchwork to 30 % of its sequences); heldout uses families
    /// that neither uses (corridor and wall surroundings, the bulky body).
    #[arg(long, value_enum, default_value_t = Split::Train)]
    split: Split,
    /// World family: random (drawn per sequence from the split's families), one surroundings
    /// family (field, street, campus, corridor, wall, patchwork; people and camera still vary),
    /// or classic (the generator's first, fixed world, as earlier releases drew it).
    #[arg(long, default_value = "random")]
    style: StyleChoice,
    /// Under `--split train --style random`: the share of sequences drawn as the classic world
    /// instead (0 to 1).
    #[arg(long, value_name = "SHARE", default_value_t = SynthConfig::default().classic_share)]
    classic_share: f64,
    /// Mean number of people in view at once.
    #[arg(long, default_value_t = SynthConfig::default().crowd)]
    crowd: f64,
    /// Frames per second.
    #[arg(long, default_value_t = SynthConfig::default().frame_rate)]
    fps: f64,
    /// Scale of the camera's yaw, pitch, roll and bobbing (0 = still camera).
    #[arg(long, default_value_t = SynthConfig::default().motion_scale)]
    motion: f64,
    /// Also write OUT/SEQ.preview.png: six frames with the ground truth drawn.
    #[arg(long)]
    preview: bool,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Split {
    Train,
    Test,
    Heldout,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Synth(args) => synth(&args),
        Command::Preview(args) => preview(&args),
        Command::Check(args) => check(&args),
    }
}

/// The error and its causes on one line, leaving out a cause its parent already quotes.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !line.contains(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
    }
    line
}

fn parse_format(s: &str) -> std::result::Result<Format, String> {
    s.parse()
}

/// Reads the sequences `args` selects, printing a warning line for each that had bad items
/// left out.
fn load(args: &DataArgs) -> Result<Vec<Loaded>> {
    let format = args.format.unwrap_or_else(|| detect_format(&args.data));
    // A test split has no ground truth; `infer` reads it too.
    let options = ReadOptions {
        skip_bad_frames: args.skip_bad_frames,
        require_labels: false,
        visible_only: !args.all_occlusions,
        ..ReadOptions::default()
    };
    let names = select_sequences(&args.data, format, &options, &args.seqs)?;
    let mut out = Vec::with_capacity(names.len());
    for name in &names {
        let loaded = read_sequence(&args.data, name, format, &options)?;
        if !loaded.warnings.is_empty() {
            eprintln!("warning: {name}: {}", loaded.warnings);
        }
        out.push(loaded);
    }
    Ok(out)
}

fn preview(args: &PreviewArgs) -> Result<()> {
    anyhow::ensure!(args.frames >= 1, "--frames must be at least 1");
    let loaded = load(&args.data)?;
    for l in &loaded {
        let path = args.out.join(format!("{}.png", l.sequence.name));
        let skipped = write_preview(&l.sequence, args.frames, args.data.skip_bad_frames, &path)?;
        if !skipped.is_empty() {
            eprintln!("warning: {}: {skipped}", l.sequence.name);
        }
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// Loads every frame of `sequence` as training and `infer` do (decoded, with the sequence's
/// size); returns the number of bad images when skipping them, else fails on the first.
fn decode_all(sequence: &omnitrack_data::sequence::Sequence, skip: bool) -> Result<usize> {
    let bar = progress_bar(sequence.len() as u64);
    bar.set_message(sequence.name.clone());
    let mut bad = 0;
    for frame in &sequence.frames {
        match sequence.load_frame(frame) {
            Ok(_) => {}
            Err(e) if skip => {
                bar.suspend(|| eprintln!("warning: {e}"));
                bad += 1;
            }
            Err(e) => return Err(e.into()),
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(bad)
}

fn check(args: &CheckArgs) -> Result<()> {
    let loaded = load(&args.data)?;
    let mut skipped = 0;
    for l in &loaded {
        let s = &l.sequence;
        if args.decode {
            skipped += decode_all(s, args.data.skip_bad_frames)?;
        }
        let ids: std::collections::HashSet<u64> = s
            .frames
            .iter()
            .flat_map(|f| f.annotations.iter().map(|a| a.id))
            .collect();
        println!(
            "{}: {} frames, {}x{}, {} boxes, {} identities",
            s.name,
            s.len(),
            s.width,
            s.height,
            s.annotation_count(),
            ids.len()
        );
        skipped += l.warnings.skipped;
    }
    println!("{} sequences, {skipped} bad items left out", loaded.len());
    Ok(())
}

fn synth(args: &SynthArgs) -> Result<()> {
    let config = SynthConfig {
        width: args.width,
        height: args.height,
        frames: args.frames,
        frame_rate: args.fps,
        crowd: args.crowd,
        motion_scale: args.motion,
        style: args.style,
        classic_share: args.classic_share,
        ..SynthConfig::default()
    };
    config
        .validate()
        .map_err(|m| anyhow::anyhow!("invalid synthetic data settings: {m}"))?;
    let split = match args.split {
        Split::Train => SynthSplit::Train,
        Split::Test => SynthSplit::Test,
        Split::Heldout => SynthSplit::Heldout,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let total = u64::from(args.sequences) * args.frames as u64;
    let bar = progress_bar(total);
    for i in 0..args.sequences {
        let sequence = SynthSequence::for_split(&config, args.seed, split, i)?;
        bar.set_message(sequence.name().to_string());
        bar.suspend(|| eprintln!("{}: {}", sequence.name(), sequence.family()));
        // Frames finish on several threads; counting them one by one keeps the bar monotonic.
        sequence.write_mot(&args.out.join(sequence.name()), &|_| bar.inc(1))?;
        if args.preview {
            write_sequence_preview(sequence, &args.out)?;
        }
    }
    bar.finish_and_clear();
    eprintln!(
        "wrote {} {split} sequences of {} frames to {}",
        args.sequences,
        args.frames,
        args.out.display()
    );
    Ok(())
}

fn write_sequence_preview(sequence: SynthSequence, out: &Path) -> Result<()> {
    let path = out.join(format!("{}.preview.png", sequence.name()));
    write_preview(&sequence.into_sequence()?, 6, false, &path)?;
    Ok(())
}

fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    if let Ok(style) = ProgressStyle::with_template(
        "{msg:>18} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}
