//! One tracklet and its explicit lifecycle.
//!
//! ```text
//!            observed `confirm_hits` times in a row
//! birth ─▶ Tentative ───────────────────────────────▶ Tracked ◀──┐
//!            │ missed once                  missed │             │ observed again
//!            ▼                                     ▼             │ (re-entry)
//!         Removed ◀─── missed more than ────────  Lost ─────────┘
//!                      `max_lost_frames` frames in a row
//! ```
//!
//! A tracklet born in the first frame of a sequence starts as `Tracked` (as ByteTrack activates
//! first-frame tracks). Only `Tracked` tracklets that were observed this frame are output. The
//! trajectory history is a ring of the last `history_len` observations, so a tracklet's memory
//! does not grow with the sequence.

use std::collections::VecDeque;

use omnitrack_data::BBox;
use serde::{Deserialize, Serialize};

use crate::error::{Result, check_at_least_one};
use crate::frame_outputs::Detection;
use crate::kalman::{KalmanBox, KalmanConfig, unwrap_near};

/// Where a tracklet is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TrackState {
    /// Born, not yet confirmed; removed at its first miss.
    Tentative,
    /// Confirmed and observed in the last frame it was processed.
    Tracked,
    /// Confirmed but missed; kept for re-entry for a bounded number of frames.
    Lost,
    /// Ended; purged at the end of the frame.
    Removed,
}

/// Lifecycle limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LifecycleConfig {
    /// Consecutive observations, the birth's included, that confirm a tentative tracklet
    /// (ByteTrack: 2); 1 confirms every tracklet at birth.
    pub confirm_hits: u32,
    /// Frames a lost tracklet waits for re-entry before it is removed (ByteTrack: 30).
    pub max_lost_frames: u32,
    /// Observations kept per tracklet (trajectory dots, motion direction).
    pub history_len: usize,
}

impl Default for LifecycleConfig {
    fn default() -> Self {
        Self {
            confirm_hits: 2,
            max_lost_frames: 30,
            history_len: 30,
        }
    }
}

impl LifecycleConfig {
    /// Whether `hits` consecutive observations (the birth's included) confirm a tracklet.
    fn confirms(&self, hits: u32) -> bool {
        hits >= self.confirm_hits
    }

    /// Checks that a tracklet can be confirmed and keeps at least one observation.
    pub fn validate(&self) -> Result<()> {
        check_at_least_one("lifecycle.confirm_hits", self.confirm_hits as usize)?;
        check_at_least_one("lifecycle.history_len", self.history_len)
    }
}

/// One observation of a tracklet: its box (centre x unwrapped, continuous with the Kalman
/// state) and score in a given frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Frame index within the sequence.
    pub frame: u64,
    /// Observed box, x unwrapped.
    pub bbox: BBox,
    /// Observed score.
    pub score: f64,
}

/// A tracked object: identity, lifecycle state, motion filter, latest embedding, history.
#[derive(Debug, Clone)]
pub struct Tracklet {
    id: u64,
    state: TrackState,
    kf: KalmanBox,
    score: f64,
    prev_score: f64,
    embedding: Vec<f32>,
    hits: u32,
    frames_lost: u32,
    observed: bool,
    history: VecDeque<Observation>,
}

impl Tracklet {
    /// A new tracklet from `output` in frame `frame`; `confirmed` (or `confirm_hits` 1) skips
    /// the tentative state.
    pub(crate) fn birth(
        id: u64,
        output: &Detection,
        frame: u64,
        confirmed: bool,
        kalman: &KalmanConfig,
        life: &LifecycleConfig,
    ) -> Self {
        let mut history = VecDeque::with_capacity(life.history_len);
        history.push_back(Observation {
            frame,
            bbox: output.bbox,
            score: output.score,
        });
        Self {
            id,
            state: if confirmed || life.confirms(1) {
                TrackState::Tracked
            } else {
                TrackState::Tentative
            },
            kf: KalmanBox::new(&output.bbox, kalman),
            score: output.score,
            prev_score: output.score,
            embedding: output.embedding.clone(),
            hits: 1,
            frames_lost: 0,
            observed: true,
            history,
        }
    }

    /// Records that `output` observes this tracklet in frame `frame`.
    pub(crate) fn observe(
        &mut self,
        output: &Detection,
        frame: u64,
        width: f64,
        kalman: &KalmanConfig,
        life: &LifecycleConfig,
    ) {
        let (cx, _) = output.bbox.center();
        let shift = unwrap_near(cx, self.kf.center_x(), width) - cx;
        self.kf.update(&output.bbox, width, kalman);
        self.prev_score = self.score;
        self.score = output.score;
        self.embedding.clone_from(&output.embedding);
        self.hits += 1;
        self.frames_lost = 0;
        self.observed = true;
        self.state = match self.state {
            TrackState::Tentative if !life.confirms(self.hits) => TrackState::Tentative,
            _ => TrackState::Tracked,
        };
        if self.history.len() == life.history_len {
            self.history.pop_front();
        }
        let bbox = output.bbox.shifted(shift);
        self.history.push_back(Observation {
            frame,
            bbox,
            score: output.score,
        });
    }

    /// Records that no output observes this tracklet this frame.
    pub(crate) fn miss(&mut self, life: &LifecycleConfig) {
        self.observed = false;
        self.hits = 0;
        self.state = match self.state {
            TrackState::Tentative | TrackState::Removed => TrackState::Removed,
            TrackState::Tracked | TrackState::Lost => {
                self.frames_lost += 1;
                if self.frames_lost > life.max_lost_frames {
                    TrackState::Removed
                } else {
                    TrackState::Lost
                }
            }
        };
    }

    /// Advances the motion filter to the next frame.
    pub(crate) fn predict(&mut self, kalman: &KalmanConfig) {
        self.kf.predict(kalman);
    }

    /// Identity, unique within the sequence.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Lifecycle state.
    pub fn state(&self) -> TrackState {
        self.state
    }

    /// Score of the latest observation.
    pub fn score(&self) -> f64 {
        self.score
    }

    /// Embedding of the latest observation (what the ExpertTrack Memory receives).
    pub fn embedding(&self) -> &[f32] {
        &self.embedding
    }

    /// Frames missed in a row (0 while tracked).
    pub fn frames_lost(&self) -> u32 {
        self.frames_lost
    }

    /// Whether an output observed this tracklet in the latest frame.
    pub fn observed(&self) -> bool {
        self.observed
    }

    /// The Kalman estimate wrapped into `[0, width)`: after a frame has been processed, the
    /// prediction for the next frame (the FlexiTrack anchor and the association prior).
    pub(crate) fn prior_box(&self, width: f64) -> BBox {
        self.kf.bbox(width)
    }

    /// The motion filter.
    pub fn kalman(&self) -> &KalmanBox {
        &self.kf
    }

    /// The kept observations, oldest first (x unwrapped).
    pub fn history(&self) -> impl ExactSizeIterator<Item = &Observation> {
        self.history.iter()
    }

    /// The latest observation.
    pub(crate) fn last_observation(&self) -> Option<&Observation> {
        self.history.back()
    }

    /// The kept observed boxes wrapped into `[0, width)`, oldest first (trajectory dots).
    pub fn trajectory(&self, width: f64) -> impl Iterator<Item = BBox> + '_ {
        self.history.iter().map(move |o| o.bbox.wrapped(width))
    }

    /// Score expected in the next frame: the last two scores extrapolated linearly (the simple
    /// score prediction of HybridSORT's tracklet confidence modelling), clamped to `[0, 1]`.
    pub(crate) fn predicted_score(&self) -> f64 {
        (2.0 * self.score - self.prev_score).clamp(0.0, 1.0)
    }

    /// Unit direction of motion from the observation up to `delta_t` observations back to the
    /// latest one (OC-SORT's observation-centric momentum); `None` without motion.
    pub(crate) fn motion_direction(&self, delta_t: usize) -> Option<(f64, f64)> {
        let last = self.history.back()?;
        let back = self.history.len().saturating_sub(1 + delta_t.max(1));
        let old = self.history.get(back)?;
        let (x1, y1) = last.bbox.center();
        let (x0, y0) = old.bbox.center();
        unit(x1 - x0, y1 - y0)
    }
}

/// `(dx, dy)` normalised, `None` when (almost) zero.
pub(crate) fn unit(dx: f64, dy: f64) -> Option<(f64, f64)> {
    let n = dx.hypot(dy);
    (n > 1e-9).then(|| (dx / n, dy / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 100.0;

    fn out(x: f64, score: f64) -> Detection {
        Detection::new(BBox::new(x, 10.0, 10.0, 20.0), score, vec![0.5])
    }

    fn born(confirmed: bool, life: &LifecycleConfig) -> Tracklet {
        Tracklet::birth(
            7,
            &out(10.0, 0.8),
            0,
            confirmed,
            &KalmanConfig::default(),
            life,
        )
    }

    #[test]
    fn tentative_is_confirmed_or_removed() {
        let life = LifecycleConfig::default();
        let k = KalmanConfig::default();
        let mut t = born(false, &life);
        assert_eq!(t.state(), TrackState::Tentative);
        t.observe(&out(11.0, 0.9), 1, W, &k, &life);
        assert_eq!(t.state(), TrackState::Tracked);
        let mut u = born(false, &life);
        u.miss(&life);
        assert_eq!(u.state(), TrackState::Removed);
    }

    #[test]
    fn one_confirming_hit_is_the_birth_itself() {
        let once = LifecycleConfig {
            confirm_hits: 1,
            ..LifecycleConfig::default()
        };
        assert_eq!(born(false, &once).state(), TrackState::Tracked);
        let three = LifecycleConfig {
            confirm_hits: 3,
            ..LifecycleConfig::default()
        };
        let k = KalmanConfig::default();
        let mut t = born(false, &three);
        t.observe(&out(11.0, 0.9), 1, W, &k, &three);
        assert_eq!(t.state(), TrackState::Tentative);
        t.observe(&out(12.0, 0.9), 2, W, &k, &three);
        assert_eq!(t.state(), TrackState::Tracked);
    }

    #[test]
    fn lost_expires_after_the_buffer_and_can_return_before() {
        let life = LifecycleConfig {
            max_lost_frames: 3,
            ..LifecycleConfig::default()
        };
        let k = KalmanConfig::default();
        let mut t = born(true, &life);
        for n in 1..=3 {
            t.miss(&life);
            assert_eq!((t.state(), t.frames_lost()), (TrackState::Lost, n));
        }
        t.observe(&out(12.0, 0.7), 4, W, &k, &life);
        assert_eq!((t.state(), t.frames_lost()), (TrackState::Tracked, 0));
        for _ in 0..4 {
            t.miss(&life);
        }
        assert_eq!(t.state(), TrackState::Removed);
    }

    #[test]
    fn history_is_bounded_and_unwrapped_across_the_seam() {
        let life = LifecycleConfig {
            history_len: 4,
            ..LifecycleConfig::default()
        };
        let k = KalmanConfig::default();
        let mut t = Tracklet::birth(1, &out(85.0, 0.9), 0, true, &k, &life);
        for f in 1..10u64 {
            t.predict(&k);
            let x = (85.0 + 4.0 * f as f64).rem_euclid(W);
            t.observe(&out(x, 0.9), f, W, &k, &life);
        }
        assert_eq!(t.history().len(), 4);
        let xs: Vec<f64> = t.history().map(|o| o.bbox.x).collect();
        assert!(
            xs.windows(2).all(|p| (p[1] - p[0] - 4.0).abs() < 1e-9),
            "{xs:?}"
        );
        assert!(t.trajectory(W).all(|b| (0.0..W).contains(&b.x)));
        let (dx, dy) = t.motion_direction(3).unwrap();
        assert!((dx - 1.0).abs() < 1e-9 && dy.abs() < 1e-9);
    }

    #[test]
    fn score_prediction_extrapolates() {
        let life = LifecycleConfig::default();
        let k = KalmanConfig::default();
        let mut t = born(true, &life);
        t.observe(&out(10.0, 0.6), 1, W, &k, &life);
        assert!((t.predicted_score() - 0.4).abs() < 1e-12);
        assert!(born(true, &life).motion_direction(3).is_none());
        assert!(
            LifecycleConfig {
                confirm_hits: 0,
                ..life
            }
            .validate()
            .is_err()
        );
    }
}
