//! Track-level OSPA(2) as the JRDB toolkit's `tracking_eval/.../metrics/ospa.py` computes it:
//! cutoff c = 1, order p = 1, base distance d = 1 − IoU.
//!
//! The distance of a ground-truth track g and a tracker track k is the mean over the frames
//! where at least one exists of `1 − IoU` (both present) or `c` (one present). With `co` the
//! frames where both exist and `ΣIoU` their IoU sum, that mean is
//! `1 − ΣIoU / (n_g + n_k − co)`, so pairs that never overlap are at distance 1 and only the
//! overlapping pairs need to be accumulated.

use crate::assign::max_weight_matching;
use crate::error::Result;
use crate::pairs::{self, PairMap};
use crate::sequence_data::SeqData;

/// OSPA(2) of one sequence; sequences are combined by the plain mean.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Ospa {
    /// OSPA(2) = (|m − n| + cost) / max(m, n), in `[0, 1]`, lower is better.
    pub ospa: f64,
    /// Cardinality part |m − n| / max(m, n).
    pub card: f64,
    /// Localisation part cost / max(m, n).
    pub loc: f64,
}

impl Ospa {
    /// Evaluates one sequence; `pairs` comes from [`pairs::gather`] on the same data. One side
    /// empty gives 1; both empty gives 0 (nothing to miss).
    pub(crate) fn evaluate(data: &SeqData, pairs: &PairMap) -> Result<Self> {
        let (m, n) = (data.num_gt_ids, data.num_trk_ids);
        if m == 0 && n == 0 {
            return Ok(Self::default());
        }
        let (gt_frames, trk_frames) = presence(data);
        // Similarity w = 1 − D of each overlapping pair; the assignment cost is min(m, n) − Σw.
        let edges: Vec<(u32, u32, f64)> = pairs
            .iter()
            .map(|(&key, p)| {
                let (g, k) = pairs::ids(key);
                let (a, b) = (&gt_frames[g as usize], &trk_frames[k as usize]);
                let union = (a.len() + b.len() - common(a, b)) as f64;
                (g, k, p.iou_sum / union)
            })
            .collect();
        let cost = m.min(n) as f64 - max_weight_matching(&edges)?;
        let big = m.max(n) as f64;
        let card = m.abs_diff(n) as f64 / big;
        Ok(Self {
            ospa: card + cost / big,
            card,
            loc: cost / big,
        })
    }

    /// The unweighted mean over sequences (JRDB's `_combine_average`).
    pub(crate) fn combine(all: &[&Ospa]) -> Self {
        let n = all.len().max(1) as f64;
        let sum = |f: fn(&Ospa) -> f64| all.iter().map(|o| f(o)).sum::<f64>() / n;
        Self {
            ospa: sum(|o| o.ospa),
            card: sum(|o| o.card),
            loc: sum(|o| o.loc),
        }
    }
}

/// The frames (in order) in which each ground-truth and each tracker id is present.
fn presence(data: &SeqData) -> (Vec<Vec<u32>>, Vec<Vec<u32>>) {
    let mut gt = vec![Vec::new(); data.num_gt_ids];
    let mut trk = vec![Vec::new(); data.num_trk_ids];
    for (t, fr) in data.frames().enumerate() {
        fr.gt.iter().for_each(|&g| gt[g as usize].push(t as u32));
        fr.trk.iter().for_each(|&k| trk[k as usize].push(t as u32));
    }
    (gt, trk)
}

/// Number of common elements of two increasing lists.
fn common(a: &[u32], b: &[u32]) -> usize {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                i += 1;
                j += 1;
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence_data::tests::{g, input, k, random_seq};
    use crate::sequence_data::{GtBox, Preproc, TrkBox};
    use proptest::prelude::*;

    /// The JRDB toolkit's formulation: dense per-frame distance and count updates, then a
    /// rectangular assignment on D.
    fn jrdb_dense(d: &SeqData) -> f64 {
        let (m, n) = (d.num_gt_ids, d.num_trk_ids);
        let (mut dsum, mut cnt) = (vec![0.0; m * n], vec![0.0; m * n]);
        for fr in d.frames() {
            let mut dist = vec![0.0; m * n];
            let mut c = vec![0.0; m * n];
            for &gi in fr.gt {
                for k in 0..n {
                    dist[gi as usize * n + k] = 1.0;
                    c[gi as usize * n + k] += 1.0;
                }
            }
            for &kj in fr.trk {
                for g in 0..m {
                    dist[g * n + kj as usize] = 1.0;
                    c[g * n + kj as usize] += 1.0;
                }
            }
            for (i, &gi) in fr.gt.iter().enumerate() {
                for (j, &kj) in fr.trk.iter().enumerate() {
                    dist[gi as usize * n + kj as usize] = 1.0 - fr.s(i, j);
                    c[gi as usize * n + kj as usize] -= 1.0;
                }
            }
            dsum.iter_mut().zip(&dist).for_each(|(a, b)| *a += b);
            cnt.iter_mut().zip(&c).for_each(|(a, b)| *a += b);
        }
        let dm: Vec<f64> = dsum
            .iter()
            .zip(&cnt)
            .map(|(s, c)| s / if *c == 0.0 { 1.0 } else { *c })
            .collect();
        let (r, c) = lsap::solve(m, n, &dm, false).unwrap();
        let cost: f64 = r.iter().zip(&c).map(|(&i, &j)| dm[i * n + j]).sum();
        (m.abs_diff(n) as f64 + cost) / m.max(n) as f64
    }

    proptest! {
        #[test]
        fn sparse_form_equals_jrdb_dense_form(d in random_seq()) {
            let got = Ospa::evaluate(&d, &pairs::gather(&d)).unwrap();
            prop_assert!((0.0..=1.0).contains(&got.ospa));
            if d.num_gt_ids > 0 && d.num_trk_ids > 0 {
                let want = jrdb_dense(&d);
                prop_assert!((got.ospa - want).abs() < 1e-12, "{} != {}", got.ospa, want);
            }
        }
    }

    const B: [f64; 4] = [0.0, 0.0, 10.0, 10.0];

    fn eval(n: u32, gt: Vec<GtBox>, trk: Vec<TrkBox>) -> Ospa {
        let d = SeqData::build(&input(n, gt, trk), Preproc::None).unwrap();
        Ospa::evaluate(&d, &pairs::gather(&d)).unwrap()
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-9, "{a} != {b}");
    }

    #[test]
    fn seq_a_and_b() {
        // SEQA: gt 1 in frames 1–3; trk 1 exact in 1–2, trk 2 exact in 3.
        // D(1,1) = (0 + 0 + 1)/3, D(1,2) = (1 + 1 + 0)/3: cost 1/3, OSPA = (1 + 1/3)/2.
        let a = eval(
            3,
            (0..3).map(|t| g(t, 1, B)).collect(),
            vec![k(0, 1, B), k(1, 1, B), k(2, 2, B)],
        );
        close(a.ospa, 2.0 / 3.0);
        close(a.card, 0.5);
        close(a.loc, 1.0 / 6.0);
        // SEQB: D(1,7) = (0.5 + 0)/2 = 0.25, trk 8 unmatched: OSPA = (1 + 0.25)/2.
        let trk = vec![
            k(0, 7, [0.0, 0.0, 10.0, 5.0]),
            k(1, 7, B),
            k(1, 8, [100.0, 100.0, 10.0, 10.0]),
        ];
        let b = eval(2, vec![g(0, 1, B), g(1, 1, B)], trk);
        close(b.ospa, 0.625);
        close(Ospa::combine(&[&a, &b]).ospa, 0.6458333333);
    }

    #[test]
    fn frames_of_only_one_track_count_as_cutoff() {
        // gt in frames 1–4, trk in frames 3–6 with IoU 0.5 on the two common frames:
        // D = (1 + 1 + 0.5 + 0.5 + 1 + 1)/6 = 5/6, one track each side.
        let half = [0.0, 0.0, 10.0, 5.0];
        let o = eval(
            6,
            (0..4).map(|t| g(t, 1, B)).collect(),
            (2..6).map(|t| k(t, 1, half)).collect(),
        );
        close(o.ospa, 5.0 / 6.0);
        close(o.card, 0.0);
    }

    #[test]
    fn empty_sides() {
        assert_eq!(eval(1, vec![g(0, 1, B)], vec![]).ospa, 1.0);
        assert_eq!(eval(1, vec![], vec![k(0, 1, B)]).ospa, 1.0);
        assert_eq!(eval(1, vec![], vec![]).ospa, 0.0);
    }
}
