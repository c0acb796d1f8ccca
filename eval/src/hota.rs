//! HOTA (Luiten et al., IJCV 2021) exactly as TrackEval's `metrics/hota.py` computes it:
//! a global soft-association prior, one Hungarian assignment per frame, and per-α thresholds.

use crate::assign::Assigner;
use crate::error::Result;
use crate::pairs::{self, PairMap};
use crate::sequence_data::{EPS, SeqData};

/// Number of localisation thresholds α.
pub(crate) const NUM_ALPHAS: usize = 19;

/// The α grid `np.arange(0.05, 0.99, 0.05)`, computed as NumPy does (`start + i·delta`, with
/// `delta` the difference of the first two values), so `ALPHAS[9]` is exactly 0.5.
pub(crate) fn alphas() -> [f64; NUM_ALPHAS] {
    let delta = (0.05 + 0.05) - 0.05;
    std::array::from_fn(|i| 0.05 + i as f64 * delta)
}

type PerAlpha = [f64; NUM_ALPHAS];

/// HOTA results of one sequence or a combination, per α.
#[derive(Debug, Clone, PartialEq)]
pub struct Hota {
    /// True positives per α.
    pub tp: PerAlpha,
    /// False negatives per α.
    pub fn_: PerAlpha,
    /// False positives per α.
    pub fp: PerAlpha,
    /// Association accuracy per α.
    pub ass_a: PerAlpha,
    /// Association recall per α.
    pub ass_re: PerAlpha,
    /// Association precision per α.
    pub ass_pr: PerAlpha,
    /// Localisation accuracy per α.
    pub loc_a: PerAlpha,
}

impl Hota {
    fn empty(tp_fn_fp: (f64, f64)) -> Self {
        Self {
            tp: [0.0; NUM_ALPHAS],
            fn_: [tp_fn_fp.0; NUM_ALPHAS],
            fp: [tp_fn_fp.1; NUM_ALPHAS],
            ass_a: [0.0; NUM_ALPHAS],
            ass_re: [0.0; NUM_ALPHAS],
            ass_pr: [0.0; NUM_ALPHAS],
            loc_a: [1.0; NUM_ALPHAS],
        }
    }

    /// Evaluates one sequence; `pairs` comes from [`pairs::gather`] on the same data.
    pub(crate) fn evaluate(data: &SeqData, pairs: &PairMap) -> Result<Self> {
        let (n_gt, n_trk) = (data.num_gt_dets() as f64, data.num_trk_dets() as f64);
        if data.num_trk_dets() == 0 || data.num_gt_dets() == 0 {
            return Ok(Self::empty((n_gt, n_trk)));
        }
        let gt_cnt = data.gt_counts();
        let trk_cnt = data.trk_counts();
        // Pass 1 (in `pairs`): A[g,k] = PM / (gt_cnt + trk_cnt − PM); A = 0 for pairs never overlapping.
        let prior = |g: u32, k: u32| {
            pairs.get(&pairs::key(g, k)).map_or(0.0, |p| {
                let pm = p.soft_matches;
                pm / (gt_cnt[g as usize] + trk_cnt[k as usize] - pm)
            })
        };
        let mut res = Self::empty((0.0, 0.0));
        res.loc_a = [0.0; NUM_ALPHAS];
        let alphas = alphas();
        // Each match is recorded once with the number of α it passes (a prefix of the grid).
        let mut matches: Vec<(u32, u32, u8)> = Vec::with_capacity(data.num_gt_dets());
        let mut assigner = Assigner::default();
        for fr in data.frames() {
            let (ng, nt) = (fr.gt.len(), fr.trk.len());
            let mut kept = [0.0; NUM_ALPHAS];
            if ng > 0 && nt > 0 {
                let score = |i: usize, j: usize| {
                    let s = fr.s(i, j);
                    if s > 0.0 {
                        prior(fr.gt[i], fr.trk[j]) * s
                    } else {
                        0.0
                    }
                };
                assigner.maximise(ng, nt, score, |i, j, _| {
                    let s = fr.s(i, j);
                    let passed = alphas.iter().take_while(|&&a| s >= a - EPS).count();
                    for (k, l) in kept.iter_mut().zip(res.loc_a.iter_mut()).take(passed) {
                        *k += 1.0;
                        *l += s;
                    }
                    if passed > 0 {
                        matches.push((fr.gt[i], fr.trk[j], passed as u8));
                    }
                })?;
            }
            for (a, &kp) in kept.iter().enumerate() {
                res.tp[a] += kp;
                res.fn_[a] += ng as f64 - kp;
                res.fp[a] += nt as f64 - kp;
            }
        }
        res.association(&mut matches, &gt_cnt, &trk_cnt);
        for a in 0..NUM_ALPHAS {
            res.loc_a[a] = res.loc_a[a].max(1e-10) / res.tp[a].max(1e-10);
        }
        Ok(res)
    }

    /// AssA, AssRe and AssPr from the per-pair match counts.
    fn association(&mut self, matches: &mut [(u32, u32, u8)], gt_cnt: &[f64], trk_cnt: &[f64]) {
        matches.sort_unstable();
        // Per α: Σ M·A, Σ M·(M / gt_cnt), Σ M·(M / trk_cnt) over the id pairs.
        let mut sums = [[0.0; 3]; NUM_ALPHAS];
        for group in matches.chunk_by(|a, b| (a.0, a.1) == (b.0, b.1)) {
            let (gc, tc) = (gt_cnt[group[0].0 as usize], trk_cnt[group[0].1 as usize]);
            for (a, acc) in sums.iter_mut().enumerate() {
                let m = group.iter().filter(|e| e.2 as usize > a).count() as f64;
                acc[0] += m * (m / (gc + tc - m).max(1.0));
                acc[1] += m * (m / gc.max(1.0));
                acc[2] += m * (m / tc.max(1.0));
            }
        }
        for (a, acc) in sums.iter().enumerate() {
            let tp = self.tp[a].max(1.0);
            self.ass_a[a] = acc[0] / tp;
            self.ass_re[a] = acc[1] / tp;
            self.ass_pr[a] = acc[2] / tp;
        }
    }

    /// Combines sequences as TrackEval's `combine_sequences`: counts summed, association
    /// scores and LocA weighted by TP.
    pub(crate) fn combine(all: &[&Hota]) -> Self {
        let mut res = Self::empty((0.0, 0.0));
        for a in 0..NUM_ALPHAS {
            let sum = |f: &dyn Fn(&Hota) -> f64| all.iter().map(|h| f(h)).sum::<f64>();
            res.tp[a] = sum(&|h| h.tp[a]);
            res.fn_[a] = sum(&|h| h.fn_[a]);
            res.fp[a] = sum(&|h| h.fp[a]);
            let tp = res.tp[a];
            res.ass_a[a] = sum(&|h| h.ass_a[a] * h.tp[a]) / tp.max(1.0);
            res.ass_re[a] = sum(&|h| h.ass_re[a] * h.tp[a]) / tp.max(1.0);
            res.ass_pr[a] = sum(&|h| h.ass_pr[a] * h.tp[a]) / tp.max(1.0);
            res.loc_a[a] = sum(&|h| h.loc_a[a] * h.tp[a]).max(1e-10) / tp.max(1e-10);
        }
        res
    }

    /// DetRe per α: TP / max(1, TP + FN).
    pub fn det_re(&self) -> PerAlpha {
        std::array::from_fn(|a| self.tp[a] / (self.tp[a] + self.fn_[a]).max(1.0))
    }

    /// DetPr per α: TP / max(1, TP + FP).
    pub fn det_pr(&self) -> PerAlpha {
        std::array::from_fn(|a| self.tp[a] / (self.tp[a] + self.fp[a]).max(1.0))
    }

    /// DetA per α: TP / max(1, TP + FN + FP).
    pub fn det_a(&self) -> PerAlpha {
        std::array::from_fn(|a| self.tp[a] / (self.tp[a] + self.fn_[a] + self.fp[a]).max(1.0))
    }

    /// HOTA per α: √(DetA · AssA).
    pub fn hota(&self) -> PerAlpha {
        let det_a = self.det_a();
        std::array::from_fn(|a| (det_a[a] * self.ass_a[a]).sqrt())
    }
}

/// Mean over the α grid, the number TrackEval reports.
pub(crate) fn mean(v: &PerAlpha) -> f64 {
    v.iter().sum::<f64>() / NUM_ALPHAS as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence_data::tests::{g, input, k};
    use crate::sequence_data::{Preproc, SeqData};

    fn eval(d: &SeqData) -> Hota {
        Hota::evaluate(d, &pairs::gather(d)).unwrap()
    }

    const B: [f64; 4] = [0.0, 0.0, 10.0, 10.0];

    pub(crate) fn seq_a() -> SeqData {
        let gt = (0..3).map(|t| g(t, 1, B)).collect();
        let trk = vec![k(0, 1, B), k(1, 1, B), k(2, 2, B)];
        SeqData::build(&input(3, gt, trk), Preproc::None).unwrap()
    }

    pub(crate) fn seq_b() -> SeqData {
        let gt = vec![g(0, 1, B), g(1, 1, B)];
        let trk = vec![
            k(0, 7, [0.0, 0.0, 10.0, 5.0]),
            k(1, 7, B),
            k(1, 8, [100.0, 100.0, 10.0, 10.0]),
        ];
        SeqData::build(&input(2, gt, trk), Preproc::None).unwrap()
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-9, "{a} != {b}");
    }

    #[test]
    fn alpha_grid_matches_numpy() {
        let a = alphas();
        assert_eq!(a[9], 0.5);
        close(a[0], 0.05);
        close(a[18], 0.95);
    }

    #[test]
    fn seq_a_hand_values() {
        let h = eval(&seq_a());
        close(mean(&h.hota()), (5.0f64 / 9.0).sqrt());
        close(mean(&h.ass_a), 5.0 / 9.0);
        close(mean(&h.ass_re), 5.0 / 9.0);
        close(mean(&h.ass_pr), 1.0);
        close(mean(&h.det_a()), 1.0);
        close(mean(&h.loc_a), 1.0);
    }

    #[test]
    fn seq_b_hand_values() {
        let h = eval(&seq_b());
        close(mean(&h.hota()), 0.5664758958);
        close(h.hota()[0], 0.8164965809);
        close(h.det_a()[9], 2.0 / 3.0);
        close(h.det_a()[10], 0.25);
        close(h.ass_a[10], 1.0 / 3.0);
    }

    #[test]
    fn combined_sums_counts_not_scores() {
        let (a, b) = (eval(&seq_a()), eval(&seq_b()));
        let c = Hota::combine(&[&a, &b]);
        close(mean(&c.hota()), 0.6646348397);
        close(mean(&c.det_a()), 0.7092731830);
        close(mean(&c.ass_a), 0.6228070175);
    }

    #[test]
    fn empty_sides() {
        let no_trk = SeqData::build(
            &input(2, vec![g(0, 1, B), g(1, 2, B)], vec![]),
            Preproc::None,
        )
        .unwrap();
        let h = eval(&no_trk);
        assert_eq!((mean(&h.hota()), mean(&h.loc_a), h.fn_[0]), (0.0, 1.0, 2.0));
        let no_gt = SeqData::build(&input(2, vec![], vec![k(1, 1, B)]), Preproc::None).unwrap();
        let h = eval(&no_gt);
        assert_eq!((mean(&h.hota()), mean(&h.loc_a), h.fp[5]), (0.0, 1.0, 1.0));
    }
}
