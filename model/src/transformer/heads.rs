//! The decoder's prediction heads: after every layer, a class head (one logit per class) and a
//! box head that refines the layer's reference box (iterative box refinement, Deformable DETR,
//! Zhu et al. 2021, Sec. 4.1 and App. A.4).
//!
//! The heads stay fields of [`DeformableDecoder`](super::DeformableDecoder) (`class_heads`,
//! `box_heads`, one of each per layer) rather than one module of their own: a record's keys are
//! the field names, so grouping them would rename their tensors in every saved network. This
//! file builds them and applies them.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use crate::boxes::inverse_sigmoid;
use crate::mlp::{Mlp, MlpConfig, prior_linear};

/// Prior probability of the class heads' initial bias (focal-loss initialisation, Lin et al.
/// 2017): `b = −ln((1 − π)/π)`.
const CLASS_PRIOR: f64 = 0.01;

/// Clamp of the inverse sigmoid of the reference boxes, keeping `logit(0)` and `logit(1)` finite.
const LOGIT_EPS: f64 = 1e-5;

/// The predictions of one decoder layer.
#[derive(Debug, Clone)]
pub struct LayerPrediction<B: Backend> {
    /// Class logits, `[B, Q, C]`.
    pub logits: Tensor<B, 3>,
    /// Refined boxes, normalised `(cx, cy, w, h)` in (0, 1), `[B, Q, 4]`.
    pub boxes: Tensor<B, 3>,
}

/// One class head per layer, `d → num_classes`, with biases at the 1 % prior.
pub(super) fn init_class_heads<B: Backend>(
    layers: usize,
    d: usize,
    num_classes: usize,
    device: &B::Device,
) -> Vec<Linear<B>> {
    (0..layers)
        .map(|_| prior_linear(d, num_classes, CLASS_PRIOR, device))
        .collect()
}

/// One box head per layer, the MLP d-d-d-4 whose last layer is zero, so that each layer starts
/// by keeping its reference box.
pub(super) fn init_box_heads<B: Backend>(
    layers: usize,
    d: usize,
    device: &B::Device,
) -> Vec<Mlp<B>> {
    let box_head = MlpConfig::new(d, d, 4).with_layers(3).with_zero_last(true);
    (0..layers).map(|_| box_head.init(device)).collect()
}

/// The class logits of a layer's output `x`, and its boxes refined from `reference` as
/// `box = σ(Δ + logit(reference))`.
///
/// # Shapes
/// - `x`: `[B, Q, d]`; `reference`: `[B, Q, 4]`, normalised `(cx, cy, w, h)` in (0, 1)
/// - returns logits `[B, Q, C]` and boxes `[B, Q, 4]`
pub(super) fn predict<B: Backend>(
    class_head: &Linear<B>,
    box_head: &Mlp<B>,
    x: Tensor<B, 3>,
    reference: Tensor<B, 3>,
) -> LayerPrediction<B> {
    let boxes = sigmoid(box_head.forward(x.clone()) + inverse_sigmoid(reference, LOGIT_EPS));
    let logits = class_head.forward(x);
    LayerPrediction { logits, boxes }
}
