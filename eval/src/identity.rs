//! Identity metrics (Ristani et al., 2016) as TrackEval's `metrics/identity.py`, IoU ≥ 0.5
//! (tested without eps, as TrackEval does).
//!
//! TrackEval solves a (G+T)² assignment of ids to ids or to "unmatched" dummies. Its optimum
//! is `Σ gt_cnt + Σ trk_cnt − 2·W` with `W` the largest total number of co-matched frames over
//! a one-to-one id matching, so IDTP = W, IDFN = Σ gt_cnt − W and IDFP = Σ trk_cnt − W are
//! unique; W is found here on the sparse graph of id pairs that ever match.

use crate::assign::max_weight_matching;
use crate::error::Result;
use crate::pairs::{self, PairMap};
use crate::sequence_data::SeqData;

/// IoU threshold of an identity match.
pub(crate) const THRESHOLD: f64 = 0.5;

/// Identity results of one sequence or a combination.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Identity {
    /// Identity true positives.
    pub idtp: u64,
    /// Identity false negatives.
    pub idfn: u64,
    /// Identity false positives.
    pub idfp: u64,
}

impl Identity {
    /// Evaluates one sequence; `pairs` comes from [`pairs::gather`] on the same data.
    pub(crate) fn evaluate(data: &SeqData, pairs: &PairMap) -> Result<Self> {
        let (n_gt, n_trk) = (data.num_gt_dets() as u64, data.num_trk_dets() as u64);
        if n_gt == 0 || n_trk == 0 {
            return Ok(Self {
                idtp: 0,
                idfn: n_gt,
                idfp: n_trk,
            });
        }
        let edges: Vec<(u32, u32, f64)> = pairs
            .iter()
            .filter(|(_, p)| p.id_matches > 0)
            .map(|(&key, p)| {
                let (g, k) = pairs::ids(key);
                (g, k, f64::from(p.id_matches))
            })
            .collect();
        let idtp = max_weight_matching(&edges)?.round() as u64;
        Ok(Self {
            idtp,
            idfn: n_gt - idtp,
            idfp: n_trk - idtp,
        })
    }

    /// Combines sequences by summing the counts.
    pub(crate) fn combine(all: &[&Identity]) -> Self {
        all.iter().fold(Self::default(), |a, b| Self {
            idtp: a.idtp + b.idtp,
            idfn: a.idfn + b.idfn,
            idfp: a.idfp + b.idfp,
        })
    }

    /// IDF1 = IDTP / max(1, IDTP + ½ IDFP + ½ IDFN).
    pub fn idf1(&self) -> f64 {
        self.idtp as f64
            / (self.idtp as f64 + 0.5 * self.idfp as f64 + 0.5 * self.idfn as f64).max(1.0)
    }

    /// IDR = IDTP / max(1, IDTP + IDFN).
    pub fn idr(&self) -> f64 {
        self.idtp as f64 / ((self.idtp + self.idfn) as f64).max(1.0)
    }

    /// IDP = IDTP / max(1, IDTP + IDFP).
    pub fn idp(&self) -> f64 {
        self.idtp as f64 / ((self.idtp + self.idfp) as f64).max(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence_data::Preproc;
    use crate::sequence_data::tests::{g, input, k, random_seq};
    use proptest::prelude::*;

    /// TrackEval's own formulation: a (G+T)² assignment with dummy rows and columns.
    fn trackeval_dense(d: &SeqData) -> Identity {
        let (g, t) = (d.num_gt_ids, d.num_trk_ids);
        let (gc, tc) = (d.gt_counts(), d.trk_counts());
        let mut pm = vec![0.0; g * t];
        for fr in d.frames() {
            for (i, &gi) in fr.gt.iter().enumerate() {
                for (j, &kj) in fr.trk.iter().enumerate() {
                    if fr.s(i, j) >= 0.5 {
                        pm[gi as usize * t + kj as usize] += 1.0;
                    }
                }
            }
        }
        let n = g + t;
        let (mut fn_m, mut fp_m) = (vec![0.0; n * n], vec![0.0; n * n]);
        for r in 0..n {
            for c in 0..n {
                let (ix, real_r, real_c) = (r * n + c, r < g, c < t);
                match (real_r, real_c) {
                    (true, true) => {
                        fn_m[ix] = gc[r] - pm[r * t + c];
                        fp_m[ix] = tc[c] - pm[r * t + c];
                    }
                    (true, false) => fn_m[ix] = if c - t == r { gc[r] } else { 1e10 },
                    (false, true) => fp_m[ix] = if r - g == c { tc[c] } else { 1e10 },
                    (false, false) => {}
                }
            }
        }
        let cost: Vec<f64> = fn_m.iter().zip(&fp_m).map(|(a, b)| a + b).collect();
        let (rows, cols) = lsap::solve(n, n, &cost, false).unwrap();
        let idfn: f64 = rows.iter().zip(&cols).map(|(&r, &c)| fn_m[r * n + c]).sum();
        let idfp: f64 = rows.iter().zip(&cols).map(|(&r, &c)| fp_m[r * n + c]).sum();
        let idtp = gc.iter().sum::<f64>() - idfn;
        Identity {
            idtp: idtp as u64,
            idfn: idfn as u64,
            idfp: idfp as u64,
        }
    }

    proptest! {
        #[test]
        fn sparse_matching_equals_trackeval_dense_assignment(d in random_seq()) {
            let got = Identity::evaluate(&d, &pairs::gather(&d)).unwrap();
            if d.num_gt_dets() > 0 && d.num_trk_dets() > 0 {
                prop_assert_eq!(got, trackeval_dense(&d));
            }
            prop_assert_eq!(got.idtp + got.idfn, d.num_gt_dets() as u64);
            prop_assert_eq!(got.idtp + got.idfp, d.num_trk_dets() as u64);
        }
    }

    const B: [f64; 4] = [0.0, 0.0, 10.0, 10.0];

    fn eval(
        n: u32,
        gt: Vec<crate::sequence_data::GtBox>,
        trk: Vec<crate::sequence_data::TrkBox>,
    ) -> Identity {
        let d = SeqData::build(&input(n, gt, trk), Preproc::None).unwrap();
        Identity::evaluate(&d, &pairs::gather(&d)).unwrap()
    }

    #[test]
    fn hand_vectors() {
        let a = eval(
            3,
            (0..3).map(|t| g(t, 1, B)).collect(),
            vec![k(0, 1, B), k(1, 1, B), k(2, 2, B)],
        );
        assert_eq!((a.idtp, a.idfn, a.idfp), (2, 1, 1));
        assert!((a.idf1() - 2.0 / 3.0).abs() < 1e-12);
        let trk = vec![
            k(0, 7, [0.0, 0.0, 10.0, 5.0]),
            k(1, 7, B),
            k(1, 8, [100.0, 100.0, 10.0, 10.0]),
        ];
        let b = eval(2, vec![g(0, 1, B), g(1, 1, B)], trk);
        assert_eq!((b.idtp, b.idfn, b.idfp), (2, 0, 1));
        assert!((b.idf1() - 0.8).abs() < 1e-12);
        assert!((Identity::combine(&[&a, &b]).idf1() - 0.7272727273).abs() < 1e-9);
    }

    #[test]
    fn global_matching_beats_greedy() {
        // Co-matched frames: (gt1, trk1) = 2, (gt1, trk2) = 2, (gt2, trk1) = 2. The optimum pairs
        // gt1↔trk2 and gt2↔trk1 (4 frames), not gt1↔trk1 alone (2 frames).
        let far = [50.0, 0.0, 10.0, 10.0];
        let gt = (0..4)
            .map(|t| g(t, 1, B))
            .chain((2..4).map(|t| g(t, 2, far)))
            .collect();
        let trk = vec![
            k(0, 1, B),
            k(1, 1, B),
            k(2, 1, far),
            k(3, 1, far),
            k(2, 2, B),
            k(3, 2, B),
        ];
        let r = eval(4, gt, trk);
        assert_eq!((r.idtp, r.idfn, r.idfp), (4, 2, 2));
        let e = eval(2, vec![], vec![k(0, 1, B)]);
        assert_eq!((e.idtp, e.idfn, e.idfp), (0, 0, 1));
    }
}
