//! Learnable instances from the encoder (two-stage query selection, as Deformable-DETR's
//! two-stage variant and RT-DETR): every encoder token proposes a box relative to its own anchor
//! and gets a class score; the top-k tokens become the learnable instances' content and anchors.
//! The proposals of *all* tokens are returned too, so training can supervise them densely — the
//! one-to-many signal that lets the detector converge in a CPU budget.

use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use crate::boxes::inverse_sigmoid;
use crate::mlp::{Mlp, MlpConfig, prior_linear};

/// Configuration of [`QuerySelection`].
#[derive(Config, Debug)]
pub(crate) struct QuerySelectionConfig {
    /// Embedding dimension.
    pub d_model: usize,
    /// Learnable instances selected per frame (N_q).
    pub num_queries: usize,
    /// Number of object classes.
    #[config(default = 1)]
    pub num_classes: usize,
    /// Anchor size of a token in cells of its level, `[width, height]`: (2, 4) cells is a
    /// standing person's aspect at every stride.
    #[config(default = "[2.0, 4.0]")]
    pub anchor_cells: [f64; 2],
}

impl QuerySelectionConfig {
    /// Builds the proposal heads.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> QuerySelection<B> {
        let d = self.d_model;
        QuerySelection {
            output: LinearConfig::new(d, d).init(device),
            norm: LayerNormConfig::new(d).init(device),
            class_head: prior_linear(d, self.num_classes, 0.01, device),
            box_head: MlpConfig::new(d, d, 4).with_zero_last(true).init(device),
            num_queries: self.num_queries,
            anchor_cells: self.anchor_cells,
        }
    }
}

/// Scores and boxes every encoder token and selects the best as learnable instances.
#[derive(Module, Debug)]
pub struct QuerySelection<B: Backend> {
    output: Linear<B>,
    norm: LayerNorm<B>,
    class_head: Linear<B>,
    box_head: Mlp<B>,
    num_queries: usize,
    anchor_cells: [f64; 2],
}

/// Dense per-token predictions of the encoder.
#[derive(Debug, Clone)]
pub struct Proposals<B: Backend> {
    /// Class logits, `[B, S, C]`.
    pub logits: Tensor<B, 3>,
    /// Boxes, normalised cxcywh, `[B, S, 4]`.
    pub boxes: Tensor<B, 3>,
}

/// The selected learnable instances and the dense proposals they came from.
#[derive(Debug, Clone)]
pub struct Selection<B: Backend> {
    /// Content of the selected tokens, `[B, K, d]` (detached, as in RT-DETR).
    pub content: Tensor<B, 3>,
    /// Their proposed boxes as anchors, `[B, K, 4]` (detached).
    pub anchors: Tensor<B, 3>,
    /// Selected token indices, `[B, K]`.
    pub indices: Tensor<B, 2, Int>,
    /// Predictions of every token.
    pub proposals: Proposals<B>,
}

impl<B: Backend> QuerySelection<B> {
    /// Proposes a box per token and selects the `min(N_q, S)` best-scored tokens.
    ///
    /// # Shapes
    /// - `tokens`: `[B, S, d]`, flattened level by level (row-major) in the order of `levels`,
    ///   each `(h, w)`, with `S = Σ h·w`
    pub fn forward(&self, tokens: Tensor<B, 3>, levels: &[(usize, usize)]) -> Selection<B> {
        let [batch, s, d] = tokens.dims();
        let memory = self.norm.forward(self.output.forward(tokens));
        let logits = self.class_head.forward(memory.clone());
        let anchors = self.token_anchors(levels, &memory.device());
        let boxes = sigmoid(
            self.box_head.forward(memory.clone()) + inverse_sigmoid(anchors, 1e-5).unsqueeze(),
        );
        let k = self.num_queries.min(s);
        let score = logits.clone().max_dim(2).reshape([batch, s]);
        let (_, indices) = score.topk_with_indices(k, 1);
        let pick = |t: Tensor<B, 3>, width: usize| {
            t.gather(
                1,
                indices.clone().unsqueeze_dim::<3>(2).repeat_dim(2, width),
            )
        };
        Selection {
            content: pick(memory, d).detach(),
            anchors: pick(boxes.clone(), 4).detach(),
            indices,
            proposals: Proposals { logits, boxes },
        }
    }

    /// Anchor of every token: its cell centre and a size of `anchor_cells` cells (capped below
    /// the image size), `[S, 4]`.
    fn token_anchors(&self, levels: &[(usize, usize)], device: &B::Device) -> Tensor<B, 2> {
        let mut values = Vec::new();
        for &(h, w) in levels {
            let bw = (self.anchor_cells[0] / w as f64).min(0.95) as f32;
            let bh = (self.anchor_cells[1] / h as f64).min(0.95) as f32;
            for y in 0..h {
                for x in 0..w {
                    let cx = (x as f32 + 0.5) / w as f32;
                    let cy = (y as f32 + 0.5) / h as f32;
                    values.extend_from_slice(&[cx, cy, bw, bh]);
                }
            }
        }
        let s = values.len() / 4;
        Tensor::from_data(TensorData::new(values, [s, 4]), device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    #[test]
    fn selects_the_best_tokens_and_starts_at_their_anchors() {
        let device = Default::default();
        let selection = QuerySelectionConfig::new(8, 5).init::<NdArray>(&device);
        let levels = [(2, 4), (1, 2)];
        let tokens =
            Tensor::<NdArray, 3>::random([2, 10, 8], burn::tensor::Distribution::Default, &device);
        let out = selection.forward(tokens, &levels);
        assert_eq!(out.content.dims(), [2, 5, 8]);
        assert_eq!(out.anchors.dims(), [2, 5, 4]);
        assert_eq!(out.proposals.logits.dims(), [2, 10, 1]);
        // The box head starts at zero, so proposals are the token anchors.
        let expected = selection.token_anchors(&levels, &device);
        out.proposals
            .boxes
            .slice(0..1)
            .squeeze::<2>()
            .into_data()
            .assert_approx_eq::<f32>(&expected.clone().into_data(), Default::default());
        let first = expected.slice(0..1).into_data().to_vec::<f32>().unwrap();
        assert_eq!(first, vec![0.125, 0.25, 0.5, 0.95]);
        // The selected tokens are the top-scored ones.
        let scores = out
            .proposals
            .logits
            .slice(0..1)
            .reshape([10])
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        let picked = out
            .indices
            .slice(0..1)
            .reshape([5])
            .into_data()
            .to_vec::<i64>()
            .unwrap();
        let worst_picked = picked
            .iter()
            .map(|&i| scores[i as usize])
            .fold(f32::INFINITY, f32::min);
        let unpicked_best = (0..10)
            .filter(|i| !picked.contains(&(*i as i64)))
            .map(|i| scores[i])
            .fold(f32::NEG_INFINITY, f32::max);
        assert!(worst_picked >= unpicked_best);
    }
}
