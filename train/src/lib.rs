//! Training of OmniTrack++: the Hungarian-matched DETR loss, clip training with denoising and
//! FlexiTrack feedback, checkpoints, logs and plots.
//!
//! The building blocks (matcher, losses, schedule, checkpoints, logs, plots) are generic over
//! the Burn backend; [`step`] applies them to the network, and [`trainer`] is the loop the
//! `train` binary runs.

#![warn(unreachable_pub)]

mod box_ops;
pub mod checkpoint;
pub mod config;
mod criterion;
mod data;
pub mod devices;
mod log;
mod loss;
mod matcher;
pub mod optim;
mod parallel;
mod plot;
mod schedule;
pub mod step;
mod targets;
pub mod trainer;
mod validation;

// What a run reads back: its data, its logs, its learning-rate schedule.
pub use data::{RunData, ScoredSet};
pub use log::{LogTable, ValidationMetrics, ValidationReport};
pub use schedule::Schedule;

use std::path::PathBuf;

/// Errors shared by the training building blocks. File errors name the file (and line).
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Reading, writing, renaming or syncing a file or directory failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// The underlying error, already part of the message (so not a `source()`, which
        /// `{:#}` would print a second time).
        error: std::io::Error,
    },
    /// A Burn record (model or optimizer state) could not be encoded or decoded.
    #[error("{}: {message}", path.display())]
    Record {
        /// The record file.
        path: PathBuf,
        /// What the recorder reported.
        message: String,
    },
    /// A JSON file could not be parsed or written.
    #[error("{}: invalid JSON: {error}", path.display())]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The parser's error, with line and column; part of the message, as above.
        error: serde_json::Error,
    },
    /// A CSV log is malformed.
    #[error("{}:{line}: {message}", path.display())]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// A `state.json` of a format newer than this version reads.
    #[error(
        "{}: format version {version} is newer than this train reads ({})",
        path.display(),
        checkpoint::STATE_VERSION
    )]
    StateVersion {
        /// The `state.json`.
        path: PathBuf,
        /// The version it records.
        version: u32,
    },
    /// A run directory holds no complete checkpoint.
    #[error("{}: no checkpoint (neither checkpoint/ nor checkpoint.prev/)", .0.display())]
    NoCheckpoint(PathBuf),
    /// Inputs to the matcher or the loss have inconsistent shapes or out-of-range indices.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A training device, or the collective operations between several, failed.
    #[error("training device: {0}")]
    Device(String),
    /// A flag given to a resumed run would change the network it was trained with.
    #[error("{0} would change the network this run was trained with; resume without it")]
    ChangesNetwork(&'static str),
    /// The linear sum assignment could not be solved.
    #[error("assignment failed: {0}")]
    Assignment(String),
    /// A learning-rate schedule or budget is invalid.
    #[error("invalid schedule: {0}")]
    Schedule(String),
    /// The network could not be built or run.
    #[error(transparent)]
    Model(#[from] omnitrack_model::ModelError),
    /// Backbone weights could not be loaded (the message names the file and the tensor).
    #[error(transparent)]
    Weights(#[from] omnitrack_model::WeightsError),
    /// A data set or image could not be read (the message names the file and line).
    #[error(transparent)]
    Data(#[from] omnitrack_data::DataError),
    /// Tracking the validation sequences failed.
    #[error(transparent)]
    Infer(#[from] omnitrack_infer::InferError),
    /// Scoring the validation sequences failed.
    #[error(transparent)]
    Eval(#[from] omnitrack_eval::EvalError),
    /// Too many consecutive steps had a non-finite loss.
    #[error(
        "{consecutive} consecutive steps had a non-finite loss; stopped. The last good checkpoint \
         in {} is intact (resume with a lower --lr)",
        run_dir.display()
    )]
    NonFinite {
        /// Consecutive non-finite steps.
        consecutive: u64,
        /// The run folder.
        run_dir: PathBuf,
    },
    /// A training clip's frame cannot be read; the run stopped with a checkpoint at `step`.
    #[error(
        "{error}; the run stopped with a checkpoint at step {step}: replace the file and \
         continue with `--resume --out {run}`, or leave such clips out with `--resume --out \
         {run} --skip-bad-frames`",
        run = run_dir.display()
    )]
    UnreadableFrame {
        /// What the clip loader reported, naming the file.
        error: omnitrack_data::DataError,
        /// The steps done (and saved).
        step: u64,
        /// The run folder.
        run_dir: PathBuf,
    },
    /// Drawing the training curves failed.
    #[error("{}: cannot draw the plot: {message}", path.display())]
    Plot {
        /// The output image.
        path: PathBuf,
        /// What the drawing backend reported.
        message: String,
    },
}

impl From<omnitrack_model::RecordFileError> for TrainError {
    fn from(e: omnitrack_model::RecordFileError) -> Self {
        TrainError::Record {
            path: e.path,
            message: e.problem.to_string(),
        }
    }
}

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, TrainError>;

impl TrainError {
    /// Wraps an I/O error together with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        TrainError::Io {
            path: path.into(),
            error,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cause_of_a_file_error_is_printed_once() {
        let cause = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let err = anyhow::Error::new(TrainError::io("run/train.csv", cause));
        // `{:#}` is how the binary prints: the message and every `source()` after it.
        assert_eq!(format!("{err:#}"), "run/train.csv: no such file");
    }
}
