//! Validation with the real metrics: the network tracks the held-out sequences through the
//! Tracklet Management exactly as `infer` does, and `eval` scores the result files.

use std::path::Path;

use omnitrack_eval::{Options, Summary, evaluate_dirs};
use omnitrack_infer::Mode;
use omnitrack_infer::network::{NetworkTracker, NormStatistics};
use omnitrack_infer::{TrackOptions, track_dataset};
use omnitrack_model::OmniTrack;
use omnitrack_model::ops::TrackerBackend;

use crate::Result;
use crate::data::ScoredSet;

/// Tracks `set` with `model` in `mode`, writes the results to `out_dir` and scores them.
pub(crate) fn validate<B: TrackerBackend>(
    model: OmniTrack<B>,
    extend_fraction: f64,
    device: &B::Device,
    set: &ScoredSet,
    mode: Mode,
    out_dir: &Path,
) -> Result<Summary> {
    // As `infer` tracks by default, so that `best/` is the network `infer` scores best.
    let norm = NormStatistics::default();
    let mut tracker = NetworkTracker::new(model, extend_fraction, norm, device.clone());
    track_dataset(
        &mut tracker,
        &set.sequences,
        &TrackOptions::new(mode),
        out_dir,
        set.format,
        &mut |_| Ok(()),
    )?;
    let options = Options {
        format: set.format.into(),
        preproc: None,
        seqs: set.sequences.iter().map(|s| s.name.clone()).collect(),
        threads: 2,
    };
    Ok(evaluate_dirs(&set.root, out_dir, &options)?
        .combined
        .summary())
}
