//! The deformable decoder with iterative box refinement (Deformable DETR, Zhu et al. 2021,
//! Sec. 4.1 and App. A.4; DAB-DETR's box queries, Liu et al. 2022): post-norm layers of masked
//! self-attention, deformable cross-attention into the encoder memory around each query's
//! current box, and a feed-forward network, each followed by its own class and box heads.

use burn::module::Initializer;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::prelude::*;

use super::deformable_attention::{
    MultiScaleDeformableAttention, MultiScaleDeformableAttentionConfig, Reference,
};
use super::encoder::EncoderMemory;
use super::ffn::{FeedForward, FeedForwardConfig};
use super::heads::{LayerPrediction, init_box_heads, init_class_heads, predict};
use super::position::sine_box_embedding;
use super::{TransformerError, check_shape};
use crate::mlp::{Mlp, MlpConfig};
use crate::ops::bilinear_sampling::BilinearSamplingBackend;

/// Score written into blocked self-attention entries. Finite, and every row keeps its diagonal,
/// so no softmax row is ever all blocked.
const BLOCKED_SCORE: f64 = -1e9;

/// Configuration of a [`DeformableDecoder`].
#[derive(Config, Debug)]
pub struct DeformableDecoderConfig {
    /// Embedding width d (even, a multiple of `n_heads`).
    pub d_model: usize,
    /// Attention heads (self- and cross-attention).
    pub n_heads: usize,
    /// Feature levels of the encoder memory.
    pub n_levels: usize,
    /// Cross-attention sampling points per head and level.
    pub n_points: usize,
    /// Hidden width of the feed-forward networks.
    pub ffn_dim: usize,
    /// Number of decoder layers.
    pub layers: usize,
    /// Number of object classes C (one logit each).
    pub num_classes: usize,
}

impl DeformableDecoderConfig {
    /// Builds the decoder: Xavier self-attention, class biases at the 1 % prior, box heads
    /// d-d-d-4 whose last layer is zero (so each layer starts by keeping its reference box), and
    /// the query-position MLP 2d → d → d on the sine embedding of the reference box.
    pub fn init<B: Backend>(
        &self,
        device: &B::Device,
    ) -> Result<DeformableDecoder<B>, TransformerError> {
        let d = self.d_model;
        if !d.is_multiple_of(2) || self.layers == 0 || self.num_classes == 0 {
            return Err(TransformerError::InvalidConfig(format!(
                "the decoder needs an even d_model, at least one layer and one class, got d_model \
                 {d}, {} layers, {} classes",
                self.layers, self.num_classes
            )));
        }
        let layers = (0..self.layers)
            .map(|_| self.init_layer(device))
            .collect::<Result<_, _>>()?;
        Ok(DeformableDecoder {
            layers,
            query_pos: MlpConfig::new(2 * d, d, d).with_layers(2).init(device),
            class_heads: init_class_heads(self.layers, d, self.num_classes, device),
            box_heads: init_box_heads(self.layers, d, device),
            d_model: d,
        })
    }

    fn init_layer<B: Backend>(
        &self,
        device: &B::Device,
    ) -> Result<DecoderLayer<B>, TransformerError> {
        let d = self.d_model;
        let self_attention = MultiHeadAttentionConfig::new(d, self.n_heads)
            .with_dropout(0.0)
            .with_min_float(BLOCKED_SCORE)
            .with_initializer(Initializer::XavierUniform { gain: 1.0 })
            .init(device);
        let cross =
            MultiScaleDeformableAttentionConfig::new(d, self.n_heads, self.n_levels, self.n_points);
        Ok(DecoderLayer {
            self_attention,
            self_norm: LayerNormConfig::new(d).init(device),
            cross_attention: cross.init(device)?,
            cross_norm: LayerNormConfig::new(d).init(device),
            ffn: FeedForwardConfig::new(d, self.ffn_dim).init(device),
        })
    }
}

/// One post-norm decoder layer.
#[derive(Module, Debug)]
pub struct DecoderLayer<B: Backend> {
    self_attention: MultiHeadAttention<B>,
    self_norm: LayerNorm<B>,
    cross_attention: MultiScaleDeformableAttention<B>,
    cross_norm: LayerNorm<B>,
    ffn: FeedForward<B>,
}

impl<B: BilinearSamplingBackend> DecoderLayer<B> {
    /// `x ← LN(x + SelfAttn(q = k = x + pos, v = x, mask))`,
    /// `x ← LN(x + MSDeformAttn(x + pos, boxes, memory))`, then the feed-forward sub-layer.
    ///
    /// # Shapes
    /// - `x`, `pos`: `[B, Q, d]`; `boxes`: `[B, Q, 4]`; `blocked`: `[B, Q, Q]`, true = blocked,
    ///   with a free diagonal
    /// - returns `[B, Q, d]`
    pub fn forward(
        &self,
        x: Tensor<B, 3>,
        pos: Tensor<B, 3>,
        boxes: Tensor<B, 3>,
        memory: &EncoderMemory<B>,
        blocked: Option<Tensor<B, 3, Bool>>,
    ) -> Result<Tensor<B, 3>, TransformerError> {
        let query = x.clone() + pos.clone();
        let mut input = MhaInput::new(query.clone(), query, x.clone());
        if let Some(blocked) = blocked {
            input = input.mask_attn(blocked);
        }
        let x = self
            .self_norm
            .forward(x.clone() + self.self_attention.forward(input).context);
        let cross = self.cross_attention.forward(
            x.clone() + pos,
            Reference::Boxes(boxes),
            memory.tokens.clone(),
            &memory.shapes,
        )?;
        Ok(self.ffn.forward(self.cross_norm.forward(x + cross)))
    }
}

/// What the decoder gives for a batch of queries: every layer's predictions and the last
/// layer's embeddings.
#[derive(Debug, Clone)]
pub struct DecoderPredictions<B: Backend> {
    /// One prediction per layer, first to last.
    pub layers: Vec<LayerPrediction<B>>,
    /// The last layer's output embeddings, `[B, Q, d]`.
    pub hidden: Tensor<B, 3>,
}

/// The deformable decoder with per-layer heads.
#[derive(Module, Debug)]
pub struct DeformableDecoder<B: Backend> {
    layers: Vec<DecoderLayer<B>>,
    /// 2d → d → d on the sine embedding of the current reference box.
    query_pos: Mlp<B>,
    /// The per-layer prediction heads ([`super::heads`]), fields here for the record's keys.
    class_heads: Vec<Linear<B>>,
    box_heads: Vec<Mlp<B>>,
    d_model: usize,
}

impl<B: BilinearSamplingBackend> DeformableDecoder<B> {
    /// Decodes the queries against the encoder memory. Layer i refines its reference box as
    /// `box_i = σ(Δ_i + logit(ref_i))` and hands `box_i`, detached, to layer i + 1 as its
    /// reference.
    ///
    /// `mask[i][j] = true` keeps query i from attending to query j in self-attention. The
    /// diagonal is always left open (a query always sees itself), so no row is fully blocked.
    ///
    /// # Shapes
    /// - `content`: `[B, Q, d]`; `anchors`: `[B, Q, 4]`, normalised `(cx, cy, w, h)` in (0, 1)
    /// - `mask`: `[Q, Q]`
    /// - returns one [`LayerPrediction`] per layer and `hidden` `[B, Q, d]`
    pub fn forward(
        &self,
        content: Tensor<B, 3>,
        anchors: Tensor<B, 3>,
        memory: &EncoderMemory<B>,
        mask: Option<Tensor<B, 2, Bool>>,
    ) -> Result<DecoderPredictions<B>, TransformerError> {
        let [b, q, d] = content.dims();
        check_shape(
            "decoder content",
            &[b, q, d],
            &[Some(memory.tokens.dims()[0]), None, Some(self.d_model())],
        )?;
        check_shape(
            "decoder anchors",
            &anchors.dims(),
            &[Some(b), Some(q), Some(4)],
        )?;
        let blocked = mask.map(|m| open_diagonal(m, b, q)).transpose()?;
        let (mut x, mut reference) = (content, anchors);
        let mut layers = Vec::with_capacity(self.layers.len());
        for (i, layer) in self.layers.iter().enumerate() {
            let pos = self
                .query_pos
                .forward(sine_box_embedding(reference.clone(), d)?);
            x = layer.forward(x, pos, reference.clone(), memory, blocked.clone())?;
            let prediction = predict(
                &self.class_heads[i],
                &self.box_heads[i],
                x.clone(),
                reference,
            );
            reference = prediction.boxes.clone().detach();
            layers.push(prediction);
        }
        Ok(DecoderPredictions { layers, hidden: x })
    }

    /// The embedding width d.
    pub fn d_model(&self) -> usize {
        self.d_model
    }
}

/// Checks a `[Q, Q]` mask, clears its diagonal and repeats it over the batch.
fn open_diagonal<B: Backend>(
    mask: Tensor<B, 2, Bool>,
    batch: usize,
    q: usize,
) -> Result<Tensor<B, 3, Bool>, TransformerError> {
    check_shape("decoder attention mask", &mask.dims(), &[Some(q), Some(q)])?;
    let index = Tensor::<B, 1, Int>::arange(0..q as i64, &mask.device());
    let rows = index.clone().reshape([q, 1]).expand([q, q]);
    let diagonal = rows.equal(index.reshape([1, q]).expand([q, q]));
    Ok(mask
        .bool_and(diagonal.bool_not())
        .unsqueeze_dim::<3>(0)
        .expand([batch, q, q]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{TestAutodiff, assert_every_param_has_grad, copy_weights, jitter_params};
    use crate::transformer::encoder::{DeformableEncoder, DeformableEncoderConfig};
    use burn::backend::{Flex, NdArray};
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    const D: usize = 8;
    const QUERIES: usize = 4;

    fn encoder_config() -> DeformableEncoderConfig {
        DeformableEncoderConfig::new(D, 2, 2, 2, 16, 2)
    }

    fn decoder_config() -> DeformableDecoderConfig {
        DeformableDecoderConfig::new(D, 2, 2, 2, 16, 3, 3)
    }

    /// Feature levels, content and anchors drawn from a fixed seed.
    fn inputs<B: Backend>(
        batch: usize,
        device: &B::Device,
    ) -> (Vec<Tensor<B, 4>>, Tensor<B, 3>, Tensor<B, 3>) {
        B::seed(device, 7);
        let normal = Distribution::Normal(0.0, 1.0);
        let levels = [(4, 6), (2, 3)]
            .iter()
            .map(|&(h, w)| Tensor::random([batch, D, h, w], normal, device))
            .collect();
        let content = Tensor::random([batch, QUERIES, D], normal, device);
        let anchors = Tensor::random([batch, QUERIES, 4], Distribution::Uniform(0.2, 0.8), device);
        (levels, content, anchors)
    }

    fn models<B: Backend>(device: &B::Device) -> (DeformableEncoder<B>, DeformableDecoder<B>) {
        let encoder = encoder_config().init(device).unwrap();
        let decoder = decoder_config().init(device).unwrap();
        // One step past initialisation: the zero-initialised offset, attention-weight and box-delta
        // layers would otherwise hide the layers before them from the gradient.
        (jitter_params(encoder, 0.1), jitter_params(decoder, 0.1))
    }

    fn run<B: BilinearSamplingBackend>(
        models: &(DeformableEncoder<B>, DeformableDecoder<B>),
        input: (Vec<Tensor<B, 4>>, Tensor<B, 3>, Tensor<B, 3>),
        mask: Option<Tensor<B, 2, Bool>>,
    ) -> DecoderPredictions<B> {
        let (levels, content, anchors) = input;
        let memory = models.0.forward(levels).unwrap();
        models.1.forward(content, anchors, &memory, mask).unwrap()
    }

    fn mask<B: Backend>(blocked: &[(usize, usize)], device: &B::Device) -> Tensor<B, 2, Bool> {
        let mut cells = vec![false; QUERIES * QUERIES];
        for &(i, j) in blocked {
            cells[i * QUERIES + j] = true;
        }
        Tensor::from_data(TensorData::new(cells, [QUERIES, QUERIES]), device)
    }

    #[test]
    fn predicts_per_layer_and_starts_from_the_anchors() {
        let device = Default::default();
        let encoder = encoder_config().init::<Nd>(&device).unwrap();
        let decoder = decoder_config().init::<Nd>(&device).unwrap();
        let input = inputs::<Nd>(2, &device);
        let anchors = input.2.clone();
        let out = run(&(encoder, decoder), input, None);
        assert_eq!(out.layers.len(), 3);
        assert_eq!(out.hidden.dims(), [2, QUERIES, D]);
        for layer in &out.layers {
            assert_eq!(layer.logits.dims(), [2, QUERIES, 3]);
            assert_eq!(layer.boxes.dims(), [2, QUERIES, 4]);
        }
        // Zero-initialised box heads keep every layer's box at its anchor.
        let last = out.layers[2].boxes.clone();
        last.into_data()
            .assert_approx_eq::<f32>(&anchors.into_data(), Tolerance::absolute(1e-5));
        // Class biases start at the 1 % prior: −ln(99) ≈ −4.595.
        let decoder = decoder_config().init::<Nd>(&device).unwrap();
        let bias = decoder.class_heads[0]
            .bias
            .as_ref()
            .unwrap()
            .val()
            .into_data();
        bias.assert_approx_eq::<f32>(
            &TensorData::new(vec![-4.59512f32; 3], [3]),
            Tolerance::absolute(1e-4),
        );
    }

    #[test]
    fn refined_boxes_stay_inside_the_unit_square() {
        let device = Default::default();
        let out = run(&models::<Nd>(&device), inputs::<Nd>(2, &device), None);
        for layer in &out.layers {
            let boxes = layer.boxes.clone().into_data().to_vec::<f32>().unwrap();
            assert!(boxes.iter().all(|&v| v > 0.0 && v < 1.0), "{boxes:?}");
        }
        // The awake box heads move the boxes away from the anchors.
        let anchors = inputs::<Nd>(2, &device).2;
        let moved = (out.layers[0].boxes.clone() - anchors)
            .abs()
            .max()
            .into_scalar();
        assert!(moved > 1e-4, "{moved}");
    }

    /// Output of query 0 (all layers' predictions and the hidden state).
    fn query_zero(out: &DecoderPredictions<Nd>) -> Vec<f32> {
        let mut all = out
            .hidden
            .clone()
            .slice(s![.., 0..1, ..])
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        for layer in &out.layers {
            for t in [&layer.logits, &layer.boxes] {
                all.extend(
                    t.clone()
                        .slice(s![.., 0..1, ..])
                        .into_data()
                        .to_vec::<f32>()
                        .unwrap(),
                );
            }
        }
        all
    }

    fn max_difference(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn blocked_queries_do_not_see_the_keys_they_are_blocked_from() {
        let device = Default::default();
        let models = models::<Nd>(&device);
        // Queries 0 and 1 may not look at query 3, so nothing of it reaches query 0 in any layer.
        let blocked = mask::<Nd>(&[(0, 3), (1, 3), (2, 3)], &device);
        let base = inputs::<Nd>(1, &device);
        let out = query_zero(&run(&models, base.clone(), Some(blocked.clone())));
        let altered = |q: usize| {
            let (levels, content, anchors) = base.clone();
            let bump = Tensor::full([1, 1, D], 3.0, &device);
            let content = content.slice_assign(s![.., q..q + 1, ..], bump);
            query_zero(&run(
                &models,
                (levels, content, anchors),
                Some(blocked.clone()),
            ))
        };
        assert!(
            max_difference(&out, &altered(3)) < 1e-6,
            "blocked key leaked"
        );
        assert!(
            max_difference(&out, &altered(1)) > 1e-4,
            "open key had no effect"
        );
        // Without the mask, query 3 does reach query 0.
        let open = query_zero(&run(&models, base, None));
        assert!(max_difference(&open, &out) > 1e-4);
    }

    #[test]
    fn a_fully_blocked_row_sees_only_itself() {
        let device = Default::default();
        let models = models::<Nd>(&device);
        let everything: Vec<(usize, usize)> = (0..QUERIES)
            .flat_map(|i| (0..QUERIES).map(move |j| (i, j)))
            .collect();
        let (levels, content, anchors) = inputs::<Nd>(1, &device);
        let out = run(
            &models,
            (levels.clone(), content.clone(), anchors.clone()),
            Some(mask(&everything, &device)),
        );
        let hidden = out.hidden.into_data().to_vec::<f32>().unwrap();
        assert!(hidden.iter().all(|v| v.is_finite()));
        // Query 2 alone gives the same result as query 2 among fully blocked others.
        let alone = run(
            &models,
            (
                levels,
                content.slice(s![.., 2..3, ..]),
                anchors.slice(s![.., 2..3, ..]),
            ),
            None,
        );
        let alone = alone.hidden.into_data().to_vec::<f32>().unwrap();
        assert!(max_difference(&hidden[2 * D..3 * D], &alone) < 1e-5);
    }

    #[test]
    fn rejects_mismatched_inputs() {
        let device = Default::default();
        let models = models::<Nd>(&device);
        let (levels, content, anchors) = inputs::<Nd>(1, &device);
        let memory = models.0.forward(levels).unwrap();
        let decoder = &models.1;
        let small_mask =
            Tensor::<Nd, 2, Bool>::from_data(TensorData::new(vec![false; 4], [2, 2]), &device);
        assert!(
            decoder
                .forward(content.clone(), anchors.clone(), &memory, Some(small_mask))
                .is_err()
        );
        let thin = anchors.clone().slice(s![.., .., 0..2]);
        assert!(
            decoder
                .forward(content.clone(), thin, &memory, None)
                .is_err()
        );
        let two = Tensor::cat(vec![content.clone(), content.clone()], 0);
        let two_anchors = Tensor::cat(vec![anchors.clone(), anchors], 0);
        assert!(decoder.forward(two, two_anchors, &memory, None).is_err());
        assert!(
            DeformableDecoderConfig::new(D, 2, 2, 2, 16, 0, 3)
                .init::<Nd>(&device)
                .is_err()
        );
        let one_level = DeformableDecoderConfig::new(D, 2, 1, 2, 16, 1, 3)
            .init::<Nd>(&device)
            .unwrap();
        let (_, content, anchors) = inputs::<Nd>(1, &device);
        assert!(matches!(
            one_level.forward(content, anchors, &memory, None),
            Err(TransformerError::LevelCount {
                expected: 1,
                actual: 2
            })
        ));
    }

    #[test]
    fn flex_and_ndarray_agree_with_copied_weights() {
        let nd_device = Default::default();
        let flex_device = Default::default();
        let nd = models::<Nd>(&nd_device);
        let mut flex = (
            encoder_config().init::<Flex>(&flex_device).unwrap(),
            decoder_config().init::<Flex>(&flex_device).unwrap(),
        );
        copy_weights::<Nd, Flex, _, _>(&nd.0, &mut flex.0);
        copy_weights::<Nd, Flex, _, _>(&nd.1, &mut flex.1);
        let (levels, content, anchors) = inputs::<Nd>(2, &nd_device);
        let to_flex = |t: Tensor<Nd, 3>| Tensor::<Flex, 3>::from_data(t.into_data(), &flex_device);
        let flex_input = (
            levels
                .iter()
                .map(|l| Tensor::<Flex, 4>::from_data(l.to_data(), &flex_device))
                .collect(),
            to_flex(content.clone()),
            to_flex(anchors.clone()),
        );
        let blocked = [(0, 3), (2, 1)];
        let a = run(
            &nd,
            (levels, content, anchors),
            Some(mask(&blocked, &nd_device)),
        );
        let b = run(&flex, flex_input, Some(mask(&blocked, &flex_device)));
        let tol = Tolerance::absolute(1e-4);
        a.hidden
            .into_data()
            .assert_approx_eq::<f32>(&b.hidden.into_data(), tol);
        for (x, y) in a.layers.into_iter().zip(b.layers) {
            x.logits
                .into_data()
                .assert_approx_eq::<f32>(&y.logits.into_data(), tol);
            x.boxes
                .into_data()
                .assert_approx_eq::<f32>(&y.boxes.into_data(), tol);
        }
    }

    #[test]
    fn every_parameter_of_encoder_and_decoder_gets_a_gradient() {
        let device = Default::default();
        let models = models::<TestAutodiff>(&device);
        let blocked = mask::<TestAutodiff>(&[(0, 3), (1, 2)], &device);
        let out = run(&models, inputs::<TestAutodiff>(2, &device), Some(blocked));
        let mut loss = out.hidden.powi_scalar(2).mean();
        for layer in out.layers {
            loss = loss + layer.logits.sum() + (layer.boxes * 3.0).sin().sum();
        }
        let grads = loss.backward();
        let checked = assert_every_param_has_grad(&models.0, &grads)
            + assert_every_param_has_grad(&models.1, &grads);
        assert!(checked > 50, "{checked}");
    }
}
