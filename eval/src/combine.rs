//! All metrics of one sequence, and their combination over sequences as TrackEval (HOTA,
//! CLEAR, Identity) and the JRDB toolkit (OSPA) combine them.

use crate::clear::Clear;
use crate::error::Result;
use crate::hota::{self, Hota};
use crate::identity::Identity;
use crate::ospa::Ospa;
use crate::pairs;
use crate::report::Summary;
use crate::sequence_data::SeqData;

/// HOTA, CLEAR, Identity and OSPA(2) of one sequence or of a combination.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceResult {
    /// HOTA family, per α.
    pub hota: Hota,
    /// CLEAR MOT.
    pub clear: Clear,
    /// Identity.
    pub identity: Identity,
    /// OSPA(2).
    pub ospa: Ospa,
}

impl SequenceResult {
    /// Evaluates one preprocessed sequence.
    pub(crate) fn evaluate(data: &SeqData) -> Result<Self> {
        let pairs = pairs::gather(data);
        Ok(Self {
            hota: Hota::evaluate(data, &pairs)?,
            clear: Clear::evaluate(data)?,
            identity: Identity::evaluate(data, &pairs)?,
            ospa: Ospa::evaluate(data, &pairs)?,
        })
    }

    /// Combines sequences: HOTA from summed counts and TP-weighted association scores, CLEAR
    /// and Identity from summed counts, OSPA as the mean over sequences.
    pub(crate) fn combine(all: &[&SequenceResult]) -> Self {
        Self {
            hota: Hota::combine(&all.iter().map(|r| &r.hota).collect::<Vec<_>>()),
            clear: Clear::combine(&all.iter().map(|r| &r.clear).collect::<Vec<_>>()),
            identity: Identity::combine(&all.iter().map(|r| &r.identity).collect::<Vec<_>>()),
            ospa: Ospa::combine(&all.iter().map(|r| &r.ospa).collect::<Vec<_>>()),
        }
    }

    /// The reported numbers (HOTA family averaged over α).
    pub fn summary(&self) -> Summary {
        let (h, c, i) = (&self.hota, &self.clear, &self.identity);
        Summary {
            hota: hota::mean(&h.hota()),
            det_a: hota::mean(&h.det_a()),
            ass_a: hota::mean(&h.ass_a),
            loc_a: hota::mean(&h.loc_a),
            det_re: hota::mean(&h.det_re()),
            det_pr: hota::mean(&h.det_pr()),
            ass_re: hota::mean(&h.ass_re),
            ass_pr: hota::mean(&h.ass_pr),
            mota: c.mota,
            motp: c.motp,
            idsw: c.idsw,
            frag: c.frag,
            mt: c.mt,
            pt: c.pt,
            ml: c.ml,
            clr_tp: c.tp,
            clr_fn: c.fn_,
            clr_fp: c.fp,
            idf1: i.idf1(),
            idp: i.idp(),
            idr: i.idr(),
            idtp: i.idtp,
            idfn: i.idfn,
            idfp: i.idfp,
            ospa: self.ospa.ospa,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence_data::Preproc;
    use crate::sequence_data::tests::{g, input, k, random_seq};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn metrics_stay_in_range_and_counts_add_up(d in random_seq()) {
            let r = SequenceResult::evaluate(&d).unwrap();
            let s = r.summary();
            for v in [s.hota, s.det_a, s.ass_a, s.loc_a, s.det_re, s.det_pr, s.ass_re, s.ass_pr, s.motp, s.idf1, s.idp, s.idr, s.ospa] {
                prop_assert!((0.0..=1.0 + 1e-12).contains(&v), "{:?}", s);
            }
            prop_assert!(s.mota <= 1.0);
            prop_assert_eq!(s.clr_tp + s.clr_fn, d.num_gt_dets() as u64);
            prop_assert_eq!(s.clr_tp + s.clr_fp, d.num_trk_dets() as u64);
            prop_assert_eq!(s.mt + s.pt + s.ml, d.num_gt_ids as u64);
            for a in 0..hota::NUM_ALPHAS {
                prop_assert_eq!(r.hota.tp[a] + r.hota.fn_[a], d.num_gt_dets() as f64);
                if a > 0 {
                    prop_assert!(r.hota.tp[a] <= r.hota.tp[a - 1]);
                }
            }
        }
    }

    const B: [f64; 4] = [0.0, 0.0, 10.0, 10.0];

    fn run(
        n: u32,
        gt: Vec<crate::sequence_data::GtBox>,
        trk: Vec<crate::sequence_data::TrkBox>,
    ) -> SequenceResult {
        SequenceResult::evaluate(&SeqData::build(&input(n, gt, trk), Preproc::None).unwrap())
            .unwrap()
    }

    #[test]
    fn seq_a_plus_b_combined_summary() {
        let a = run(
            3,
            (0..3).map(|t| g(t, 1, B)).collect(),
            vec![k(0, 1, B), k(1, 1, B), k(2, 2, B)],
        );
        let trk = vec![
            k(0, 7, [0.0, 0.0, 10.0, 5.0]),
            k(1, 7, B),
            k(1, 8, [100.0, 100.0, 10.0, 10.0]),
        ];
        let b = run(2, vec![g(0, 1, B), g(1, 1, B)], trk);
        let s = SequenceResult::combine(&[&a, &b]).summary();
        let want = [
            (s.hota, 0.6646348397),
            (s.det_a, 0.7092731830),
            (s.ass_a, 0.6228070175),
            (s.mota, 0.6),
            (s.motp, 0.9),
            (s.idf1, 0.7272727273),
            (s.ospa, 0.6458333333),
        ];
        for (got, want) in want {
            assert!((got - want).abs() < 1e-9, "{got} != {want}");
        }
        let sa = a.summary();
        assert!((sa.hota - 0.7453559925).abs() < 1e-9 && (sa.mota - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(
            (sa.idsw, sa.frag, sa.mt, sa.idtp, sa.idfn, sa.idfp),
            (1, 0, 1, 2, 1, 1)
        );
    }

    #[test]
    fn empty_sequences_and_their_combination() {
        let no_trk = run(2, vec![g(0, 1, B), g(1, 1, B)], vec![]).summary();
        assert_eq!(
            (
                no_trk.hota,
                no_trk.loc_a,
                no_trk.mota,
                no_trk.ml,
                no_trk.idfn,
                no_trk.ospa
            ),
            (0.0, 1.0, 0.0, 1, 2, 1.0)
        );
        let no_gt = run(1, vec![], vec![k(0, 1, B)]);
        let s = no_gt.summary();
        assert_eq!((s.hota, s.mota, s.idfp, s.clr_fp), (0.0, 0.0, 1, 1));
        assert_eq!(SequenceResult::combine(&[&no_gt]).summary().mota, -1.0);
    }
}
