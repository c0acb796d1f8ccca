//! `train`: trains OmniTrack++ (with no arguments: the `small` preset on the built-in synthetic
//! panoramas for 30 minutes on the CPU).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use omnitrack_data::clip::AugmentLevel;
use omnitrack_data::synth::StyleChoice;
use omnitrack_infer::run_dir::{RUNS_DIR, given_checkpoint};
use omnitrack_model::DssmLevels;
use omnitrack_model::Preset;
use omnitrack_model::check_input_size;
use omnitrack_train::checkpoint::{BEST_DIR, CHECKPOINT_DIR, read_state};
use omnitrack_train::config::{
    BackboneWeights, Budget, DataSource, NetworkChange, SyntheticData, TrainConfig,
};
use omnitrack_train::devices::DeviceSpec;
use omnitrack_train::step::ClipStats;
use omnitrack_train::trainer::{Progress, Trainer};
use omnitrack_train::{ValidationMetrics, ValidationReport};

/// The backend `infer` tracks on (Flex, or wgpu / CUDA by this crate's features), with autodiff.
type Backend = burn::backend::Autodiff<omnitrack_infer::network::InferBackend>;

/// Train the OmniTrack++ panoramic tracker.
///
/// With no arguments: generates the synthetic panoramic data set (8 training and 2 held-out
/// validation sequences), trains the `small` preset on the CPU for 30 minutes, validates with
/// HOTA/DetA/AssA/IDF1/MOTA on the held-out sequences, and leaves a run folder under `runs/`
/// (checkpoint, train.csv, val.csv, curves.svg) that `infer` uses by default.
#[derive(Parser, Debug)]
#[command(version, about, long_about)]
struct Cli {
    /// Data-set root in the MOTChallenge layout (QuadTrack, BipTrack) or a JRDB root; the
    /// synthetic panoramas when absent.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Layout of --data.
    #[arg(long, default_value = "mot", value_parser = ["mot", "jrdb"])]
    format: String,
    /// Validation sequences of --data, comma-separated (default: JRDB's validation list, or the
    /// last sequence).
    #[arg(long, value_delimiter = ',')]
    val: Vec<String>,
    /// Synthetic data: training sequences (at least 1).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..))]
    train_sequences: u32,
    /// Synthetic data: validation sequences, of the training sequences' families (0: no
    /// validation). The best network is chosen on them.
    #[arg(long, default_value_t = 2)]
    val_sequences: u32,
    /// Synthetic data: sequences of the held-out families (surroundings and body models that
    /// no training sequence uses), scored at every validation beside it (0: none).
    #[arg(long, default_value_t = 2)]
    heldout_sequences: u32,
    /// Synthetic data: world family, as `data synth --style`: random (per sequence; 30 % of the
    /// training sequences are patchwork), one surroundings family (field, street, campus,
    /// corridor, wall, patchwork) or classic.
    #[arg(long, default_value = "random")]
    style: StyleChoice,
    /// Synthetic data under `--style random`: the share of training sequences drawn as the
    /// classic world instead (0 to 1, default 0), so that a fine-tune on the varied worlds keeps
    /// seeing the classic one. Validation sequences continue the training split and draw it too.
    #[arg(long, value_name = "SHARE", default_value_t = 0.0, value_parser = share,
        conflicts_with = "resume")]
    classic_share: f64,
    /// Do not score a training sequence at every validation. By default its HOTA is printed
    /// and logged (`train_HOTA` in val.csv) beside validation's, so memorising shows.
    #[arg(long)]
    no_train_score: bool,
    /// Synthetic data: frames per sequence.
    #[arg(long, default_value_t = 150)]
    frames: usize,
    /// Network preset: tiny, small or paper.
    #[arg(long, default_value = "small")]
    preset: Preset,
    /// Stop after N passes over the training clips (at least 1).
    #[arg(long, conflicts_with_all = ["max_steps", "minutes"],
          value_parser = clap::value_parser!(u64).range(1..))]
    epochs: Option<u64>,
    /// Stop after N optimizer steps (at least 1), of --devices × --grad-accum clips each.
    #[arg(long, conflicts_with = "minutes", value_parser = clap::value_parser!(u64).range(1..))]
    max_steps: Option<u64>,
    /// Wall-clock budget in minutes (default 30; a positive number): the schedule is fitted to
    /// it and the run stops with a checkpoint when it is spent.
    #[arg(long, value_parser = positive_minutes)]
    minutes: Option<f64>,
    /// Run folder (default: a new folder under runs/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in --out (or the latest run under runs/) from its checkpoint.
    #[arg(long)]
    resume: bool,
    /// Start from the network of a checkpoint instead of a random initialisation, e.g. to
    /// fine-tune checkpoints/small-synth on JRDB: a run folder (its best/, else its
    /// checkpoint/) or a checkpoint folder. The optimizer, schedule and logs start afresh; the
    /// network must be the one --preset and the ablation flags describe.
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Start the backbone from a torchvision ResNet state dict (.pth, .pt or .safetensors) of
    /// the preset's depth, such as the ImageNet weights (docs/development.md, "Training at the paper's
    /// scale"); nothing is downloaded. Its name and SHA-256 are saved with the run.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["resume", "init"])]
    backbone_weights: Option<PathBuf>,
    /// Freeze the backbone's BatchNorm layers, statistics and affine map (`true` or `false`;
    /// the flag alone is `true`). Default: frozen for `--preset paper` with
    /// --backbone-weights, as DETR-family trainers keep pretrained norms at batch 1, where one
    /// image's statistics are too noisy; otherwise trained.
    #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
    freeze_backbone_bn: Option<bool>,
    /// Seed of initialisation, noise and clip sampling.
    #[arg(long, default_value_t = 2025)]
    seed: u64,
    /// Peak learning rate (default: the preset's; 1e-3 for small, 2e-4 for tiny and paper).
    #[arg(long)]
    lr: Option<f64>,
    /// Weight of the focal class term of the loss, against L1 5 and GIoU 2 (default 1, as the
    /// reference code; Deformable DETR uses 2). From scratch, 2 brought the first validation
    /// with HOTA > 0 600–1000 steps earlier, one run against three (docs/results.md, "Class
    /// weight 2 from scratch, not adopted").
    #[arg(long, value_name = "W", conflicts_with = "resume", value_parser = positive_weight)]
    class_weight: Option<f64>,
    /// Frames per training clip (default: the preset's; 2 for small and tiny, 3 for paper).
    #[arg(long)]
    clip_len: Option<usize>,
    /// Steps between checkpoints.
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Minutes between validations.
    #[arg(long)]
    validate_every: Option<f64>,
    /// Training frames over which the backbone's BatchNorm statistics are re-estimated before
    /// each validation and the last checkpoint (0: keep the running averages of training).
    /// `infer --norm running` uses them; validation, like `infer` by default, normalises each
    /// frame with its own statistics. With --resume it replaces the run's setting.
    #[arg(long)]
    bn_calibration_frames: Option<usize>,
    /// Leave out training clips with a frame that cannot be read (a corrupt or missing image)
    /// instead of stopping; the summary counts them. With --resume it turns this on for the
    /// run.
    #[arg(long)]
    skip_bad_frames: bool,
    /// Network input size HxW in pixels, replacing the preset's (e.g. `--preset paper
    /// --input-size 800x1536`, the paper's training size); both multiples of 32, the backbone's
    /// stride at S5.
    #[arg(long, value_name = "HxW", value_parser = parse_input_size)]
    input_size: Option<[usize; 2]>,
    /// Ablation (Table 3): no DynamicSSM block.
    #[arg(long, alias = "no-dynamic-ssm")]
    no_dssm: bool,
    /// Ablation (Table 7): the backbone levels that carry a DynamicSSM block, any non-empty
    /// comma-separated subset of s3, s4, s5 (default: s4).
    #[arg(long, value_name = "STAGES")]
    dssm_at: Option<DssmLevels>,
    /// Ablation (Table 8): DynamicSSM without its distortion-aware deformable convolution.
    #[arg(long)]
    no_dconv: bool,
    /// Ablation (Table 8): DynamicSSM without its multi-directional S6 (state-space) layer.
    #[arg(long)]
    no_ssm: bool,
    /// Ablation (Table 8): DynamicSSM without the fusion with its convolutional branch.
    #[arg(long)]
    no_fusion: bool,
    /// Ablation (Table 4): purely learned instances instead of selecting them from the
    /// encoder's tokens.
    #[arg(long)]
    no_query_selection: bool,
    /// Ablation (Table 3): no ExpertTrack Memory (a tracklet's content is its last embedding).
    #[arg(long)]
    no_memory: bool,
    /// Ablation (Table 3): no FlexiTrack instances (no track feedback).
    #[arg(long)]
    no_flexitrack: bool,
    /// Ablation (Table 4): no denoising instances.
    #[arg(long)]
    no_denoising: bool,
    /// Clips each device trains per optimizer step, their gradients averaged (gradient
    /// accumulation, at least 1; default 1). With --resume it replaces the run's setting.
    #[arg(long, value_name = "K", value_parser = at_least_one)]
    grad_accum: Option<usize>,
    /// Train data-parallel: N devices, or a comma-separated list of GPU device indices (e.g.
    /// `0,1`). Each device trains its own clips; the gradients are averaged over all of them
    /// and the optimizer steps once. On the CPU, N training threads (at most one per core).
    /// Default: one device, or with --resume the run's number.
    #[arg(long, value_name = "N|LIST")]
    devices: Option<DeviceSpec>,
    /// Clips per episode of the walks through the training sequences: consecutive clips of an
    /// episode continue each other, and the ExpertTrack Memory's banks carry from one to the
    /// next, so the memory trains as it runs (0: every clip on its own, with empty banks;
    /// default 8).
    #[arg(long, value_name = "N")]
    walk_clips: Option<usize>,
    /// Walks side by side, taken in turn (at least, and rounded up to a multiple of, the clips
    /// of a step): consecutive steps then train different sequences, rather than one sequence
    /// and one augmentation for a whole episode (1: one walk per clip of a step; default 8).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    walks: Option<u64>,
    /// Augmentation of the training clips: off; light (360° roll, mirror, colour jitter); or
    /// full (light plus vertical zoom, blur, motion blur, sensor noise, JPEG re-encoding and
    /// cut-out). Default: full on the synthetic data, light on --data. May change at --resume.
    #[arg(long, value_name = "LEVEL")]
    augment: Option<AugmentLevel>,
    /// No progress bar (one line per validation only).
    #[arg(long)]
    quiet: bool,
}

fn main() {
    if let Err(err) = run(Cli::parse()) {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    let (run_dir, mut config) = if cli.resume {
        resumed(&cli)?
    } else {
        (new_run_dir(&cli), config_from(&cli)?)
    };
    let fresh = !cli.resume && cli.init.is_none();
    if fresh && cli.preset == Preset::Paper && config.backbone_weights.is_none() {
        eprintln!(
            "warning: the paper's ResNet-50 starts from ImageNet weights; without \
             --backbone-weights it trains from a random initialisation"
        );
    }
    if let Some(dir) = &cli.init {
        let found = given_checkpoint(dir).with_context(|| "--init")?;
        println!("starting from the network in {}", found.display());
        config.init = Some(found);
    }
    let gpu = omnitrack_infer::network::GPU_BACKEND;
    let spec = cli
        .devices
        .clone()
        .unwrap_or(DeviceSpec::Count(config.devices));
    let devices = spec.devices::<Backend>(gpu)?;
    if let Some(gpu) = gpu {
        for device in &devices {
            omnitrack_model::device::probe::<Backend>(gpu, device)?;
        }
    }
    config.devices = devices.len();
    let config_weights = config.backbone_weights.clone();
    let trainer = Trainer::<Backend>::on_devices(config, &run_dir, cli.resume, devices);
    // A resumed run reads the data set its state records, which the command line does not name.
    let trainer = if cli.resume {
        trainer.with_context(|| format!("cannot resume {}", run_dir.display()))?
    } else {
        trainer?
    };
    if let (Some(report), Some(weights)) = (trainer.backbone_load(), &config_weights) {
        println!(
            "backbone weights: {} tensors loaded from {}, 0 missing, 0 unexpected ({} classifier \
             and counter entries skipped)",
            report.loaded,
            weights.path.display(),
            report.skipped
        );
    }
    let data = trainer.data();
    println!("run folder: {}", run_dir.display());
    println!(
        "training on {}; validating on {}",
        data.train_size(),
        data.val_size()
    );
    if let Some(heldout) = data.heldout_size() {
        println!("scoring beside it the held-out families: {heldout}");
    }
    if let Some(probe) = &data.train_probe {
        let names: Vec<&str> = probe.sequences.iter().map(|s| s.name.as_str()).collect();
        println!("and the training sequence {}", names.join(", "));
    }
    if let Some(warning) = data.warning() {
        eprintln!("warning: {warning}");
    }
    if !data.skipped.is_empty() {
        eprintln!("warning: reading the data set: {}", data.skipped);
    }
    let mut progress = Bar::new(cli.quiet);
    let summary = trainer.run(&mut progress)?;
    progress.bar.finish_and_clear();
    let resumed = match summary.since_resume {
        Some((from, part)) => format!(
            "; {} of them in {:.1} min since the resume at step {from}",
            part.steps,
            part.seconds / 60.0
        ),
        None => String::new(),
    };
    println!(
        "trained {} steps in {:.1} min{resumed} ({} non-finite steps skipped)",
        summary.steps,
        summary.seconds / 60.0,
        summary.non_finite
    );
    if summary.unreadable_clips > 0 {
        println!(
            "{} training clips left out: a frame could not be read",
            summary.unreadable_clips
        );
    }
    if let Some(m) = summary.validation {
        println!("validation: {}", metrics_line(&m));
    }
    println!(
        "checkpoint: {}",
        summary.run_dir.join(CHECKPOINT_DIR).display()
    );
    if let Some(best) = summary.best {
        println!(
            "best validation: HOTA {:.2} at step {}, network in {} (what infer uses)",
            100.0 * best.hota,
            best.step,
            summary.run_dir.join(BEST_DIR).display()
        );
    }
    Ok(())
}

/// A wall-clock budget: a finite number of minutes above 0 (NaN would never stop the run).
fn positive_minutes(text: &str) -> Result<f64, String> {
    positive(text, "a number of minutes")
}

/// A loss weight: finite and above 0 (0 would drop the term, NaN poison every step).
fn positive_weight(text: &str) -> Result<f64, String> {
    positive(text, "a loss weight")
}

/// A share of sequences: a number from 0 to 1.
fn share(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a share from 0 to 1, got `{text}`")),
    }
}

/// `text` as a finite number above 0; `what` names it in the error.
fn positive(text: &str, what: &str) -> Result<f64, String> {
    let value: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not {what}"))?;
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!("expected {what} above 0, got `{text}`"))
    }
}

fn config_from(cli: &Cli) -> Result<TrainConfig> {
    let mut c = TrainConfig::for_preset(cli.preset);
    c.seed = cli.seed;
    c.budget = Budget::Minutes(30.0);
    apply_run_flags(cli, &mut c);
    c.data = match &cli.data {
        Some(data) => DataSource::Dir {
            path: data.clone(),
            format: cli.format.clone(),
            val: cli.val.clone(),
        },
        None if cli.classic_share > 0.0 && cli.style != StyleChoice::Random => {
            bail!("--classic-share needs --style random, whose families it replaces in part")
        }
        None => DataSource::Synthetic(SyntheticData {
            train: cli.train_sequences,
            val: cli.val_sequences,
            frames: cli.frames,
            seed: omnitrack_data::synth::DEFAULT_SEED,
            heldout: cli.heldout_sequences,
            style: cli.style,
            classic_share: cli.classic_share,
        }),
    };
    if let Some(lr) = cli.lr {
        c.schedule.base_lr = lr;
    }
    if let Some(w) = cli.class_weight {
        c.criterion.loss.class_weight = w;
    }
    if let Some(n) = cli.clip_len {
        c.clip_len = n;
    }
    if let Some(n) = cli.checkpoint_every {
        c.checkpoint_every = n.max(1);
    }
    if let Some(m) = cli.validate_every {
        c.validate_every_minutes = m;
    }
    if let Some(n) = cli.walk_clips {
        c.walk_clips = n;
    }
    if let Some(n) = cli.walks {
        c.walks = n as usize;
    }
    c.score_train_sequence = !cli.no_train_score;
    // Real images vary on their own; the synthetic ones need the full set.
    if matches!(c.data, DataSource::Dir { .. }) && cli.augment.is_none() {
        c.augment = AugmentLevel::Light;
    }
    if let Some(path) = &cli.backbone_weights {
        c.backbone_weights = Some(BackboneWeights::of(path)?);
    }
    let frozen_by_default = cli.preset == Preset::Paper && cli.backbone_weights.is_some();
    NetworkChange::FreezeBackboneBn(frozen_by_default).apply(&mut c.model);
    for change in network_changes(cli) {
        change.apply(&mut c.model);
    }
    Ok(c)
}

/// The changes to the preset's network that the flags ask for.
fn network_changes(cli: &Cli) -> Vec<NetworkChange> {
    use NetworkChange::*;
    let switches = [
        (cli.no_dssm, NoDssm),
        (cli.no_memory, NoMemory),
        (cli.no_flexitrack, NoFlexiTrack),
        (cli.no_denoising, NoDenoising),
        (cli.no_dconv, NoDconv),
        (cli.no_ssm, NoSsm),
        (cli.no_fusion, NoFusion),
        (cli.no_query_selection, NoQuerySelection),
    ];
    let switches = switches.into_iter().filter(|(on, _)| *on).map(|(_, c)| c);
    switches
        .chain(cli.dssm_at.map(DssmAt))
        .chain(cli.input_size.map(InputSize))
        .chain(cli.freeze_backbone_bn.map(FreezeBackboneBn))
        .collect()
}

/// Reads `HxW` (e.g. `800x1536`) and checks it suits the backbone.
fn parse_input_size(s: &str) -> Result<[usize; 2], String> {
    let (h, w) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not HxW, such as 800x1536"))?;
    let side = |v: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("`{s}` is not HxW, such as 800x1536"))
    };
    let size = [side(h)?, side(w)?];
    check_input_size(size).map_err(|e| e.to_string())?;
    Ok(size)
}

/// The flags that apply to a new and a resumed run alike: the budget, the BatchNorm
/// calibration, leaving out unreadable clips and the clips per step.
fn apply_run_flags(cli: &Cli, config: &mut TrainConfig) {
    config.skip_bad_frames |= cli.skip_bad_frames;
    if let Some(b) = budget(cli) {
        config.budget = b;
    }
    if let Some(n) = cli.bn_calibration_frames {
        config.bn_calibration_frames = n;
    }
    if let Some(k) = cli.grad_accum {
        config.grad_accum = k;
    }
    if let Some(level) = cli.augment {
        config.augment = level;
    }
}

fn at_least_one(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".to_string()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("`{s}` is not a whole number")),
    }
}

fn budget(cli: &Cli) -> Option<Budget> {
    cli.max_steps
        .map(Budget::Steps)
        .or(cli.epochs.map(Budget::Epochs))
        .or(cli.minutes.map(Budget::Minutes))
}

/// The run folder and configuration of a resumed run; a budget flag extends it.
fn resumed(cli: &Cli) -> Result<(PathBuf, TrainConfig)> {
    let run_dir = match &cli.out {
        Some(dir) => dir.clone(),
        None => latest_run(Path::new(RUNS_DIR))?,
    };
    let state_path = run_dir.join(CHECKPOINT_DIR).join("state.json");
    let mut config = read_state(&state_path)?.config;
    NetworkChange::check_kept(&network_changes(cli), &config.model)
        .with_context(|| format!("cannot resume {}", run_dir.display()))?;
    apply_run_flags(cli, &mut config);
    Ok((run_dir, config))
}

fn latest_run(root: &Path) -> Result<PathBuf> {
    let entries = std::fs::read_dir(root)
        .with_context(|| format!("{}: no runs to resume", root.display()))?;
    let newest = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter_map(|p| {
            let m = p
                .join(CHECKPOINT_DIR)
                .join("state.json")
                .metadata()
                .ok()?
                .modified()
                .ok()?;
            Some((m, p))
        })
        .max();
    match newest {
        Some((_, p)) => Ok(p),
        None => bail!("{}: no run with a checkpoint to resume", root.display()),
    }
}

fn new_run_dir(cli: &Cli) -> PathBuf {
    if let Some(dir) = &cli.out {
        return dir.clone();
    }
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from("runs").join(format!("train-{secs}-{}", cli.preset))
}

fn metrics_line(m: &ValidationMetrics) -> String {
    format!(
        "HOTA {:.2}  DetA {:.2}  AssA {:.2}  IDF1 {:.2}  MOTA {:.2}",
        100.0 * m.hota,
        100.0 * m.deta,
        100.0 * m.assa,
        100.0 * m.idf1,
        100.0 * m.mota
    )
}

/// The progress bar: step, loss, it/s, ETA. Hidden with `--quiet` or when stderr is not a
/// terminal; its lines (validations, notes) are then printed plainly, so logs keep them.
struct Bar {
    bar: ProgressBar,
    /// Where the bar cannot be drawn (stderr not a terminal, no `--quiet`), a plain line every
    /// [`PLAIN_EVERY`], so a log shows the run going on long before its first validation; the
    /// time and step of the last such line (or of the start).
    plain: Option<(Instant, u64)>,
}

/// How often a run without a terminal prints a progress line.
const PLAIN_EVERY: Duration = Duration::from_secs(60);

impl Bar {
    fn new(quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(0)
        };
        let style = ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} {per_sec} ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        let plain = (!quiet && bar.is_hidden()).then(|| (Instant::now(), 0));
        Self { bar, plain }
    }
}

impl Progress for Bar {
    fn step(&mut self, step: u64, total: u64, stats: &ClipStats) {
        self.bar.set_length(total);
        self.bar.set_position(step);
        self.bar.set_message(format!("loss {:.3}", stats.loss));
        if let Some((at, from)) = self.plain.filter(|(at, _)| at.elapsed() >= PLAIN_EVERY) {
            let rate = step.saturating_sub(from) as f64 / at.elapsed().as_secs_f64();
            println!(
                "step {step}/{total}: loss {:.3}, {rate:.2} steps/s",
                stats.loss
            );
            self.plain = Some((Instant::now(), step));
        }
    }

    fn validated(&mut self, step: u64, report: &ValidationReport) {
        let mut line = format!("step {step}: {}", metrics_line(&report.val));
        if let Some(h) = report.heldout {
            line += &format!(" | held-out families: HOTA {:.2}", 100.0 * h.hota);
        }
        if let Some(t) = report.train_hota {
            line += &format!(" | training sequence: HOTA {:.2}", 100.0 * t);
        }
        if self.bar.is_hidden() {
            println!("{line}");
        } else {
            self.bar.println(line);
        }
    }

    fn note(&mut self, message: &str) {
        if self.bar.is_hidden() {
            eprintln!("{message}");
        } else {
            self.bar.println(message);
        }
    }
}
