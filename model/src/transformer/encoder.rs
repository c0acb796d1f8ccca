//! The multi-scale deformable encoder (Deformable DETR, Zhu et al. 2021, Sec. 4.1): the tokens of
//! all levels attend to all levels around their own centre, in post-norm layers of deformable
//! self-attention and a ReLU feed-forward network.

use burn::module::{Initializer, Param};
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;

use super::deformable_attention::{
    MultiScaleDeformableAttention, MultiScaleDeformableAttentionConfig, Reference,
};
use super::ffn::{FeedForward, FeedForwardConfig};
use super::position::{pixel_centres, sine_position_map};
use super::sampling::LevelShapes;
use super::{TransformerError, check_shape};
use crate::ops::bilinear_sampling::BilinearSamplingBackend;

/// Configuration of a [`DeformableEncoder`].
#[derive(Config, Debug)]
pub struct DeformableEncoderConfig {
    /// Embedding width d (even, a multiple of `n_heads`).
    pub d_model: usize,
    /// Attention heads.
    pub n_heads: usize,
    /// Feature levels.
    pub n_levels: usize,
    /// Sampling points per head and level.
    pub n_points: usize,
    /// Hidden width of the feed-forward networks.
    pub ffn_dim: usize,
    /// Number of encoder layers.
    pub layers: usize,
}

impl DeformableEncoderConfig {
    /// Builds the encoder; the level embeddings are drawn from N(0, 1) as in Deformable DETR.
    pub fn init<B: Backend>(
        &self,
        device: &B::Device,
    ) -> Result<DeformableEncoder<B>, TransformerError> {
        if !self.d_model.is_multiple_of(2) {
            return Err(TransformerError::InvalidConfig(format!(
                "the encoder's d_model must be even for the sine position embedding, got {}",
                self.d_model
            )));
        }
        let attention = MultiScaleDeformableAttentionConfig::new(
            self.d_model,
            self.n_heads,
            self.n_levels,
            self.n_points,
        );
        let layers = (0..self.layers)
            .map(|_| {
                Ok(EncoderLayer {
                    attention: attention.init(device)?,
                    norm: LayerNormConfig::new(self.d_model).init(device),
                    ffn: FeedForwardConfig::new(self.d_model, self.ffn_dim).init(device),
                })
            })
            .collect::<Result<_, TransformerError>>()?;
        let level_embedding = Initializer::Normal {
            mean: 0.0,
            std: 1.0,
        }
        .init([self.n_levels, self.d_model], device);
        Ok(DeformableEncoder {
            layers,
            level_embedding,
            n_levels: self.n_levels,
        })
    }
}

/// One post-norm encoder layer: `x ← LN(x + MSDeformAttn(x + pos, centres, x))`, then the
/// feed-forward sub-layer.
#[derive(Module, Debug)]
pub struct EncoderLayer<B: Backend> {
    attention: MultiScaleDeformableAttention<B>,
    norm: LayerNorm<B>,
    ffn: FeedForward<B>,
}

impl<B: BilinearSamplingBackend> EncoderLayer<B> {
    /// Applies the layer.
    ///
    /// # Shapes
    /// - `tokens`, `pos`: `[B, S, d]`; `centres`: `[B, S, 2]`
    /// - returns `[B, S, d]`
    pub fn forward(
        &self,
        tokens: Tensor<B, 3>,
        pos: Tensor<B, 3>,
        centres: Tensor<B, 3>,
        shapes: &LevelShapes,
    ) -> Result<Tensor<B, 3>, TransformerError> {
        let query = tokens.clone() + pos;
        let update =
            self.attention
                .forward(query, Reference::Points(centres), tokens.clone(), shapes)?;
        Ok(self.ffn.forward(self.norm.forward(tokens + update)))
    }
}

/// The encoder output that the query selection and the decoder read.
#[derive(Debug, Clone)]
pub struct EncoderMemory<B: Backend> {
    /// Encoded tokens of all levels, level-major then h-major, `[B, S, d]`.
    pub tokens: Tensor<B, 3>,
    /// Their position embeddings (sine + level embedding), `[B, S, d]`.
    pub pos: Tensor<B, 3>,
    /// The level layout of the token sequence.
    pub shapes: LevelShapes,
    /// Normalised `(x, y)` centre of each token's pixel, `[B, S, 2]`.
    pub centres: Tensor<B, 3>,
}

/// The multi-scale deformable encoder.
#[derive(Module, Debug)]
pub struct DeformableEncoder<B: Backend> {
    layers: Vec<EncoderLayer<B>>,
    /// One learnable embedding per level, added to the sine positions, `[L, d]`.
    pub level_embedding: Param<Tensor<B, 2>>,
    n_levels: usize,
}

/// Flattened tokens, positions and centres of the levels, with their layout.
type Flattened<B> = (Tensor<B, 3>, Tensor<B, 3>, Tensor<B, 3>, LevelShapes);

impl<B: BilinearSamplingBackend> DeformableEncoder<B> {
    /// Encodes the feature levels (finest first, as S3, S4, S5).
    ///
    /// # Shapes
    /// - `levels`: `n_levels` maps `[B, d, H_l, W_l]` (same B and d)
    /// - returns [`EncoderMemory`] with S = Σ H_l·W_l tokens
    pub fn forward(&self, levels: Vec<Tensor<B, 4>>) -> Result<EncoderMemory<B>, TransformerError> {
        let (mut tokens, pos, centres, shapes) = self.flatten(levels)?;
        for layer in &self.layers {
            tokens = layer.forward(tokens, pos.clone(), centres.clone(), &shapes)?;
        }
        Ok(EncoderMemory {
            tokens,
            pos,
            shapes,
            centres,
        })
    }

    /// Checks the levels and flattens them into token sequences.
    fn flatten(&self, levels: Vec<Tensor<B, 4>>) -> Result<Flattened<B>, TransformerError> {
        if levels.len() != self.n_levels {
            return Err(TransformerError::LevelCount {
                expected: self.n_levels,
                actual: levels.len(),
            });
        }
        let [_, d] = self.level_embedding.dims();
        let batch = levels.first().map_or(0, |map| map.dims()[0]);
        let (mut tokens, mut pos, mut centres, mut sizes) = (vec![], vec![], vec![], vec![]);
        for (level, map) in levels.into_iter().enumerate() {
            check_shape(
                "encoder level",
                &map.dims(),
                &[Some(batch), Some(d), None, None],
            )?;
            let [_, _, h, w] = map.dims();
            let embedding = self.level_embedding.val().slice(s![level..level + 1, ..]);
            let sine = sine_position_map(&map)?
                .reshape([batch, d, h * w])
                .swap_dims(1, 2);
            pos.push(sine + embedding.reshape([1, 1, d]));
            centres.push(pixel_centres::<B>(h, w, &map.device()).expand([batch, h * w, 2]));
            tokens.push(map.reshape([batch, d, h * w]).swap_dims(1, 2));
            sizes.push((h, w));
        }
        let shapes = LevelShapes::new(sizes)?;
        Ok((
            Tensor::cat(tokens, 1),
            Tensor::cat(pos, 1),
            Tensor::cat(centres, 1),
            shapes,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    fn levels(batch: usize, d: usize) -> Vec<Tensor<Nd, 4>> {
        let device = Default::default();
        [(3, 4), (2, 2)]
            .iter()
            .map(|&(h, w)| {
                Tensor::random([batch, d, h, w], Distribution::Normal(0.0, 1.0), &device)
            })
            .collect()
    }

    fn config(layers: usize) -> DeformableEncoderConfig {
        DeformableEncoderConfig::new(8, 2, 2, 3, 16, layers)
    }

    #[test]
    fn encodes_all_levels_into_one_sequence() {
        let encoder = config(2).init::<Nd>(&Default::default()).unwrap();
        let memory = encoder.forward(levels(2, 8)).unwrap();
        assert_eq!(memory.tokens.dims(), [2, 16, 8]);
        assert_eq!(memory.pos.dims(), [2, 16, 8]);
        assert_eq!(memory.centres.dims(), [2, 16, 2]);
        assert_eq!(memory.shapes.sizes(), &[(3, 4), (2, 2)]);
        let tokens = memory.tokens.into_data().to_vec::<f32>().unwrap();
        assert!(tokens.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn flattening_is_h_major_with_level_embeddings_and_pixel_centres() {
        let encoder = config(0).init::<Nd>(&Default::default()).unwrap();
        let input = levels(1, 8);
        let memory = encoder.forward(input.clone()).unwrap();
        // Without layers the tokens are the input; token 6 of level 0 is row 1, column 2.
        let token = memory.tokens.clone().slice(s![0..1, 6..7, ..]).reshape([8]);
        let pixel = input[0]
            .clone()
            .slice(s![0..1, .., 1..2, 2..3])
            .reshape([8]);
        token
            .into_data()
            .assert_approx_eq::<f32>(&pixel.into_data(), Tolerance::absolute(1e-6));
        let centre = memory
            .centres
            .clone()
            .slice(s![0..1, 6..7, ..])
            .reshape([2]);
        centre.into_data().assert_approx_eq::<f32>(
            &TensorData::new(vec![2.5f32 / 4.0, 1.5 / 3.0], [2]),
            Tolerance::absolute(1e-6),
        );
        // Level 1 starts at token 12; its position is the sine embedding plus embedding 1.
        let sine = sine_position_map(&input[1])
            .unwrap()
            .slice(s![0..1, .., 0..1, 0..1])
            .reshape([8]);
        let expected = sine
            + encoder
                .level_embedding
                .val()
                .slice(s![1..2, ..])
                .reshape([8]);
        let pos = memory.pos.slice(s![0..1, 12..13, ..]).reshape([8]);
        pos.into_data()
            .assert_approx_eq::<f32>(&expected.into_data(), Tolerance::absolute(1e-6));
    }

    #[test]
    fn rejects_wrong_level_counts_and_widths() {
        let device = Default::default();
        let encoder = config(1).init::<Nd>(&device).unwrap();
        let mut input = levels(1, 8);
        input.pop();
        assert!(matches!(
            encoder.forward(input),
            Err(TransformerError::LevelCount {
                expected: 2,
                actual: 1
            })
        ));
        let narrow = levels(1, 6);
        assert!(matches!(
            encoder.forward(narrow),
            Err(TransformerError::Shape { .. })
        ));
        let mut mixed = levels(1, 8);
        mixed[1] = Tensor::zeros([2, 8, 2, 2], &device);
        assert!(encoder.forward(mixed).is_err());
        assert!(
            DeformableEncoderConfig::new(7, 1, 1, 1, 4, 1)
                .init::<Nd>(&device)
                .is_err()
        );
    }
}
