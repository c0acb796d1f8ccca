//! The ensemble of the two branches (Alg. 1, line 13): one decision from the E2E and the TBD
//! decisions over the same tracklets and outputs.
//!
//! - A tracklet both branches update **agrees** and keeps its identity; when the branches chose
//!   different outputs, E2E's is used (`on_disagreement`). E2E's output is the tracklet's own
//!   FlexiTrack output (or its re-entry candidate), while TBD's may be another tracklet's: TBD
//!   treats every output as an anonymous detection, so its choice is where swaps come from.
//! - A tracklet only one branch updates is **recovered** by that branch. An update only E2E
//!   proposes from the tracklet's own FlexiTrack output must be **supported** by a candidate
//!   (a learnable-instance output on the same object: wrap-aware IoU ≥ `support_iou`, score ≥
//!   `support_score`). The learnable instances are trained to detect every object, tracked or
//!   not, so a FlexiTrack output that no candidate backs and that TBD's motion gate rejected is
//!   a track instance that kept its confidence after losing its target (a ghost).
//! - Conflicts are resolved greedily, agreeing updates first, then by score: an update is
//!   dropped when its output is already used or its box duplicates (wrap-aware IoU ≥ the
//!   duplicate threshold) an accepted update — one object, one tracklet.
//! - Births are TBD's, plus E2E's that score at least `e2e_birth_score` (TBD's new-track
//!   threshold by default), by score, dropped when their output is used or their box duplicates
//!   an accepted update or birth. So when one branch lost a tracklet and started a new identity
//!   on the same object, the other branch's continuation wins. E2E's own τ_I is lower, and a
//!   tracklet born on a weak hallucinated candidate is kept alive by its track instance, whose
//!   confidence grows on it.
//!
//! Each rule was measured: docs/results.md, "How the ensemble rules were chosen" and "The
//! ensemble's output rule and the strict controller".

use serde::{Deserialize, Serialize};

use crate::association::{suppress_duplicates, wrap_iou};
use crate::decision::BranchDecision;
use crate::error::{Result, check_range};
use crate::frame_outputs::{FrameOutputs, OutputRef, OutputSource};

/// Whose output a tracklet takes when both branches update it with different outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preference {
    /// The E2E branch's: the tracklet's own FlexiTrack output or its re-entry candidate.
    E2e,
    /// The TBD branch's: the output its motion-gated association chose.
    Tbd,
}

/// Priority bonus of an update both branches agree on, above any score.
const AGREEMENT: f64 = 2.0;

/// Thresholds of the ensemble.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnsembleConfig {
    /// Least wrap-aware IoU between an E2E-only FlexiTrack update and a supporting candidate.
    pub support_iou: f64,
    /// Least score of a supporting candidate.
    pub support_score: f64,
    /// Least score of a birth only E2E proposes, here and in the E2E frames of `auto`.
    pub e2e_birth_score: f64,
    /// Whose output wins when both branches update a tracklet with different outputs.
    pub on_disagreement: Preference,
}

impl Default for EnsembleConfig {
    fn default() -> Self {
        Self {
            support_iou: 0.5,
            support_score: 0.3,
            e2e_birth_score: 0.7,
            on_disagreement: Preference::E2e,
        }
    }
}

impl EnsembleConfig {
    /// Checks that every threshold lies in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        check_range("ensemble.support_iou", self.support_iou, 0.0, 1.0)?;
        check_range("ensemble.support_score", self.support_score, 0.0, 1.0)?;
        check_range("ensemble.e2e_birth_score", self.e2e_birth_score, 0.0, 1.0)
    }
}

/// Fuses the E2E and TBD decisions for the same live tracklets and outputs.
pub(crate) fn fuse(
    e2e: &BranchDecision,
    tbd: &BranchDecision,
    outputs: &FrameOutputs,
    config: &EnsembleConfig,
    duplicate_iou: f64,
    width: f64,
) -> BranchDecision {
    let supported = |r: OutputRef| is_supported(r, outputs, config, width);
    let proposals: Vec<Option<(OutputRef, f64)>> = e2e
        .updates
        .iter()
        .zip(&tbd.updates)
        .map(|(&e, &t)| {
            let e = e.filter(|&r| t.is_some() || supported(r));
            propose(e, t, config.on_disagreement, outputs)
        })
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
    fused.births = fuse_births(e2e, tbd, outputs, &fused, config, duplicate_iou, width);
    fused
}

/// Drops the births of an E2E decision that score below `e2e_birth_score`: in `auto`, the
/// tracklets an E2E frame starts are kept up by the ensemble afterwards, so they must pass the
/// ensemble's test. E2E's τ_I alone let through weak candidates that became ghost tracks.
pub(crate) fn confident_births(
    mut e2e: BranchDecision,
    outputs: &FrameOutputs,
    config: &EnsembleConfig,
) -> BranchDecision {
    e2e.births
        .retain(|&r| is_confident_birth(r, outputs, config));
    e2e
}

/// Whether a birth only E2E proposes scores high enough to start a tracklet.
fn is_confident_birth(r: OutputRef, outputs: &FrameOutputs, config: &EnsembleConfig) -> bool {
    outputs.output(r).score >= config.e2e_birth_score
}

/// Whether `r` is a candidate, or a FlexiTrack output that a candidate backs.
fn is_supported(r: OutputRef, outputs: &FrameOutputs, config: &EnsembleConfig, width: f64) -> bool {
    if r.source == OutputSource::Candidate {
        return true;
    }
    let b = outputs.output(r).bbox;
    outputs.candidates.iter().any(|c| {
        c.score >= config.support_score && wrap_iou(&c.bbox, &b, width) >= config.support_iou
    })
}

/// One tracklet's proposal from the two branches with its priority (E2E's already filtered).
fn propose(
    e2e: Option<OutputRef>,
    tbd: Option<OutputRef>,
    prefer: Preference,
    outputs: &FrameOutputs,
) -> Option<(OutputRef, f64)> {
    let score = |r: OutputRef| outputs.output(r).score;
    match (e2e, tbd) {
        (Some(e), Some(t)) => {
            let r = match prefer {
                Preference::E2e => e,
                Preference::Tbd => t,
            };
            Some((r, AGREEMENT + score(r)))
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
    config: &EnsembleConfig,
    duplicate_iou: f64,
    width: f64,
) -> Vec<OutputRef> {
    let mut births: Vec<OutputRef> = Vec::new();
    let confident =
        |r: &&OutputRef| tbd.births.contains(r) || is_confident_birth(**r, outputs, config);
    for &r in e2e.births.iter().filter(confident).chain(&tbd.births) {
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
    use super::*;
    use crate::test_support::{W, out};

    fn decision(updates: Vec<Option<OutputRef>>, births: Vec<OutputRef>) -> BranchDecision {
        BranchDecision { updates, births }
    }

    #[test]
    fn each_branch_recovers_what_the_other_lost() {
        // Tracklet 0: only TBD keeps it (from a candidate); E2E started a new id there instead.
        // Tracklet 1: only E2E keeps it, backed by candidate 1; TBD started a new id there.
        let outputs = FrameOutputs::new(
            vec![out(100.0, 0.3), out(500.0, 0.9)],
            vec![out(102.0, 0.9), out(503.0, 0.4)],
        );
        let e2e = decision(
            vec![None, Some(OutputRef::track(1))],
            vec![OutputRef::candidate(0)],
        );
        let tbd = decision(
            vec![Some(OutputRef::candidate(0)), None],
            vec![OutputRef::track(1)],
        );
        let f = fuse(&e2e, &tbd, &outputs, &EnsembleConfig::default(), 0.6, W);
        assert_eq!(
            f.updates,
            vec![Some(OutputRef::candidate(0)), Some(OutputRef::track(1))]
        );
        assert!(f.births.is_empty());
    }

    #[test]
    fn an_e2e_only_update_needs_a_supporting_candidate() {
        // Both FlexiTrack outputs are confident and TBD's gate rejected both. No candidate is
        // near tracklet 0's (IoU 10/70 with the one at x = 130): a ghost. Tracklet 1's is backed
        // by a weak candidate (IoU 39/41): a recovery.
        let tracks = vec![out(100.0, 0.9), out(500.0, 0.9)];
        let outputs = FrameOutputs::new(tracks.clone(), vec![out(130.0, 0.9), out(501.0, 0.3)]);
        let e2e = decision(
            vec![Some(OutputRef::track(0)), Some(OutputRef::track(1))],
            vec![],
        );
        let tbd = decision(vec![None, None], vec![]);
        let fused = |outputs: &FrameOutputs, config: &EnsembleConfig| {
            fuse(&e2e, &tbd, outputs, config, 0.6, W).updates
        };
        let default = EnsembleConfig::default();
        assert_eq!(
            fused(&outputs, &default),
            vec![None, Some(OutputRef::track(1))]
        );
        let strict = EnsembleConfig {
            support_score: 0.5,
            ..default
        };
        assert_eq!(fused(&outputs, &strict), vec![None, None]);
        // A candidate at IoU 30/50 backs tracklet 0 too.
        let backed = FrameOutputs::new(tracks, vec![out(110.0, 0.9), out(501.0, 0.3)]);
        let both = vec![Some(OutputRef::track(0)), Some(OutputRef::track(1))];
        assert_eq!(fused(&backed, &default), both);
    }

    #[test]
    fn agreement_beats_a_single_branch_on_the_same_object() {
        // Tracklets 0 and 1 both claim the object at x = 100, tracklet 0 backed by a candidate;
        // both branches update tracklet 1, TBD with tracklet 0's output.
        let outputs = FrameOutputs::new(
            vec![out(100.0, 0.95), out(101.0, 0.7)],
            vec![out(100.5, 0.9)],
        );
        let e2e = decision(
            vec![Some(OutputRef::track(0)), Some(OutputRef::track(1))],
            vec![],
        );
        let tbd = decision(vec![None, Some(OutputRef::track(0))], vec![]);
        let fused = |on_disagreement| {
            let config = EnsembleConfig {
                on_disagreement,
                ..EnsembleConfig::default()
            };
            fuse(&e2e, &tbd, &outputs, &config, 0.6, W).updates
        };
        assert_eq!(
            fused(Preference::E2e),
            vec![None, Some(OutputRef::track(1))]
        );
        assert_eq!(
            fused(Preference::Tbd),
            vec![None, Some(OutputRef::track(0))]
        );
    }

    #[test]
    fn on_disagreement_the_preferred_choice_wins() {
        // Tracklet 0: E2E keeps its FlexiTrack output, TBD's motion gate chose a candidate
        // beside it. Tracklets 1 and 2 crossed: TBD swapped their outputs, E2E did not.
        let outputs = FrameOutputs::new(
            vec![out(100.0, 0.95), out(300.0, 0.9), out(330.0, 0.9)],
            vec![out(104.0, 0.6)],
        );
        let tracks = |order: [usize; 3]| order.map(|i| Some(OutputRef::track(i))).to_vec();
        let e2e = decision(tracks([0, 1, 2]), vec![]);
        let tbd = decision(
            vec![
                Some(OutputRef::candidate(0)),
                Some(OutputRef::track(2)),
                Some(OutputRef::track(1)),
            ],
            vec![],
        );
        let fused = |on_disagreement| {
            let config = EnsembleConfig {
                on_disagreement,
                ..EnsembleConfig::default()
            };
            fuse(&e2e, &tbd, &outputs, &config, 0.6, W)
        };
        let f = fused(Preference::E2e);
        assert_eq!(f.updates, tracks([0, 1, 2]));
        assert!(f.births.is_empty(), "the unused candidate starts nothing");
        let f = fused(Preference::Tbd);
        assert_eq!(f.updates, tbd.updates);
        assert!(
            f.births.is_empty(),
            "the unused track output starts nothing"
        );
    }

    #[test]
    fn weak_births_of_e2e_alone_are_dropped() {
        let outputs = FrameOutputs::new(
            vec![],
            vec![out(100.0, 0.55), out(300.0, 0.75), out(500.0, 0.55)],
        );
        let e2e = decision(
            vec![],
            vec![OutputRef::candidate(0), OutputRef::candidate(1)],
        );
        // TBD runs its own threshold; what it starts is kept whatever the score.
        let tbd = decision(vec![], vec![OutputRef::candidate(2)]);
        let f = fuse(&e2e, &tbd, &outputs, &EnsembleConfig::default(), 0.6, W);
        assert_eq!(
            f.births,
            vec![OutputRef::candidate(1), OutputRef::candidate(2)]
        );
        let lenient = EnsembleConfig {
            e2e_birth_score: 0.5,
            ..EnsembleConfig::default()
        };
        let f = fuse(&e2e, &tbd, &outputs, &lenient, 0.6, W);
        assert_eq!(f.births.len(), 3);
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
        let f = fuse(&e2e, &tbd, &outputs, &EnsembleConfig::default(), 0.6, W);
        assert_eq!(
            f.births,
            vec![OutputRef::candidate(2), OutputRef::candidate(1)]
        );
    }
}
