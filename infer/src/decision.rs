//! What a branch decides for one frame: which output updates each tracklet and which outputs
//! start new tracklets. Branches only decide; the manager applies the decision.

use crate::frame_outputs::OutputRef;

/// The decision of one branch (E2E, TBD or their ensemble) for one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct BranchDecision {
    /// Per live tracklet (in tracklet order), the output that updates it, or `None` if the
    /// tracklet is missed this frame.
    pub(crate) updates: Vec<Option<OutputRef>>,
    /// Outputs that start new tracklets.
    pub(crate) births: Vec<OutputRef>,
}

impl BranchDecision {
    /// A decision that updates none of `tracklets` tracklets and starts none.
    pub(crate) fn none(tracklets: usize) -> Self {
        Self {
            updates: vec![None; tracklets],
            births: Vec::new(),
        }
    }

    /// Whether `r` already updates a tracklet or starts one.
    pub(crate) fn uses(&self, r: OutputRef) -> bool {
        self.updates.contains(&Some(r)) || self.births.contains(&r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_decision_uses_nothing() {
        let mut d = BranchDecision::none(2);
        assert_eq!(d.updates, vec![None, None]);
        assert!(!d.uses(OutputRef::track(0)));
        d.updates[1] = Some(OutputRef::candidate(3));
        d.births.push(OutputRef::track(0));
        assert!(d.uses(OutputRef::candidate(3)) && d.uses(OutputRef::track(0)));
        assert!(!d.uses(OutputRef::candidate(0)));
    }
}
