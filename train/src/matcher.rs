//! Hungarian matching of predictions to ground truth (DETR, Carion et al., ECCV 2020), with the
//! focal class cost of Deformable DETR, solved as a rectangular linear sum assignment.

use crate::box_ops::{PairMatrix, pairwise_giou};
use crate::{Result, TrainError};
use serde::{Deserialize, Serialize};

/// Cost given to a pair whose cost is NaN or infinite, so the solver stays well defined and such
/// pairs are chosen last.
pub(crate) const NON_FINITE_COST: f64 = 1e6;

/// Weights and focal parameters of the matching cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HungarianMatcherConfig {
    /// Weight of the focal class cost.
    pub cost_class: f64,
    /// Weight of the L1 distance between `(cx, cy, w, h)` boxes.
    pub cost_bbox: f64,
    /// Weight of `1 − GIoU`.
    pub cost_giou: f64,
    /// Focal α.
    pub alpha: f64,
    /// Focal γ.
    pub gamma: f64,
}

impl Default for HungarianMatcherConfig {
    /// The reference implementation's values: 2 / 5 / 2, α 0.25, γ 2.
    fn default() -> Self {
        HungarianMatcherConfig {
            cost_class: 2.0,
            cost_bbox: 5.0,
            cost_giou: 2.0,
            alpha: 0.25,
            gamma: 2.0,
        }
    }
}

/// One frame's predictions: `logits` is `Q × C` row-major, `boxes` has `Q` entries.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Predictions<'a> {
    /// Class logits, `Q × C` row-major.
    pub logits: &'a [f32],
    /// Predicted `(cx, cy, w, h)` boxes, one per query.
    pub boxes: &'a [[f32; 4]],
}

/// One frame's ground truth: `boxes[i]` has class `labels[i]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GroundTruth<'a> {
    /// Ground-truth `(cx, cy, w, h)` boxes.
    pub boxes: &'a [[f32; 4]],
    /// Class index of each box.
    pub labels: &'a [usize],
}

impl HungarianMatcherConfig {
    /// The `Q × G` matching cost: weighted focal class cost, L1 and `1 − GIoU`; non-finite
    /// entries become [`NON_FINITE_COST`].
    pub(crate) fn cost_matrix(
        &self,
        pred: Predictions<'_>,
        gt: GroundTruth<'_>,
    ) -> Result<PairMatrix> {
        let classes = validate(pred, gt)?;
        let giou = pairwise_giou(pred.boxes, gt.boxes);
        let mut cost = giou.clone();
        for (q, pbox) in pred.boxes.iter().enumerate() {
            for (g, gbox) in gt.boxes.iter().enumerate() {
                let logit = f64::from(pred.logits[q * classes + gt.labels[g]]);
                let c = self.cost_class * self.focal_cost(logit)
                    + self.cost_bbox * l1(pbox, gbox)
                    + self.cost_giou * (1.0 - giou.get(q, g));
                cost.values[q * gt.boxes.len() + g] =
                    if c.is_finite() { c } else { NON_FINITE_COST };
            }
        }
        Ok(cost)
    }

    /// Focal class cost of predicting the ground-truth class with this logit: the positive
    /// focal term minus the negative one (Deformable DETR; reference §8.1).
    fn focal_cost(&self, logit: f64) -> f64 {
        let p = 1.0 / (1.0 + (-logit).exp());
        let pos = self.alpha * (1.0 - p).powf(self.gamma) * -(p + 1e-8).ln();
        let neg = (1.0 - self.alpha) * p.powf(self.gamma) * -(1.0 - p + 1e-8).ln();
        pos - neg
    }

    /// One-to-one matching: returns `(query, gt)` pairs sorted by query. Every ground truth is
    /// matched when `Q ≥ G`, every query when `Q < G`; no ground truth gives no pairs.
    #[cfg(test)]
    pub(crate) fn match_one_to_one(
        &self,
        pred: Predictions<'_>,
        gt: GroundTruth<'_>,
    ) -> Result<Vec<(usize, usize)>> {
        self.match_one_to_many(pred, gt, 1)
    }

    /// One-to-many matching (H-DETR, Jia et al., CVPR 2023): each ground truth is repeated `k`
    /// times in the assignment, so it gets up to `k` distinct queries. Returns `(query, gt)` pairs
    /// sorted by query; a query is never matched twice.
    pub(crate) fn match_one_to_many(
        &self,
        pred: Predictions<'_>,
        gt: GroundTruth<'_>,
        k: usize,
    ) -> Result<Vec<(usize, usize)>> {
        if k == 0 {
            return Err(TrainError::InvalidInput(
                "one-to-many matching needs k ≥ 1".to_string(),
            ));
        }
        let cost = self.cost_matrix(pred, gt)?;
        assign(&repeat_columns(&cost, k), k)
    }
}

/// Checks shapes and labels; returns the number of classes `C`.
fn validate(pred: Predictions<'_>, gt: GroundTruth<'_>) -> Result<usize> {
    let queries = pred.boxes.len();
    if gt.boxes.len() != gt.labels.len() {
        return Err(TrainError::InvalidInput(format!(
            "{} ground-truth boxes but {} labels",
            gt.boxes.len(),
            gt.labels.len()
        )));
    }
    if queries == 0 {
        return Ok(0);
    }
    if pred.logits.is_empty() || !pred.logits.len().is_multiple_of(queries) {
        return Err(TrainError::InvalidInput(format!(
            "{} logits do not form {queries} rows of classes",
            pred.logits.len()
        )));
    }
    let classes = pred.logits.len() / queries;
    match gt.labels.iter().find(|&&l| l >= classes) {
        Some(l) => Err(TrainError::InvalidInput(format!(
            "label {l} out of range for {classes} classes"
        ))),
        None => Ok(classes),
    }
}

fn l1(a: &[f32; 4], b: &[f32; 4]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum()
}

/// Repeats every column `k` times: column `g·k + r` is copy `r` of ground truth `g`.
fn repeat_columns(cost: &PairMatrix, k: usize) -> PairMatrix {
    let values = cost
        .values
        .chunks(cost.cols.max(1))
        .flat_map(|row| row.iter().flat_map(|&c| std::iter::repeat_n(c, k)))
        .collect();
    PairMatrix {
        rows: cost.rows,
        cols: cost.cols * k,
        values,
    }
}

/// Solves the rectangular assignment and maps repeated columns back to ground-truth indices.
fn assign(cost: &PairMatrix, k: usize) -> Result<Vec<(usize, usize)>> {
    if cost.rows == 0 || cost.cols == 0 {
        return Ok(Vec::new());
    }
    let (rows, cols) = lsap::solve(cost.rows, cost.cols, &cost.values, false)
        .map_err(|e| TrainError::Assignment(format!("{e:?}")))?;
    let mut pairs: Vec<(usize, usize)> = rows
        .into_iter()
        .zip(cols)
        .map(|(q, c)| (q, c / k))
        .collect();
    pairs.sort_unstable();
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The cheapest total cost over all assignments in which each query takes at most one
    /// ground truth, each ground truth at most `k` queries, and `min(Q, k·G)` pairs are made.
    fn brute_force(cost: &PairMatrix, k: usize) -> f64 {
        fn go(cost: &PairMatrix, q: usize, left: &mut [usize], need: usize, made: usize) -> f64 {
            if q == cost.rows {
                return if made == need { 0.0 } else { f64::INFINITY };
            }
            let mut best = go(cost, q + 1, left, need, made);
            for g in 0..cost.cols {
                if left[g] > 0 {
                    left[g] -= 1;
                    best = best.min(cost.get(q, g) + go(cost, q + 1, left, need, made + 1));
                    left[g] += 1;
                }
            }
            best
        }
        let need = cost.rows.min(cost.cols * k);
        go(cost, 0, &mut vec![k; cost.cols], need, 0)
    }

    fn total(cost: &PairMatrix, pairs: &[(usize, usize)]) -> f64 {
        pairs.iter().map(|&(q, g)| cost.get(q, g)).sum()
    }

    fn check_structure(pairs: &[(usize, usize)], q: usize, g: usize, k: usize) {
        assert_eq!(pairs.len(), q.min(g * k));
        let mut queries: Vec<usize> = pairs.iter().map(|p| p.0).collect();
        queries.dedup();
        assert_eq!(
            queries.len(),
            pairs.len(),
            "a query matched twice: {pairs:?}"
        );
        for gi in 0..g {
            assert!(pairs.iter().filter(|p| p.1 == gi).count() <= k);
        }
        assert!(pairs.iter().all(|&(qi, gi)| qi < q && gi < g));
    }

    /// A random frame: predictions of `Q ≤ 6` queries over `C ≤ 3` classes, `G ≤ 4` targets.
    #[derive(Debug, Clone)]
    struct Frame {
        logits: Vec<f32>,
        boxes: Vec<[f32; 4]>,
        gt_boxes: Vec<[f32; 4]>,
        labels: Vec<usize>,
    }

    impl Frame {
        fn inputs(&self) -> (Predictions<'_>, GroundTruth<'_>) {
            let pred = Predictions {
                logits: &self.logits,
                boxes: &self.boxes,
            };
            (
                pred,
                GroundTruth {
                    boxes: &self.gt_boxes,
                    labels: &self.labels,
                },
            )
        }
    }

    fn frame() -> impl Strategy<Value = Frame> {
        (1usize..=6, 0usize..=4, 1usize..=3).prop_flat_map(|(q, g, c)| {
            let boxes = |n| {
                let one = (0.05f32..0.95, 0.05f32..0.95, 0.01f32..0.5, 0.01f32..0.5);
                prop::collection::vec(one.prop_map(|(a, b, w, h)| [a, b, w, h]), n)
            };
            let logits = prop::collection::vec(-4.0f32..4.0, q * c);
            (logits, boxes(q), boxes(g), prop::collection::vec(0..c, g)).prop_map(
                |(logits, boxes, gt_boxes, labels)| Frame {
                    logits,
                    boxes,
                    gt_boxes,
                    labels,
                },
            )
        })
    }

    /// Runs `matching` on `frame` and compares it with the brute-force optimum for `k`.
    fn check_optimal(
        frame: &Frame,
        k: usize,
        matching: impl Fn(Predictions, GroundTruth) -> Result<Vec<(usize, usize)>>,
    ) {
        let (pred, gt) = frame.inputs();
        let cost = HungarianMatcherConfig::default()
            .cost_matrix(pred, gt)
            .unwrap();
        let pairs = matching(pred, gt).unwrap();
        check_structure(&pairs, frame.boxes.len(), frame.gt_boxes.len(), k);
        let (got, best) = (total(&cost, &pairs), brute_force(&cost, k));
        assert!((got - best).abs() < 1e-9, "{got} vs brute force {best}");
    }

    proptest! {
        #[test]
        fn one_to_one_is_optimal(frame in frame()) {
            let m = HungarianMatcherConfig::default();
            check_optimal(&frame, 1, |p, g| m.match_one_to_one(p, g));
        }

        #[test]
        fn one_to_many_is_optimal(frame in frame(), k in 1usize..=3) {
            let m = HungarianMatcherConfig::default();
            check_optimal(&frame, k, |p, g| m.match_one_to_many(p, g, k));
        }
    }

    #[test]
    fn focal_cost_by_hand() {
        // logit 0 → p = 0.5: pos = 0.25·0.5²·ln 2 = 0.0625·ln2, neg = 0.75·0.5²·ln 2 = 0.1875·ln2,
        // cost = −0.125·ln 2 (1e-8 inside the logs is below the tolerance).
        let m = HungarianMatcherConfig::default();
        assert!((m.focal_cost(0.0) + 0.125 * std::f64::consts::LN_2).abs() < 1e-7);
        // A confident correct logit costs less than an unsure one.
        assert!(m.focal_cost(4.0) < m.focal_cost(0.0));
    }

    #[test]
    fn cost_matrix_by_hand() {
        // One query with logit 0 on its only class, box equal to the ground truth: class cost
        // −0.125·ln2 (weight 2), L1 0, 1 − GIoU ≈ 0 → total −0.25·ln 2.
        let m = HungarianMatcherConfig::default();
        let b = [[0.5, 0.5, 0.2, 0.2]];
        let cost = m
            .cost_matrix(
                Predictions {
                    logits: &[0.0],
                    boxes: &b,
                },
                GroundTruth {
                    boxes: &b,
                    labels: &[0],
                },
            )
            .unwrap();
        assert!((cost.get(0, 0) + 0.25 * std::f64::consts::LN_2).abs() < 1e-5);
    }

    #[test]
    fn picks_the_obvious_pairs() {
        let m = HungarianMatcherConfig::default();
        let boxes = [
            [0.1, 0.1, 0.1, 0.1],
            [0.5, 0.5, 0.1, 0.1],
            [0.9, 0.9, 0.1, 0.1],
        ];
        let gt_boxes = [[0.9, 0.9, 0.1, 0.1], [0.1, 0.1, 0.1, 0.1]];
        let pairs = m
            .match_one_to_one(
                Predictions {
                    logits: &[0.0; 3],
                    boxes: &boxes,
                },
                GroundTruth {
                    boxes: &gt_boxes,
                    labels: &[0, 0],
                },
            )
            .unwrap();
        assert_eq!(pairs, vec![(0, 1), (2, 0)]);
    }

    #[test]
    fn degenerate_inputs() {
        let m = HungarianMatcherConfig::default();
        let boxes = [[0.5, 0.5, 0.1, 0.1]];
        let pred = Predictions {
            logits: &[0.0],
            boxes: &boxes,
        };
        let none = GroundTruth {
            boxes: &[],
            labels: &[],
        };
        assert!(m.match_one_to_one(pred, none).unwrap().is_empty());
        let no_queries = Predictions {
            logits: &[],
            boxes: &[],
        };
        let one = GroundTruth {
            boxes: &boxes,
            labels: &[0],
        };
        assert!(m.match_one_to_one(no_queries, one).unwrap().is_empty());
        assert!(m.match_one_to_many(pred, one, 0).is_err());
        let bad_label = GroundTruth {
            boxes: &boxes,
            labels: &[1],
        };
        assert!(matches!(
            m.match_one_to_one(pred, bad_label),
            Err(TrainError::InvalidInput(_))
        ));
        let bad_logits = Predictions {
            logits: &[0.0, 1.0, 2.0],
            boxes: &[[0.5; 4], [0.5; 4]],
        };
        assert!(m.match_one_to_one(bad_logits, one).is_err());
        let mismatched = GroundTruth {
            boxes: &boxes,
            labels: &[],
        };
        assert!(m.match_one_to_one(pred, mismatched).is_err());
    }

    #[test]
    fn non_finite_predictions_get_the_large_cost_and_still_match() {
        let m = HungarianMatcherConfig::default();
        let boxes = [[f32::NAN, 0.5, 0.1, 0.1], [0.5, 0.5, 0.1, 0.1]];
        let gt_boxes = [[0.5, 0.5, 0.1, 0.1]];
        let pred = Predictions {
            logits: &[0.0, f32::NAN],
            boxes: &boxes,
        };
        let gt = GroundTruth {
            boxes: &gt_boxes,
            labels: &[0],
        };
        let cost = m.cost_matrix(pred, gt).unwrap();
        assert_eq!(cost.get(0, 0), NON_FINITE_COST);
        assert_eq!(cost.get(1, 0), NON_FINITE_COST);
        assert_eq!(m.match_one_to_one(pred, gt).unwrap().len(), 1);
    }
}
