//! The training loop (docs/architecture.md, "One frame"): clips in order from the seeded clip
//! loader, one AdamW update per clip, checkpoints, logs, periodic validation and the wall-clock
//! budget.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::AutodiffModule;
use burn::optim::Optimizer;
use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::ClipLoader;
use omnitrack_data::rng::mix64;
use omnitrack_infer::Mode;
use omnitrack_model::backbone::TorchvisionLoad;
use omnitrack_model::backbone::precise_stats::recalibrate;
use omnitrack_model::omnitrack::{OmniTrack, OmniTrackConfig};
use omnitrack_model::ops::TrackerBackend;

use crate::checkpoint::{self, BestValidation, NonFiniteCounters, TrainState};
use crate::config::{Budget, TrainConfig};
use crate::data::RunData;
use crate::log::{CsvLog, LogTable, VALIDATION_COLUMNS, ValidationMetrics};
use crate::optim::{self, TrainOptimizer};
use crate::plot::{Curves, plot_curves};
use crate::schedule::{Schedule, fit_to_budget};
use crate::step::{ClipStats, clip_loss, image_tensor};
use crate::validation::validate;
use crate::{Result, TrainError};

/// Columns of the training log after `step`.
pub const TRAIN_COLUMNS: [&str; 11] = [
    "lr",
    "loss",
    "class",
    "bbox",
    "giou",
    "denoising",
    "proposals",
    "grad_norm",
    "tracks",
    "objects",
    "seconds",
];

/// Steps measured before a wall-clock budget fixes the schedule's length.
const PROBE_STEPS: u64 = 20;

/// What the caller sees of each step and validation.
pub trait Progress {
    /// After a step (or a skipped one, `stats.loss` non-finite).
    fn step(&mut self, step: u64, total: u64, stats: &ClipStats);
    /// After a validation.
    fn validated(&mut self, step: u64, metrics: &ValidationMetrics);
    /// A one-line notice.
    fn note(&mut self, message: &str);
}

/// Steps and wall-clock time of a stretch of training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stretch {
    /// Optimizer steps done.
    pub steps: u64,
    /// Wall-clock seconds (those of earlier invocations as their checkpoints recorded them).
    pub seconds: f64,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Steps done over the whole run.
    pub steps: u64,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// A resumed run: the step it resumed from, and what this invocation trained since.
    pub since_resume: Option<(u64, Stretch)>,
    /// The last validation.
    pub validation: Option<ValidationMetrics>,
    /// The best validation (its network is in `best/`).
    pub best: Option<BestValidation>,
    /// Skipped non-finite steps.
    pub non_finite: u64,
    /// Training clips left out because a frame could not be read (`skip_bad_frames`) in this
    /// invocation.
    pub unreadable_clips: usize,
    /// The run folder.
    pub run_dir: PathBuf,
}

/// A run in progress.
pub struct Trainer<B: AutodiffBackend> {
    config: TrainConfig,
    device: B::Device,
    run_dir: PathBuf,
    model: OmniTrack<B>,
    optim: TrainOptimizer<B>,
    state: TrainState,
    data: RunData,
    loader: ClipLoader,
    train_log: CsvLog,
    val_log: CsvLog,
    started: Instant,
    /// Wall-clock seconds spent in earlier invocations (a resumed run keeps its budget).
    seconds_before: f64,
    /// The step a resumed run started from.
    resumed_at: Option<u64>,
    /// Step and metrics of the latest validation.
    last_validation: Option<(u64, ValidationMetrics)>,
    /// What loading the backbone weights did, if this invocation loaded them.
    backbone_load: Option<TorchvisionLoad>,
}

impl<B> Trainer<B>
where
    B: AutodiffBackend + TrackerBackend,
    B::InnerBackend: TrackerBackend,
{
    /// Starts a new run in `run_dir`, or resumes the one there.
    pub fn new(
        config: TrainConfig,
        run_dir: &Path,
        resume: bool,
        device: B::Device,
    ) -> Result<Self> {
        B::seed(&device, config.seed);
        let mut model = config.model.init::<B>(&device)?;
        let mut optim = config.optim.init::<B>();
        let mut state = fresh_state(&config)?;
        let mut backbone_load = None;
        if resume {
            let loaded =
                checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(run_dir, &model, &device)?;
            model = model.load_record(loaded.model);
            optim = optim.load_record(loaded.optimizer);
            state = loaded.state;
        } else if let Some(init) = &config.init {
            let record = init_network::<B>(&config, init, &model, &device)?;
            model = model.load_record(record);
        } else if let Some(weights) = &config.backbone_weights {
            backbone_load = Some(load_backbone(&mut model, &weights.path)?);
        }
        // After the checks above, so that a refused start leaves no empty run folder; for the
        // same reason a new folder goes again when its data are refused.
        let new_folder = !run_dir.exists();
        std::fs::create_dir_all(run_dir).map_err(|e| TrainError::io(run_dir, e))?;
        let data =
            RunData::prepare(&config.data, config.skip_bad_frames, run_dir).inspect_err(|_| {
                if new_folder {
                    let _ = std::fs::remove_dir_all(run_dir);
                }
            })?;
        let loader = ClipLoader::new(
            Arc::new(data.train.clone()),
            &config.clip_config(),
            sampler_position(&state),
        )?;
        let (train_log, val_log) = open_logs(run_dir, resume, state.step)?;
        let seconds_before = state
            .config
            .get("seconds")
            .and_then(|v| v.as_f64())
            .unwrap_or(0.0);
        if resume {
            // The budget (and the other flags a resume may change) hold for the rest of the
            // run, so a later resume without them goes on with them.
            state.config = config_json(&config)?;
        }
        let resumed_at = resume.then_some(state.step);
        let mut trainer = Self {
            config,
            device,
            run_dir: run_dir.to_path_buf(),
            model,
            optim,
            state,
            data,
            loader,
            train_log,
            val_log,
            started: Instant::now(),
            seconds_before,
            resumed_at,
            last_validation: None,
            backbone_load,
        };
        trainer.fit_schedule()?;
        Ok(trainer)
    }

    /// The sequences the run trains and validates on.
    pub fn data(&self) -> &RunData {
        &self.data
    }

    /// What loading `TrainConfig::backbone_weights` did, in a new run that loaded them.
    pub fn backbone_load(&self) -> Option<TorchvisionLoad> {
        self.backbone_load
    }

    /// Trains until the budget is spent, validating and checkpointing on the way, and ends with
    /// a checkpoint and a validation.
    pub fn run(mut self, progress: &mut dyn Progress) -> Result<RunSummary> {
        let mut last_val = self.elapsed();
        while !self.finished() {
            if let Err(e) = self.train_step(progress) {
                return Err(self.stopped_by(e));
            }
            if self.state.step.is_multiple_of(self.config.checkpoint_every) {
                self.save()?;
            }
            if self.elapsed() - last_val >= self.config.validate_every_minutes * 60.0
                && !self.finished()
            {
                self.validate(progress)?;
                last_val = self.elapsed();
                self.fit_schedule()?;
            }
        }
        if self.last_validation.map(|v| v.0) != Some(self.state.step) {
            self.validate(progress)?;
        }
        self.save()?;
        let since_resume = self.resumed_at.map(|from| {
            let stretch = Stretch {
                steps: self.state.step - from,
                seconds: self.started.elapsed().as_secs_f64(),
            };
            (from, stretch)
        });
        Ok(RunSummary {
            steps: self.state.step,
            seconds: self.elapsed(),
            since_resume,
            validation: self.last_validation.map(|v| v.1),
            best: self.state.best,
            non_finite: self.state.non_finite.total,
            unreadable_clips: self.loader.stats().skipped.skipped,
            run_dir: self.run_dir.clone(),
        })
    }

    /// The error a step failed with. A frame that cannot be read is bad data, not a broken
    /// run: the steps done since the last checkpoint are saved first, so that the run resumes
    /// from here once the file is fixed, or with `skip_bad_frames`.
    fn stopped_by(&mut self, error: TrainError) -> TrainError {
        match error {
            TrainError::UnreadableFrame { .. } => self.save().err().unwrap_or(error),
            other => other,
        }
    }

    fn train_step(&mut self, progress: &mut dyn Progress) -> Result<()> {
        let t0 = Instant::now();
        let skipped_before = self.loader.stats().skipped.skipped;
        let clip = self
            .loader
            .next_clip()
            .map_err(|error| TrainError::UnreadableFrame {
                error,
                step: self.state.step,
                run_dir: self.run_dir.clone(),
            })?;
        if skipped_before == 0
            && let Some(first) = self.loader.stats().skipped.messages.first()
        {
            progress.note(&format!(
                "a training clip was left out (a frame cannot be read): {first}; the run's \
                 summary counts all of them"
            ));
        }
        B::seed(&self.device, step_seed(self.config.seed, self.state.step));
        let (loss, mut stats) =
            clip_loss(&self.model, &self.config.criterion, &clip, &self.device)?;
        let step = self.state.step;
        let lr = self.state.schedule.lr_at(step);
        let mut grad_norm = f64::NAN;
        if stats.loss.is_finite() {
            let grads = loss.backward();
            let model = self.model.clone();
            let backbone_lr = self.state.schedule.backbone_lr_at(step);
            let (model, norm) = optim::apply(
                &self.config.optim,
                &mut self.optim,
                model,
                grads,
                lr,
                backbone_lr,
            );
            self.model = model;
            grad_norm = norm;
            self.state.non_finite.consecutive = 0;
        } else {
            self.state.non_finite.total += 1;
            self.state.non_finite.consecutive += 1;
        }
        self.state.step += 1;
        self.state.sampler = serde_json::json!({ "position": self.loader.position() });
        let seconds = t0.elapsed().as_secs_f64();
        self.train_log
            .append(step, &log_row(lr, &stats, grad_norm, seconds))?;
        stats.loss = if grad_norm.is_nan() {
            f64::NAN
        } else {
            stats.loss
        };
        progress.step(self.state.step, self.state.schedule.total_steps, &stats);
        if self.state.non_finite.consecutive >= self.config.max_non_finite {
            return Err(TrainError::NonFinite {
                consecutive: self.state.non_finite.consecutive,
                run_dir: self.run_dir.clone(),
            });
        }
        if self.state.step == PROBE_STEPS {
            self.fit_schedule()?;
        }
        Ok(())
    }

    /// Fits the schedule to the run's length under its budget ([`Schedule::refit`]), which a
    /// resume may have changed. A wall-clock budget is turned into steps at the time per step
    /// so far, once [`PROBE_STEPS`] steps have measured it.
    fn fit_schedule(&mut self) -> Result<()> {
        let done = self.state.step;
        let total = match self.config.budget {
            Budget::Steps(n) => n,
            Budget::Epochs(epochs) => {
                let frames = self.data.train_size().frames;
                epochs * (frames / self.config.clip_len.max(1)) as u64
            }
            Budget::Minutes(minutes) => {
                if done < PROBE_STEPS {
                    return Ok(());
                }
                let per_step = self.elapsed() / done as f64;
                let left = (minutes - self.elapsed() / 60.0).max(0.0);
                match fit_to_budget(left, per_step) {
                    Ok(more) => done + more,
                    // Less than a step left: the run ends at once.
                    Err(_) => return Ok(()),
                }
            }
        };
        self.state.schedule = self.state.schedule.refit(done, total)?;
        Ok(())
    }

    fn finished(&self) -> bool {
        match self.config.budget {
            Budget::Steps(n) => self.state.step >= n,
            Budget::Epochs(_) => self.state.step >= self.state.schedule.total_steps,
            Budget::Minutes(m) => self.elapsed() >= m * 60.0,
        }
    }

    fn elapsed(&self) -> f64 {
        self.seconds_before + self.started.elapsed().as_secs_f64()
    }

    fn save(&mut self) -> Result<()> {
        self.state.config["seconds"] = serde_json::json!(self.elapsed());
        checkpoint::save::<B, _, _>(&self.run_dir, &self.model, &self.optim, &self.state)?;
        Ok(())
    }

    /// Re-estimates the backbone's BatchNorm statistics on evenly spread training frames. A
    /// frame that cannot be read is left out with a notice naming the first such file: the
    /// other frames still give a valid estimate, and none at all leaves the running averages.
    fn recalibrate_norms(&mut self, progress: &mut dyn Progress) {
        let clip = self.config.clip_config();
        let (h, w) = (clip.input_height, clip.input_width);
        let (mut unread, mut first) = (0usize, None);
        let frames = self
            .data
            .calibration_frames(self.config.bn_calibration_frames, &clip)
            .filter_map(
                |f| match f.and_then(|f| image_tensor::<B>(&f, h, w, &self.device)) {
                    Ok(t) => Some(t),
                    Err(e) => {
                        unread += 1;
                        first.get_or_insert(e);
                        None
                    }
                },
            );
        let used = recalibrate(&mut self.model.backbone, frames);
        if let Some(e) = first {
            progress.note(&format!(
                "BatchNorm statistics re-estimated on {used} frames; {unread} that could not be \
                 read were left out, the first: {e}"
            ));
        }
    }

    fn validate(&mut self, progress: &mut dyn Progress) -> Result<()> {
        self.recalibrate_norms(progress);
        if self.data.val.is_empty() {
            return Ok(());
        }
        let out = self
            .run_dir
            .join("val")
            .join(format!("step-{:07}", self.state.step));
        let summary = match validate(
            self.model.valid(),
            self.config.extend_fraction,
            &self.device,
            &self.data,
            Mode::Auto,
            &out,
        ) {
            Ok(summary) => summary,
            // A failed validation costs its figures, never the run.
            Err(e) => {
                progress.note(&format!(
                    "validation at step {} failed, training goes on: {e}",
                    self.state.step
                ));
                return Ok(());
            }
        };
        let metrics = ValidationMetrics {
            hota: summary.hota,
            deta: summary.det_a,
            assa: summary.ass_a,
            idf1: summary.idf1,
            mota: summary.mota,
        };
        self.val_log.append(self.state.step, &metrics.values())?;
        self.last_validation = Some((self.state.step, metrics));
        // Ties go to the later network: it has trained longer for the same score.
        if self.state.best.is_none_or(|b| metrics.hota >= b.hota) {
            self.state.best = Some(BestValidation {
                step: self.state.step,
                hota: metrics.hota,
            });
            checkpoint::save_best::<B, _>(&self.run_dir, &self.model, &self.state)?;
        }
        progress.validated(self.state.step, &metrics);
        self.plot()
    }

    fn plot(&self) -> Result<()> {
        let train = LogTable::read(self.train_log.path())?;
        let validation = LogTable::read(self.val_log.path())?;
        plot_curves(
            &self.run_dir.join("curves.svg"),
            Curves {
                train: &train,
                loss_column: "loss",
                validation: &validation,
            },
        )
    }
}

fn fresh_state(config: &TrainConfig) -> Result<TrainState> {
    let total = match config.budget {
        Budget::Steps(n) => n.max(1),
        // Refitted after the probe steps.
        Budget::Minutes(_) => 100_000,
        // Fitted to the data's size once it is loaded.
        Budget::Epochs(_) => 1,
    };
    Ok(TrainState {
        step: 0,
        epoch: 0,
        rng_state: vec![config.seed],
        sampler: serde_json::json!({ "position": 0 }),
        schedule: Schedule::new(config.schedule, total)?,
        non_finite: NonFiniteCounters::default(),
        config: config_json(config)?,
        best: None,
    })
}

/// The run configuration as `state.json` records it.
fn config_json(config: &TrainConfig) -> Result<serde_json::Value> {
    serde_json::to_value(config).map_err(|e| TrainError::InvalidInput(e.to_string()))
}

/// The network of the checkpoint folder `init`, which must have the run's architecture (that
/// of `model`, freshly initialised).
fn init_network<B: AutodiffBackend + TrackerBackend>(
    config: &TrainConfig,
    init: &Path,
    model: &OmniTrack<B>,
    device: &B::Device,
) -> Result<<OmniTrack<B> as Module<B>>::Record> {
    let source = checkpoint::read_state(&init.join(checkpoint::STATE_FILE))?;
    let theirs = source.config.get("model").cloned().unwrap_or_default();
    let theirs: OmniTrackConfig = serde_json::from_value(theirs).map_err(|e| {
        TrainError::InvalidInput(format!(
            "{}: the network configuration in its {} cannot be read: {e}",
            init.display(),
            checkpoint::STATE_FILE
        ))
    })?;
    // Compared as JSON: fields added since the checkpoint was written take their defaults.
    if serde_json::to_value(&theirs).ok() != serde_json::to_value(&config.model).ok() {
        let preset = source.config.get("preset").and_then(|p| p.as_str());
        return Err(TrainError::InvalidInput(format!(
            "{}: its network ({} preset) differs from this run's ({} preset); pass the \
             --preset and ablation flags it was trained with",
            init.display(),
            preset.unwrap_or("unknown"),
            config.preset,
        )));
    }
    checkpoint::load_network::<B, OmniTrack<B>>(init, model, device)
}

/// Loads torchvision weights into `model`'s backbone. Out of line: the backbone it moves
/// would otherwise enlarge `Trainer::new`'s frame past a test thread's stack in debug builds.
#[inline(never)]
fn load_backbone<B: AutodiffBackend>(
    model: &mut OmniTrack<B>,
    path: &Path,
) -> Result<TorchvisionLoad> {
    let (backbone, report) = model.backbone.clone().load_torchvision(path)?;
    model.backbone = backbone;
    Ok(report)
}

fn sampler_position(state: &TrainState) -> u64 {
    state
        .sampler
        .get("position")
        .and_then(|v| v.as_u64())
        .unwrap_or(0)
}

fn open_logs(run_dir: &Path, resume: bool, step: u64) -> Result<(CsvLog, CsvLog)> {
    let train = run_dir.join("train.csv");
    let val = run_dir.join("val.csv");
    if resume {
        // Rows of steps after the checkpoint are redone; validation rows at the checkpoint's step stay.
        let train_log = CsvLog::resume(&train, &TRAIN_COLUMNS, step.saturating_sub(1))?;
        Ok((train_log, CsvLog::resume(&val, &VALIDATION_COLUMNS, step)?))
    } else {
        Ok((
            CsvLog::create(&train, &TRAIN_COLUMNS)?,
            CsvLog::create(&val, &VALIDATION_COLUMNS)?,
        ))
    }
}

/// The backend seed of a step: a pure function of the run seed and the step, so a resumed run
/// draws the same noise.
fn step_seed(seed: u64, step: u64) -> u64 {
    mix64(seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn log_row(lr: f64, s: &ClipStats, grad_norm: f64, seconds: f64) -> Vec<f64> {
    vec![
        lr,
        s.loss,
        s.class,
        s.bbox,
        s.giou,
        s.denoising,
        s.proposals,
        grad_norm,
        s.tracks,
        s.objects,
        seconds,
    ]
}
