//! DETR set-prediction losses on Burn tensors: sigmoid focal loss for classes, L1 and GIoU for the
//! boxes of matched pairs, normalised by the number of targets.

use crate::box_ops::giou_tensor;
use crate::{Result, TrainError};
use burn::tensor::activation::{log_sigmoid, sigmoid};
use burn::tensor::{ElementConversion, Int, Tensor, TensorData, backend::Backend};
use serde::{Deserialize, Serialize};
use std::ops::Add;

/// Sigmoid focal loss (Lin et al., ICCV 2017) summed over all elements.
/// `logits` and `targets` are `[N, C]`; targets are in `[0, 1]`.
pub(crate) fn sigmoid_focal_loss<B: Backend>(
    logits: Tensor<B, 2>,
    targets: Tensor<B, 2>,
    alpha: f64,
    gamma: f64,
) -> Tensor<B, 1> {
    let p = sigmoid(logits.clone());
    let not_t = targets.ones_like() - targets.clone();
    // Cross-entropy through log-sigmoid stays finite for large |logit|.
    let ce =
        -(targets.clone() * log_sigmoid(logits.clone()) + not_t.clone() * log_sigmoid(-logits));
    let p_t = p.clone() * targets.clone() + (p.ones_like() - p) * not_t.clone();
    // Rounding can push 1 − p_t a hair below zero, where a fractional power is NaN.
    let modulator = (p_t.ones_like() - p_t).clamp_min(0.0).powf_scalar(gamma);
    let alpha_t = targets * alpha + not_t * (1.0 - alpha);
    (alpha_t * modulator * ce).sum()
}

/// Sum of absolute differences between `[M, 4]` predicted and target boxes.
pub(crate) fn l1_loss<B: Backend>(pred: Tensor<B, 2>, target: Tensor<B, 2>) -> Tensor<B, 1> {
    (pred - target).abs().sum()
}

/// Sum of `1 − GIoU` over `[M, 4]` `(cx, cy, w, h)` box pairs.
pub(crate) fn giou_loss<B: Backend>(pred: Tensor<B, 2>, target: Tensor<B, 2>) -> Tensor<B, 1> {
    let giou = giou_tensor(pred, target);
    (giou.ones_like() - giou).sum()
}

/// Loss weights and focal parameters. Defaults follow the reference implementation's weights
/// (class 1, L1 5, GIoU 2) with the focal α 0.25, γ 2 of Lin et al.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetrLossConfig {
    /// Weight of the focal class term.
    pub class_weight: f64,
    /// Weight of the L1 box term.
    pub bbox_weight: f64,
    /// Weight of the GIoU term.
    pub giou_weight: f64,
    /// Focal α.
    pub alpha: f64,
    /// Focal γ (the reference code uses 1.5).
    pub gamma: f64,
}

impl Default for DetrLossConfig {
    fn default() -> Self {
        DetrLossConfig {
            class_weight: 1.0,
            bbox_weight: 5.0,
            giou_weight: 2.0,
            alpha: 0.25,
            gamma: 2.0,
        }
    }
}

/// Supervision of one layer's predictions.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LayerTargets<'a> {
    /// Ground-truth `(cx, cy, w, h)` boxes of the frame.
    pub boxes: &'a [[f32; 4]],
    /// Class of each ground-truth box.
    pub labels: &'a [usize],
    /// `(query, gt)` pairs; queries not listed are background.
    pub matches: &'a [(usize, usize)],
    /// Normaliser: the number of targets (the frame's ground-truth count for one-to-one
    /// matching, `k·G` for one-to-many); zero counts as one.
    pub num_targets: usize,
}

/// The three unweighted, normalised loss terms of one or more layers, each of shape `[1]`.
#[derive(Debug, Clone)]
pub(crate) struct LossTerms<B: Backend> {
    /// Focal class loss (matched and background queries).
    pub class: Tensor<B, 1>,
    /// L1 box loss (matched queries only).
    pub bbox: Tensor<B, 1>,
    /// GIoU loss (matched queries only).
    pub giou: Tensor<B, 1>,
}

/// The loss terms as plain numbers, for logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LossValues {
    /// Focal class loss.
    pub class: f64,
    /// L1 box loss.
    pub bbox: f64,
    /// GIoU loss.
    pub giou: f64,
}

impl<B: Backend> LossTerms<B> {
    /// The weighted sum `class_weight·class + bbox_weight·bbox + giou_weight·giou`.
    pub(crate) fn total(&self, config: &DetrLossConfig) -> Tensor<B, 1> {
        self.class.clone() * config.class_weight
            + self.bbox.clone() * config.bbox_weight
            + self.giou.clone() * config.giou_weight
    }

    /// Sums the terms of several layers (DETR's auxiliary losses are summed, not averaged);
    /// `None` when there are no layers.
    pub(crate) fn sum_layers(
        layers: impl IntoIterator<Item = LossTerms<B>>,
    ) -> Option<LossTerms<B>> {
        layers.into_iter().reduce(Add::add)
    }

    /// Reads the terms back to the host.
    pub(crate) fn values(&self) -> LossValues {
        let read = |t: &Tensor<B, 1>| t.clone().into_scalar().elem::<f64>();
        LossValues {
            class: read(&self.class),
            bbox: read(&self.bbox),
            giou: read(&self.giou),
        }
    }
}

impl<B: Backend> Add for LossTerms<B> {
    type Output = LossTerms<B>;

    fn add(self, other: Self) -> Self {
        LossTerms {
            class: self.class + other.class,
            bbox: self.bbox + other.bbox,
            giou: self.giou + other.giou,
        }
    }
}

/// One layer's loss terms from `logits` `[Q, C]` and `boxes` `[Q, 4]`.
pub(crate) fn layer_loss<B: Backend>(
    config: &DetrLossConfig,
    logits: Tensor<B, 2>,
    boxes: Tensor<B, 2>,
    targets: LayerTargets<'_>,
) -> Result<LossTerms<B>> {
    let [queries, classes] = logits.dims();
    validate(queries, classes, boxes.dims(), targets)?;
    let device = logits.device();
    let norm = targets.num_targets.max(1) as f64;
    let one_hot = Tensor::<B, 2>::from_data(one_hot(queries, classes, targets), &device);
    let class = sigmoid_focal_loss(logits, one_hot, config.alpha, config.gamma) / norm;
    if targets.matches.is_empty() {
        let zero = Tensor::<B, 1>::zeros([1], &device);
        return Ok(LossTerms {
            class,
            bbox: zero.clone(),
            giou: zero,
        });
    }
    let (pred, gt) = matched_boxes(boxes, targets);
    Ok(LossTerms {
        class,
        bbox: l1_loss(pred.clone(), gt.clone()) / norm,
        giou: giou_loss(pred, gt) / norm,
    })
}

fn validate(
    queries: usize,
    classes: usize,
    box_dims: [usize; 2],
    t: LayerTargets<'_>,
) -> Result<()> {
    let invalid = |m: String| Err(TrainError::InvalidInput(m));
    if box_dims != [queries, 4] {
        return invalid(format!("boxes are {box_dims:?}, expected [{queries}, 4]"));
    }
    if t.boxes.len() != t.labels.len() {
        return invalid(format!(
            "{} boxes but {} labels",
            t.boxes.len(),
            t.labels.len()
        ));
    }
    if let Some(l) = t.labels.iter().find(|&&l| l >= classes) {
        return invalid(format!("label {l} out of range for {classes} classes"));
    }
    match t
        .matches
        .iter()
        .find(|&&(q, g)| q >= queries || g >= t.boxes.len())
    {
        Some(p) => invalid(format!(
            "pair {p:?} out of range ({queries} queries, {} targets)",
            t.boxes.len()
        )),
        None => Ok(()),
    }
}

/// `[Q, C]` targets: one at the matched class of matched queries, zero elsewhere.
fn one_hot(queries: usize, classes: usize, t: LayerTargets<'_>) -> TensorData {
    let mut values = vec![0.0f32; queries * classes];
    for &(q, g) in t.matches {
        values[q * classes + t.labels[g]] = 1.0;
    }
    TensorData::new(values, [queries, classes])
}

/// The predicted boxes of matched queries and their ground truth, both `[M, 4]`.
fn matched_boxes<B: Backend>(
    boxes: Tensor<B, 2>,
    t: LayerTargets<'_>,
) -> (Tensor<B, 2>, Tensor<B, 2>) {
    let device = boxes.device();
    let query_ids: Vec<i64> = t.matches.iter().map(|&(q, _)| q as i64).collect();
    let gt: Vec<f32> = t.matches.iter().flat_map(|&(_, g)| t.boxes[g]).collect();
    let ids =
        Tensor::<B, 1, Int>::from_data(TensorData::new(query_ids, [t.matches.len()]), &device);
    let gt = Tensor::<B, 2>::from_data(TensorData::new(gt, [t.matches.len(), 4]), &device);
    (boxes.select(0, ids), gt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};

    type B = NdArray<f32>;

    fn sigmoid64(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    fn scalar(t: Tensor<impl Backend, 1>) -> f64 {
        t.into_scalar().elem::<f64>()
    }

    #[test]
    fn focal_loss_by_hand() {
        let device = Default::default();
        let logits = Tensor::<B, 2>::from_data([[0.0, 2.0]], &device);
        let targets = Tensor::<B, 2>::from_data([[1.0, 0.0]], &device);
        // x = 0, t = 1: p_t = 0.5, CE = ln 2, weight α(1 − p_t)² = 0.25·0.25.
        let first = 0.25 * 0.25 * std::f64::consts::LN_2;
        // x = 2, t = 0: p = σ(2), p_t = 1 − p, CE = −ln(1 − p), weight (1 − α)·p².
        let p = sigmoid64(2.0);
        let second = 0.75 * p * p * -(1.0 - p).ln();
        let got = scalar(sigmoid_focal_loss(logits, targets, 0.25, 2.0));
        assert!(
            (got - (first + second)).abs() < 1e-5,
            "{got} vs {}",
            first + second
        );
    }

    #[test]
    fn focal_loss_is_finite_for_saturated_logits() {
        let device = Default::default();
        let logits = Tensor::<B, 2>::from_data([[80.0, -80.0]], &device);
        let targets = Tensor::<B, 2>::from_data([[1.0, 1.0]], &device);
        let got = scalar(sigmoid_focal_loss(logits, targets, 0.25, 1.5));
        // The second element: p ≈ 0, CE ≈ 80, weight 0.25·1 → ≈ 20; the first is ≈ 0.
        assert!((got - 20.0).abs() < 1e-3, "{got}");
    }

    #[test]
    fn l1_and_giou_loss_by_hand() {
        let device = Default::default();
        let pred = Tensor::<B, 2>::from_data([[1.0, 1.0, 2.0, 2.0]], &device);
        let target = Tensor::<B, 2>::from_data([[2.0, 2.0, 2.0, 2.0]], &device);
        // |1−2| + |1−2| + 0 + 0 = 2.
        assert!((scalar(l1_loss(pred.clone(), target.clone())) - 2.0).abs() < 1e-6);
        // GIoU = 1/7 − 2/9 (see box_ops), loss = 1 − GIoU.
        let expected = 1.0 - (1.0 / 7.0 - 2.0 / 9.0);
        assert!((scalar(giou_loss(pred, target)) - expected).abs() < 1e-5);
    }

    #[test]
    fn layer_loss_by_hand() {
        let device = Default::default();
        // Two queries, one class; query 1 matches the single ground truth exactly.
        let logits = Tensor::<B, 2>::from_data([[0.0], [0.0]], &device);
        let boxes =
            Tensor::<B, 2>::from_data([[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.2, 0.2]], &device);
        let gt = [[0.5, 0.5, 0.2, 0.2]];
        let targets = LayerTargets {
            boxes: &gt,
            labels: &[0],
            matches: &[(1, 0)],
            num_targets: 1,
        };
        let terms = layer_loss(&DetrLossConfig::default(), logits, boxes, targets).unwrap();
        let v = terms.values();
        // Matched query (t = 1, p = 0.5): 0.25·0.25·ln2; background (t = 0, p = 0.5): 0.75·0.25·ln2.
        let class = (0.0625 + 0.1875) * std::f64::consts::LN_2;
        assert!((v.class - class).abs() < 1e-5);
        assert!(v.bbox.abs() < 1e-6);
        assert!(v.giou.abs() < 1e-5);
        // total = 1·class + 5·0 + 2·0.
        let total = scalar(terms.total(&DetrLossConfig::default()));
        assert!((total - class).abs() < 1e-5);
    }

    #[test]
    fn normalised_by_number_of_targets() {
        let device = Default::default();
        let logits = Tensor::<B, 2>::from_data([[0.0], [0.0]], &device);
        let boxes =
            Tensor::<B, 2>::from_data([[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.2, 0.2]], &device);
        let gt = [[0.3, 0.2, 0.1, 0.1], [0.5, 0.5, 0.2, 0.2]];
        let run = |n| {
            let t = LayerTargets {
                boxes: &gt,
                labels: &[0, 0],
                matches: &[(0, 0), (1, 1)],
                num_targets: n,
            };
            layer_loss(&DetrLossConfig::default(), logits.clone(), boxes.clone(), t)
                .unwrap()
                .values()
        };
        let (one, two) = (run(1), run(2));
        // L1: |0.2 − 0.3| = 0.1 summed, then divided by the normaliser.
        assert!((one.bbox - 0.1).abs() < 1e-6);
        assert!((two.bbox - 0.05).abs() < 1e-6);
        assert!((one.class - 2.0 * two.class).abs() < 1e-6);
    }

    #[test]
    fn background_only_frame() {
        let device = Default::default();
        let logits = Tensor::<B, 2>::from_data([[0.0, 0.0]], &device);
        let boxes = Tensor::<B, 2>::from_data([[0.5, 0.5, 0.2, 0.2]], &device);
        let targets = LayerTargets {
            boxes: &[],
            labels: &[],
            matches: &[],
            num_targets: 0,
        };
        let v = layer_loss(&DetrLossConfig::default(), logits, boxes, targets)
            .unwrap()
            .values();
        // Both classes background at p = 0.5: 2 · 0.75·0.25·ln2, normaliser max(0, 1) = 1.
        assert!((v.class - 2.0 * 0.1875 * std::f64::consts::LN_2).abs() < 1e-5);
        assert_eq!((v.bbox, v.giou), (0.0, 0.0));
    }

    #[test]
    fn invalid_targets_are_errors() {
        let device = Default::default();
        let logits = Tensor::<B, 2>::from_data([[0.0]], &device);
        let boxes = Tensor::<B, 2>::from_data([[0.5, 0.5, 0.2, 0.2]], &device);
        let gt = [[0.5, 0.5, 0.2, 0.2]];
        let cfg = DetrLossConfig::default();
        let bad_pair = LayerTargets {
            boxes: &gt,
            labels: &[0],
            matches: &[(3, 0)],
            num_targets: 1,
        };
        assert!(layer_loss(&cfg, logits.clone(), boxes.clone(), bad_pair).is_err());
        let bad_label = LayerTargets {
            boxes: &gt,
            labels: &[2],
            matches: &[(0, 0)],
            num_targets: 1,
        };
        assert!(layer_loss(&cfg, logits, boxes, bad_label).is_err());
    }

    #[test]
    fn layers_sum_and_gradients_flow() {
        type A = Autodiff<B>;
        let device = Default::default();
        let logits = Tensor::<A, 2>::from_data([[0.3], [-0.2]], &device).require_grad();
        let boxes =
            Tensor::<A, 2>::from_data([[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.2, 0.2]], &device)
                .require_grad();
        let gt = [[0.45, 0.5, 0.25, 0.2]];
        let targets = LayerTargets {
            boxes: &gt,
            labels: &[0],
            matches: &[(1, 0)],
            num_targets: 1,
        };
        let cfg = DetrLossConfig::default();
        let layer = layer_loss(&cfg, logits.clone(), boxes.clone(), targets).unwrap();
        let single = layer.values();
        let summed = LossTerms::sum_layers([layer.clone(), layer]).unwrap();
        assert!((summed.values().bbox - 2.0 * single.bbox).abs() < 1e-6);
        assert!(LossTerms::<A>::sum_layers([]).is_none());
        let grads = summed.total(&cfg).backward();
        let gb = boxes
            .grad(&grads)
            .unwrap()
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        let gl = logits
            .grad(&grads)
            .unwrap()
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        // The unmatched query's box gets no gradient; the matched one does; both logits do.
        assert!(gb[..4].iter().all(|g| *g == 0.0));
        assert!(gb[4..].iter().any(|g| g.abs() > 1e-3));
        assert!(gl.iter().all(|g| g.abs() > 1e-4 && g.is_finite()));
    }
}
