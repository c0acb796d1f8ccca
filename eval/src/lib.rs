//! Multi-object tracking metrics with the numbers of the reference tools:
//! HOTA, CLEAR MOT and Identity exactly as TrackEval computes them (including its
//! preprocessing and the way it combines sequences), and track-level OSPA(2) as the JRDB
//! toolkit computes it.
//!
//! Typical use: [`evaluate_dirs`] on a ground-truth root and a result folder, then
//! [`Evaluation::table`] or [`Evaluation::to_json`]; [`PairedComparison`] compares two
//! trackers sequence by sequence. Lower level: build a [`SeqData`] from
//! boxes and call [`SequenceResult::evaluate`].

pub mod assign;
pub mod clear;
pub mod combine;
pub mod error;
pub mod hota;
pub mod identity;
pub mod loader;
pub mod ospa;
pub mod paired;
pub mod pairs;
pub mod report;
pub mod sequence_data;

pub use combine::SequenceResult;
pub use error::{EvalError, Result};
pub use loader::{Format, Options, evaluate_dirs};
pub use paired::PairedComparison;
pub use report::{COMBINED, Evaluation, Summary};
pub use sequence_data::{GtBox, Preproc, SeqData, SeqInput, Source, TrkBox};
