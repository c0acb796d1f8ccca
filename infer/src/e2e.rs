//! The end-to-end branch (Alg. 1, lines 19–26): thresholding of the decoder outputs.
//!
//! - **Update** (line 21): tracklet `i` is updated by its own FlexiTrack output `D^F[i]` when that
//!   scores above `τ_U`. When two updated tracklets' outputs land on one object (wrap-aware IoU
//!   ≥ the duplicate threshold) only one keeps the update: the higher `score · IoU(output,
//!   prior)`, so the tracklet whose prediction was there wins (the earlier code's track NMS).
//! - **Initialise** (line 23): a candidate `D^L[j]` scoring above `τ_I` starts a tracklet unless
//!   it duplicates an updated tracklet's output (wrap-aware IoU ≥ the duplicate threshold).
//!   Candidates duplicating one another keep the highest-scoring one.
//! - **Lost buffer**: a lost tracklet keeps its FlexiTrack instance, so its own output can
//!   revive it; in addition a surviving candidate that overlaps a lost tracklet's prediction
//!   (wrap-aware IoU ≥ `reentry_iou`) with a similar embedding (cosine ≥ `reentry_similarity`,
//!   when embeddings exist) re-activates that tracklet instead of starting a new identity.
//!   The pairing is an optimal assignment on `1 − (IoU + cosine)/2` (or `1 − IoU`).
//! - Everything else (line 25) is not used; the manager marks the tracklets it leaves without
//!   an update as missed.

use serde::{Deserialize, Serialize};

use crate::association::{assign_boxes, cosine_similarity, suppress_duplicates, wrap_iou};
use crate::decision::BranchDecision;
use crate::error::{Result, check_range};
use crate::frame_outputs::{FrameOutputs, OutputRef};
use crate::tracklet::{TrackState, Tracklet};

/// Thresholds of the E2E branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct E2eConfig {
    /// τ_U: a FlexiTrack output above it updates its tracklet (paper: 0.5).
    pub update_thresh: f64,
    /// τ_I: a candidate above it may start a tracklet (paper: 0.5).
    pub init_thresh: f64,
    /// Least wrap-aware IoU between a candidate and a lost tracklet's prediction for re-entry.
    pub reentry_iou: f64,
    /// Least embedding cosine similarity for re-entry (ignored without embeddings).
    pub reentry_similarity: f64,
}

impl Default for E2eConfig {
    fn default() -> Self {
        Self {
            update_thresh: 0.5,
            init_thresh: 0.5,
            reentry_iou: 0.1,
            reentry_similarity: 0.5,
        }
    }
}

impl E2eConfig {
    /// Checks that every threshold lies in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        check_range("e2e.update_thresh", self.update_thresh, 0.0, 1.0)?;
        check_range("e2e.init_thresh", self.init_thresh, 0.0, 1.0)?;
        check_range("e2e.reentry_iou", self.reentry_iou, 0.0, 1.0)?;
        check_range("e2e.reentry_similarity", self.reentry_similarity, -1.0, 1.0)
    }
}

/// The E2E decision for `tracklets` (the live tracklets, in order) given this frame's outputs,
/// which hold one track output per tracklet.
pub(crate) fn decide(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    config: &E2eConfig,
    duplicate_iou: f64,
    width: f64,
) -> Result<BranchDecision> {
    let mut decision = BranchDecision::none(tracklets.len());
    update_tracks(
        tracklets,
        outputs,
        config,
        duplicate_iou,
        width,
        &mut decision,
    );
    let updated: Vec<_> = decision
        .updates
        .iter()
        .flatten()
        .map(|&r| outputs.output(r).bbox)
        .collect();
    let fresh: Vec<usize> = (0..outputs.candidates.len())
        .filter(|&j| {
            let c = &outputs.candidates[j];
            c.score > config.init_thresh
                && updated
                    .iter()
                    .all(|u| wrap_iou(u, &c.bbox, width) < duplicate_iou)
        })
        .collect();
    let unclaimed = reenter_lost(tracklets, outputs, config, &fresh, width, &mut decision)?;
    let items: Vec<_> = unclaimed
        .iter()
        .map(|&j| (outputs.candidates[j].bbox, outputs.candidates[j].score))
        .collect();
    let keep = suppress_duplicates(&items, &[], duplicate_iou, width);
    decision.births = unclaimed
        .iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(&j, _)| OutputRef::candidate(j))
        .collect();
    Ok(decision)
}

/// Alg. 1, line 21, with duplicate tracks suppressed.
fn update_tracks(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    config: &E2eConfig,
    duplicate_iou: f64,
    width: f64,
    decision: &mut BranchDecision,
) {
    let above: Vec<usize> = (0..tracklets.len())
        .filter(|&i| outputs.track_outputs[i].score > config.update_thresh)
        .collect();
    let items: Vec<_> = above
        .iter()
        .map(|&i| {
            let o = &outputs.track_outputs[i];
            let prior = tracklets[i].prior_box(width);
            (o.bbox, o.score * wrap_iou(&prior, &o.bbox, width))
        })
        .collect();
    for (&i, keep) in above
        .iter()
        .zip(suppress_duplicates(&items, &[], duplicate_iou, width))
    {
        if keep {
            decision.updates[i] = Some(OutputRef::track(i));
        }
    }
}

/// Re-activates lost tracklets from the candidates in `fresh`; returns the candidates left.
fn reenter_lost(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    config: &E2eConfig,
    fresh: &[usize],
    width: f64,
    decision: &mut BranchDecision,
) -> Result<Vec<usize>> {
    let lost: Vec<usize> = (0..tracklets.len())
        .filter(|&i| tracklets[i].state() == TrackState::Lost && decision.updates[i].is_none())
        .collect();
    let priors: Vec<_> = lost
        .iter()
        .map(|&i| tracklets[i].prior_box(width))
        .collect();
    let boxes: Vec<_> = fresh.iter().map(|&j| outputs.candidates[j].bbox).collect();
    let matches = assign_boxes(&priors, &boxes, width, |r, c| {
        let cand = &outputs.candidates[fresh[c]];
        let iou = wrap_iou(&priors[r], &cand.bbox, width);
        if iou < config.reentry_iou || iou <= 0.0 {
            return None;
        }
        match cosine_similarity(tracklets[lost[r]].embedding(), &cand.embedding) {
            Some(sim) if sim < config.reentry_similarity => None,
            Some(sim) => Some(1.0 - 0.5 * (iou + sim)),
            None => Some(1.0 - iou),
        }
    })?;
    let mut claimed = vec![false; fresh.len()];
    for (r, c) in matches {
        decision.updates[lost[r]] = Some(OutputRef::candidate(fresh[c]));
        claimed[c] = true;
    }
    Ok(fresh
        .iter()
        .zip(claimed)
        .filter(|(_, c)| !*c)
        .map(|(&j, _)| j)
        .collect())
}

#[cfg(test)]
mod tests {
    use omnitrack_data::BBox;

    use super::*;
    use crate::frame_outputs::Detection;
    use crate::kalman::KalmanConfig;
    use crate::tracklet::LifecycleConfig;

    const W: f64 = 1000.0;

    fn out(x: f64, score: f64, emb: f32) -> Detection {
        Detection::new(
            BBox::new(x, 100.0, 40.0, 100.0),
            score,
            vec![emb, 1.0 - emb],
        )
    }

    fn track(id: u64, x: f64, emb: f32) -> Tracklet {
        Tracklet::birth(
            id,
            &out(x, 0.9, emb),
            0,
            true,
            &KalmanConfig::default(),
            &LifecycleConfig::default(),
        )
    }

    #[test]
    fn thresholds_update_and_initialise() {
        let tracks = [track(1, 100.0, 1.0), track(2, 300.0, 1.0)];
        let outputs = FrameOutputs::new(
            vec![out(102.0, 0.8, 1.0), out(300.0, 0.4, 1.0)],
            vec![
                out(600.0, 0.7, 0.0),
                out(800.0, 0.3, 0.0),
                out(101.0, 0.95, 1.0),
            ],
        );
        let d = decide(&tracks, &outputs, &E2eConfig::default(), 0.6, W).unwrap();
        assert_eq!(d.updates, vec![Some(OutputRef::track(0)), None]);
        // The 0.95 candidate duplicates tracklet 1's update; the 0.3 one is below τ_I.
        assert_eq!(d.births, vec![OutputRef::candidate(0)]);
    }

    #[test]
    fn duplicate_track_outputs_keep_the_better_placed_tracklet() {
        let tracks = [track(1, 100.0, 1.0), track(2, 130.0, 1.0)];
        // Both outputs land at x = 100: tracklet 1's prediction is there, tracklet 2's is not.
        let outputs = FrameOutputs::new(vec![out(100.0, 0.8, 1.0), out(101.0, 0.9, 1.0)], vec![]);
        let d = decide(&tracks, &outputs, &E2eConfig::default(), 0.6, W).unwrap();
        assert_eq!(d.updates, vec![Some(OutputRef::track(0)), None]);
    }

    #[test]
    fn lost_tracklet_is_reclaimed_by_a_similar_candidate_only() {
        let life = LifecycleConfig::default();
        let mut lost = track(1, 100.0, 1.0);
        lost.miss(&life);
        let tracks = [lost];
        let same = FrameOutputs::new(vec![out(100.0, 0.1, 1.0)], vec![out(105.0, 0.9, 1.0)]);
        let d = decide(&tracks, &same, &E2eConfig::default(), 0.6, W).unwrap();
        assert_eq!(
            (d.updates[0], d.births.len()),
            (Some(OutputRef::candidate(0)), 0)
        );
        let other = FrameOutputs::new(vec![out(100.0, 0.1, 1.0)], vec![out(105.0, 0.9, 0.0)]);
        let d = decide(&tracks, &other, &E2eConfig::default(), 0.6, W).unwrap();
        assert_eq!(
            (d.updates[0], d.births),
            (None, vec![OutputRef::candidate(0)])
        );
    }
}
