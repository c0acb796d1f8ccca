//! Multi-object tracking metrics with the numbers of the reference tools:
//! HOTA, CLEAR MOT and Identity exactly as TrackEval computes them (including its
//! preprocessing and the way it combines sequences), and track-level OSPA(2) as the JRDB
//! toolkit computes it.
//!
//! Typical use: [`evaluate_dirs`] on a ground-truth root and a result folder, then
//! [`Evaluation::table`] or [`Evaluation::to_json`]; [`PairedComparison`] compares two
//! trackers sequence by sequence. [`discover`] and [`evaluate_jobs`] split the first step
//! in two, for callers that pick the sequences themselves.

#![warn(unreachable_pub)]

mod assign;
mod clear;
mod combine;
mod error;
mod hota;
mod identity;
mod loader;
mod ospa;
mod paired;
mod pairs;
mod report;
mod sequence_data;

// Evaluating a result folder against a ground-truth root.
pub use loader::{Format, Job, Options, discover, discover_selected, evaluate_dirs, evaluate_jobs};
pub use sequence_data::Preproc;
// The numbers: per sequence and combined, and the comparison of two trackers.
pub use clear::Clear;
pub use combine::SequenceResult;
pub use hota::Hota;
pub use identity::Identity;
pub use ospa::Ospa;
pub use paired::PairedComparison;
pub use report::{Evaluation, Summary};
// Errors.
pub use error::{EvalError, Result};
