//! Scripted decoder outputs and tracklets shared by the unit tests of Tracklet Management.

use omnitrack_data::BBox;

use crate::frame_outputs::Detection;
use crate::kalman::KalmanConfig;
use crate::tracklet::{LifecycleConfig, Tracklet};

/// Panorama width of the scripted scenes.
pub(crate) const W: f64 = 1000.0;

/// An output without embedding: a 40×100 box at (`x`, 100).
pub(crate) fn out(x: f64, score: f64) -> Detection {
    Detection::new(BBox::new(x, 100.0, 40.0, 100.0), score, vec![])
}

/// A tracklet born on the first frame (so `Tracked` at once) on `out(x, 0.9)`.
pub(crate) fn tracked(id: u64, x: f64) -> Tracklet {
    let (k, l) = (KalmanConfig::default(), LifecycleConfig::default());
    Tracklet::birth(id, &out(x, 0.9), 0, true, &k, &l)
}

/// One [`tracked`] tracklet per `x`, identities from 1.
pub(crate) fn tracked_at(xs: &[f64]) -> Vec<Tracklet> {
    xs.iter()
        .enumerate()
        .map(|(i, &x)| tracked(i as u64 + 1, x))
        .collect()
}
