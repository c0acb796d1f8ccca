//! The tracking-by-detection branch (Alg. 1, lines 15–17): every decoder output, `D^F` and
//! `D^L` alike, is a detection, associated with the tracklets by ByteTrack's two-stage rule on
//! the hybrid distance of [`crate::association`], with the Kalman prediction as prior.
//!
//! 0. With `compensate_rotation` (off by default), every prior first moves sideways by the
//!    camera's turn as [`estimate_rotation`] reads it off the confident FlexiTrack outputs: the
//!    constant-velocity prediction cannot know that a robot started or stopped turning
//!    (measured: docs/results.md, "Faster turns and lower frame rates"). The TBD frames of
//!    `auto` compensate regardless (`controller.compensate_rotation`, see
//!    [`crate::branch_controller`]).
//! 1. Detections: outputs scoring above `low_thresh`, duplicates (wrap-aware IoU ≥ the
//!    duplicate threshold) suppressed by score, since a FlexiTrack output and a candidate often
//!    fire on the same object. High: score > `high_thresh`; low: the rest.
//! 2. Stage 1: confirmed tracklets (tracked and lost) against the high detections, hybrid cost,
//!    gate HMIoU ≥ `high_iou_gate` (OmniTrack's JRDB HybridSORT: 0.15).
//! 3. Stage 2: still unmatched *tracked* tracklets against the low detections, overlap and score
//!    only, gate HMIoU ≥ `low_iou_gate` (ByteTrack: 0.5). This rescues occluded targets whose
//!    score dropped.
//! 4. Stage 3: tentative tracklets against the high detections left, gate
//!    `unconfirmed_iou_gate` (ByteTrack: 0.3, its distance gate 0.7).
//! 5. Births: high detections left with score ≥ `new_track_thresh` (ByteTrack: high + 0.1).

use serde::{Deserialize, Serialize};

use crate::association::{HybridWeights, TrackCue, assign_boxes, hybrid_cost, suppress_duplicates};
use crate::decision::BranchDecision;
use crate::ego_rotation::estimate_rotation;
use crate::error::{InferError, Result, check_at_least_one, check_range};
use crate::frame_outputs::{FrameOutputs, OutputRef};
use crate::tracklet::{TrackState, Tracklet};

/// Thresholds and weights of the TBD branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TbdConfig {
    /// Outputs at or below this score are ignored (ByteTrack: 0.1).
    pub low_thresh: f64,
    /// Outputs above this score are high-score detections (ByteTrack: 0.6).
    pub high_thresh: f64,
    /// Least score of a detection that starts a tracklet (ByteTrack: 0.7).
    pub new_track_thresh: f64,
    /// Stage-1 gate on HMIoU (OmniTrack's HybridSORT: 0.15).
    pub high_iou_gate: f64,
    /// Stage-2 gate on HMIoU (ByteTrack: 0.5).
    pub low_iou_gate: f64,
    /// Stage-3 gate on HMIoU for tentative tracklets (ByteTrack: 0.3).
    pub unconfirmed_iou_gate: f64,
    /// Weights of the hybrid distance.
    pub weights: HybridWeights,
    /// Move every prior by the camera's turn, as `ego_rotation::estimate_rotation` reads it off
    /// the FlexiTrack outputs scoring above `high_thresh`, before associating.
    pub compensate_rotation: bool,
    /// Least number of such outputs for a turn to be read (at least 1).
    pub rotation_min_tracks: usize,
}

impl Default for TbdConfig {
    fn default() -> Self {
        Self {
            low_thresh: 0.1,
            high_thresh: 0.6,
            new_track_thresh: 0.7,
            high_iou_gate: 0.15,
            low_iou_gate: 0.5,
            unconfirmed_iou_gate: 0.3,
            weights: HybridWeights::default(),
            compensate_rotation: false,
            rotation_min_tracks: 3,
        }
    }
}

impl TbdConfig {
    /// Checks the ranges and that `low_thresh ≤ high_thresh`.
    pub fn validate(&self) -> Result<()> {
        check_range("tbd.low_thresh", self.low_thresh, 0.0, 1.0)?;
        check_range("tbd.high_thresh", self.high_thresh, 0.0, 1.0)?;
        check_range("tbd.new_track_thresh", self.new_track_thresh, 0.0, 1.0)?;
        check_range("tbd.high_iou_gate", self.high_iou_gate, 0.0, 1.0)?;
        check_range("tbd.low_iou_gate", self.low_iou_gate, 0.0, 1.0)?;
        check_range(
            "tbd.unconfirmed_iou_gate",
            self.unconfirmed_iou_gate,
            0.0,
            1.0,
        )?;
        if self.low_thresh > self.high_thresh {
            return Err(InferError::InvalidConfig {
                field: "tbd.low_thresh",
                value: self.low_thresh,
                reason: "must not exceed tbd.high_thresh",
            });
        }
        check_at_least_one("tbd.rotation_min_tracks", self.rotation_min_tracks)?;
        self.weights.validate()
    }
}

/// The TBD decision for `tracklets` (the live tracklets, in order) given this frame's outputs,
/// which hold one track output per tracklet.
pub(crate) fn decide(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    config: &TbdConfig,
    duplicate_iou: f64,
    width: f64,
) -> Result<BranchDecision> {
    let detections = detections(outputs, config.low_thresh, duplicate_iou, width);
    let (high, low): (Vec<_>, Vec<_>) = detections
        .into_iter()
        .partition(|&r| outputs.output(r).score > config.high_thresh);
    let turn = if config.compensate_rotation {
        estimate_rotation(
            tracklets,
            outputs,
            config.high_thresh,
            config.rotation_min_tracks,
            width,
        )
    } else {
        0.0
    };
    let cues: Vec<_> = tracklets
        .iter()
        .map(|t| TrackCue::of(t, &config.weights, width).shifted(turn, width))
        .collect();
    let with_state = |pred: fn(TrackState) -> bool| -> Vec<usize> {
        (0..tracklets.len())
            .filter(|&i| pred(tracklets[i].state()))
            .collect()
    };
    let mut decision = BranchDecision::none(tracklets.len());
    let stage = Stage {
        cues: &cues,
        outputs,
        width,
    };
    let confirmed = with_state(|s| matches!(s, TrackState::Tracked | TrackState::Lost));
    let high = stage.run(
        &confirmed,
        &high,
        config.high_iou_gate,
        &config.weights,
        &mut decision,
    )?;
    let tracked: Vec<usize> = with_state(|s| s == TrackState::Tracked)
        .into_iter()
        .filter(|&i| decision.updates[i].is_none())
        .collect();
    stage.run(
        &tracked,
        &low,
        config.low_iou_gate,
        &config.weights.without_motion(),
        &mut decision,
    )?;
    let tentative = with_state(|s| s == TrackState::Tentative);
    let high = stage.run(
        &tentative,
        &high,
        config.unconfirmed_iou_gate,
        &config.weights,
        &mut decision,
    )?;
    decision.births = high
        .into_iter()
        .filter(|&r| outputs.output(r).score >= config.new_track_thresh)
        .collect();
    Ok(decision)
}

/// All outputs above `low_thresh`, duplicates suppressed by score.
fn detections(
    outputs: &FrameOutputs,
    low_thresh: f64,
    duplicate_iou: f64,
    width: f64,
) -> Vec<OutputRef> {
    let above: Vec<OutputRef> = outputs
        .refs()
        .filter(|&r| outputs.output(r).score > low_thresh)
        .collect();
    let items: Vec<_> = above
        .iter()
        .map(|&r| (outputs.output(r).bbox, outputs.output(r).score))
        .collect();
    let keep = suppress_duplicates(&items, &[], duplicate_iou, width);
    above
        .into_iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(r, _)| r)
        .collect()
}

/// What every association stage shares.
struct Stage<'a> {
    cues: &'a [TrackCue],
    outputs: &'a FrameOutputs,
    width: f64,
}

impl Stage<'_> {
    /// Assigns `detections` to the tracklets `tracks`, recording matches in `decision`;
    /// returns the detections left unmatched.
    fn run(
        &self,
        tracks: &[usize],
        detections: &[OutputRef],
        gate: f64,
        weights: &HybridWeights,
        decision: &mut BranchDecision,
    ) -> Result<Vec<OutputRef>> {
        let priors: Vec<_> = tracks.iter().map(|&i| self.cues[i].prior).collect();
        let boxes: Vec<_> = detections
            .iter()
            .map(|&d| self.outputs.output(d).bbox)
            .collect();
        let matches = assign_boxes(&priors, &boxes, self.width, |r, c| {
            hybrid_cost(
                &self.cues[tracks[r]],
                self.outputs.output(detections[c]),
                weights,
                gate,
                self.width,
            )
        })?;
        let mut used = vec![false; detections.len()];
        for (r, c) in matches {
            decision.updates[tracks[r]] = Some(detections[c]);
            used[c] = true;
        }
        Ok(detections
            .iter()
            .zip(used)
            .filter(|(_, u)| !*u)
            .map(|(&d, _)| d)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kalman::KalmanConfig;
    use crate::test_support::{W, out, tracked, tracked_at};
    use crate::tracklet::LifecycleConfig;

    #[test]
    fn duplicates_between_track_outputs_and_candidates_count_once() {
        let outputs = FrameOutputs::new(
            vec![out(100.0, 0.8)],
            vec![out(101.0, 0.9), out(500.0, 0.05)],
        );
        assert_eq!(
            detections(&outputs, 0.1, 0.6, W),
            vec![OutputRef::candidate(0)]
        );
    }

    #[test]
    fn tentative_tracklets_match_in_stage_three_only() {
        let life = LifecycleConfig::default();
        let k = KalmanConfig::default();
        let tentative = Tracklet::birth(1, &out(100.0, 0.9), 1, false, &k, &life);
        let tracks = [tentative];
        let outputs = FrameOutputs::new(vec![out(600.0, 0.05)], vec![out(103.0, 0.9)]);
        let d = decide(&tracks, &outputs, &TbdConfig::default(), 0.6, W).unwrap();
        assert_eq!(
            (d.updates[0], d.births.len()),
            (Some(OutputRef::candidate(0)), 0)
        );
        // A low-score detection never confirms a tentative tracklet.
        let low = FrameOutputs::new(vec![out(600.0, 0.05)], vec![out(103.0, 0.4)]);
        let d = decide(&tracks, &low, &TbdConfig::default(), 0.6, W).unwrap();
        assert_eq!(d.updates[0], None);
    }

    #[test]
    fn a_camera_turn_is_matched_only_with_rotation_compensation() {
        let tracks = tracked_at(&[100.0, 400.0, 980.0]);
        // The robot turned: every object 30 px to the right (one across the seam), too far for
        // the overlap gate (HMIoU 10/70) from a prior that expects no turn.
        let outputs = FrameOutputs::new(
            vec![out(130.0, 0.9), out(430.0, 0.9), out(10.0, 0.9)],
            vec![],
        );
        let plain = decide(&tracks, &outputs, &TbdConfig::default(), 0.6, W).unwrap();
        assert_eq!((plain.updates, plain.births.len()), (vec![None; 3], 3));
        let config = TbdConfig {
            compensate_rotation: true,
            ..TbdConfig::default()
        };
        let turned = decide(&tracks, &outputs, &config, 0.6, W).unwrap();
        let own: Vec<_> = (0..3).map(|i| Some(OutputRef::track(i))).collect();
        assert_eq!((turned.updates, turned.births.len()), (own, 0));
    }

    #[test]
    fn births_need_the_new_track_threshold() {
        let outputs = FrameOutputs::new(vec![], vec![out(100.0, 0.65), out(300.0, 0.75)]);
        let d = decide(&[], &outputs, &TbdConfig::default(), 0.6, W).unwrap();
        assert_eq!(d.births, vec![OutputRef::candidate(1)]);
    }

    #[test]
    fn lost_tracklets_are_not_rescued_by_low_detections() {
        let life = LifecycleConfig::default();
        let mut lost = tracked(1, 100.0);
        lost.miss(&life);
        let tracks = [lost, tracked(2, 400.0)];
        let outputs = FrameOutputs::new(
            vec![out(700.0, 0.05), out(702.0, 0.05)],
            vec![out(101.0, 0.4), out(401.0, 0.4)],
        );
        let d = decide(&tracks, &outputs, &TbdConfig::default(), 0.6, W).unwrap();
        assert_eq!(d.updates, vec![None, Some(OutputRef::candidate(1))]);
        assert!(
            TbdConfig {
                low_thresh: 0.7,
                ..TbdConfig::default()
            }
            .validate()
            .is_err()
        );
    }
}
