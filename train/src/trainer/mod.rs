//! The training loop (docs/architecture.md, "One frame"): clips in order from the seeded clip
//! loader, one AdamW update per step of `devices × grad_accum` clips (`parallel.rs`),
//! checkpoints, logs, periodic validation and the wall-clock budget.
//!
//! [`Trainer::new`] sets a run up ([`setup`]), [`Trainer::run`] trains it ([`run`]), and
//! validation and the plots it updates are in [`validate`].

use std::path::PathBuf;
use std::time::Instant;

use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::ClipLoader;
use omnitrack_model::OmniTrack;
use omnitrack_model::TorchvisionLoad;

use crate::checkpoint::{BestValidation, TrainState};
use crate::config::TrainConfig;
use crate::data::RunData;
use crate::log::{CsvLog, ValidationMetrics, ValidationReport};
use crate::optim::TrainOptimizer;
use crate::parallel::Devices;
use crate::step::ClipStats;

mod run;
mod setup;
mod validate;

/// What the caller sees of each step and validation.
pub trait Progress {
    /// After a step (or a skipped one, `stats.loss` non-finite).
    fn step(&mut self, step: u64, total: u64, stats: &ClipStats);
    /// After a validation.
    fn validated(&mut self, step: u64, report: &ValidationReport);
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
    devices: Devices<B>,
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

impl<B: AutodiffBackend> Trainer<B> {
    /// The sequences the run trains and validates on.
    pub fn data(&self) -> &RunData {
        &self.data
    }

    /// What loading `TrainConfig::backbone_weights` did, in a new run that loaded them.
    pub fn backbone_load(&self) -> Option<TorchvisionLoad> {
        self.backbone_load
    }
}
