//! The ensemble of the two branches (Alg. 1, line 13): one decision from the E2E and the TBD
//! decisions over the same tracklets and outputs.
//!
//! - A tracklet both branches update **agrees** and keeps its identity; when the branches chose
//!   different outputs, the higher-scoring one is used (ties: E2E's, the decoder's own identity).
//! - A tracklet only one branch updates is **recovered** by that branch.
//! - Conflicts are resolved greedily, agreeing updates first, then by score: an update is
//!   dropped when its output is already used or its box duplicates (wrap-aware IoU ≥ the
//!   duplicate threshold) an accepted update — one object, one tracklet.
//! - Births are the union of both branches' births, by score, dropped when their output is used
//!   or their box duplicates an accepted update or birth. So when one branch lost a tracklet
//!   and started a new identity on the same object, the other branch's continuation wins.

use crate::association::suppress_duplicates;
use crate::decision::BranchDecision;
use crate::decoder::{FrameOutputs, OutputRef};

/// Priority bonus of an update both branches agree on, above any score.
const AGREEMENT: f64 = 2.0;

/// Fuses the E2E and TBD decisions for the same live tracklets and outputs.
pub(crate) fn fuse(
    e2e: &BranchDecision,
    tbd: &BranchDecision,
    outputs: &FrameOutputs,
    duplicate_iou: f64,
    width: f64,
) -> BranchDecision {
    let proposals: Vec<Option<(OutputRef, f64)>> = e2e
        .updates
        .iter()
        .zip(&tbd.updates)
        .map(|(&e, &t)| propose(e, t, outputs))
        .collect();
    let mut fused = BranchDecision::none(proposals.len());
    let candidates: Vec<usize> = (0..proposals.len())
        .filter(|&i| proposals[i].is_some())
        .collect();
    let items: Vec<_> = candidates
        .iter()
        .filter_map(|&i| proposals[i].map(|(r, p)| (outputs.output(r).bbox, p)))
        .collect();
    let keep = suppress_duplicates(&items, &[], duplicate_iou, width);
    let mut order: Vec<usize> = (0..candidates.len()).filter(|&k| keep[k]).collect();
    order.sort_by(|&a, &b| items[b].1.total_cmp(&items[a].1));
    for k in order {
        let i = candidates[k];
        if let Some((r, _)) = proposals[i].filter(|(r, _)| !fused.uses(*r)) {
            fused.updates[i] = Some(r);
        }
    }
    fused.births = fuse_births(e2e, tbd, outputs, &fused, duplicate_iou, width);
    fused
}

/// One tracklet's proposal from the two branches with its priority.
fn propose(
    e2e: Option<OutputRef>,
    tbd: Option<OutputRef>,
    outputs: &FrameOutputs,
) -> Option<(OutputRef, f64)> {
    let score = |r: OutputRef| outputs.output(r).score;
    match (e2e, tbd) {
        (Some(e), Some(t)) => {
            let best = if score(t) > score(e) { t } else { e };
            Some((best, AGREEMENT + score(best)))
        }
        (Some(r), None) | (None, Some(r)) => Some((r, score(r))),
        (None, None) => None,
    }
}

/// Births of either branch that duplicate neither an accepted update nor each other.
fn fuse_births(
    e2e: &BranchDecision,
    tbd: &BranchDecision,
    outputs: &FrameOutputs,
    fused: &BranchDecision,
    duplicate_iou: f64,
    width: f64,
) -> Vec<OutputRef> {
    let mut births: Vec<OutputRef> = Vec::new();
    for &r in e2e.births.iter().chain(&tbd.births) {
        if !births.contains(&r) && !fused.uses(r) {
            births.push(r);
        }
    }
    let updated: Vec<_> = fused
        .updates
        .iter()
        .flatten()
        .map(|&r| outputs.output(r).bbox)
        .collect();
    let items: Vec<_> = births
        .iter()
        .map(|&r| (outputs.output(r).bbox, outputs.output(r).score))
        .collect();
    let keep = suppress_duplicates(&items, &updated, duplicate_iou, width);
    births
        .into_iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(r, _)| r)
        .collect()
}

#[cfg(test)]
mod tests {
    use omnitrack_data::BBox;

    use super::*;
    use crate::decoder::DecoderOutput;

    const W: f64 = 1000.0;

    fn out(x: f64, score: f64) -> DecoderOutput {
        DecoderOutput::new(BBox::new(x, 100.0, 40.0, 100.0), score, vec![])
    }

    fn decision(updates: Vec<Option<OutputRef>>, births: Vec<OutputRef>) -> BranchDecision {
        BranchDecision { updates, births }
    }

    #[test]
    fn each_branch_recovers_what_the_other_lost() {
        // Tracklet 0: only TBD keeps it (from a candidate); E2E started a new id there instead.
        // Tracklet 1: only E2E keeps it; TBD started a new id there instead.
        let outputs = FrameOutputs::new(
            vec![out(100.0, 0.3), out(500.0, 0.9)],
            vec![out(102.0, 0.9)],
        );
        let e2e = decision(
            vec![None, Some(OutputRef::track(1))],
            vec![OutputRef::candidate(0)],
        );
        let tbd = decision(
            vec![Some(OutputRef::candidate(0)), None],
            vec![OutputRef::track(1)],
        );
        let f = fuse(&e2e, &tbd, &outputs, 0.6, W);
        assert_eq!(
            f.updates,
            vec![Some(OutputRef::candidate(0)), Some(OutputRef::track(1))]
        );
        assert!(f.births.is_empty());
    }

    #[test]
    fn agreement_beats_a_single_branch_on_the_same_object() {
        // Tracklets 0 and 1 both claim the object at x = 100; both branches back tracklet 1.
        let outputs = FrameOutputs::new(vec![out(100.0, 0.95), out(101.0, 0.7)], vec![]);
        let e2e = decision(
            vec![Some(OutputRef::track(0)), Some(OutputRef::track(1))],
            vec![],
        );
        let tbd = decision(vec![None, Some(OutputRef::track(0))], vec![]);
        let f = fuse(&e2e, &tbd, &outputs, 0.6, W);
        assert_eq!(f.updates, vec![None, Some(OutputRef::track(0))]);
    }

    #[test]
    fn births_are_deduplicated_across_branches() {
        let outputs = FrameOutputs::new(
            vec![],
            vec![out(100.0, 0.8), out(101.0, 0.9), out(600.0, 0.9)],
        );
        let e2e = decision(
            vec![],
            vec![OutputRef::candidate(0), OutputRef::candidate(2)],
        );
        let tbd = decision(
            vec![],
            vec![OutputRef::candidate(1), OutputRef::candidate(2)],
        );
        let f = fuse(&e2e, &tbd, &outputs, 0.6, W);
        assert_eq!(
            f.births,
            vec![OutputRef::candidate(2), OutputRef::candidate(1)]
        );
    }
}
