//! Multi-scale deformable attention (Zhu et al., "Deformable DETR", ICLR 2021, Eq. 3): each query
//! reads, per head, `n_points` bilinear samples from each of `n_levels` value maps around its
//! reference, at learned offsets, mixed by learned weights normalised over levels × points.

use std::f64::consts::PI;

use burn::module::{Initializer, Param};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use super::sampling::{LevelShapes, sample_levels};
use super::{TransformerError, check_attention_sizes, check_shape};
use crate::ops::bilinear_sampling::BilinearSamplingBackend;

/// Configuration of a [`MultiScaleDeformableAttention`].
#[derive(Config, Debug)]
pub(crate) struct MultiScaleDeformableAttentionConfig {
    /// Embedding width d (a multiple of `n_heads`).
    pub d_model: usize,
    /// Number of attention heads.
    pub n_heads: usize,
    /// Number of feature levels sampled.
    pub n_levels: usize,
    /// Sampling points per head and level.
    pub n_points: usize,
}

impl MultiScaleDeformableAttentionConfig {
    /// Builds the module with Deformable DETR's initialisation: offset weights 0 and offset
    /// biases pointing head h towards the direction `θ_h = 2πh/n_heads` (scaled so the larger
    /// component is 1) at distance `point + 1`; attention weights and biases 0 (uniform mixing);
    /// Xavier-uniform value and output projections with zero biases.
    pub(crate) fn init<B: Backend>(
        &self,
        device: &B::Device,
    ) -> Result<MultiScaleDeformableAttention<B>, TransformerError> {
        let (d, h, l, p) = (self.d_model, self.n_heads, self.n_levels, self.n_points);
        check_attention_sizes(d, h, l, p)?;
        let mut offsets = xavier_linear(d, h * l * p * 2, device);
        offsets.weight = Initializer::Zeros.init([d, h * l * p * 2], device);
        offsets.bias = Some(Param::from_tensor(Tensor::from_floats(
            self.offset_bias().as_slice(),
            device,
        )));
        let mut weights = xavier_linear(d, h * l * p, device);
        weights.weight = Initializer::Zeros.init([d, h * l * p], device);
        Ok(MultiScaleDeformableAttention {
            value_proj: xavier_linear(d, d, device),
            offsets,
            weights,
            output_proj: xavier_linear(d, d, device),
            n_heads: h,
            n_levels: l,
            n_points: p,
        })
    }

    /// The initial offsets, laid out `(head, level, point, x/y)`.
    fn offset_bias(&self) -> Vec<f32> {
        let mut bias = Vec::with_capacity(self.n_heads * self.n_levels * self.n_points * 2);
        for head in 0..self.n_heads {
            let theta = 2.0 * PI * head as f64 / self.n_heads as f64;
            let (x, y) = (theta.cos(), theta.sin());
            let norm = x.abs().max(y.abs());
            for _level in 0..self.n_levels {
                for point in 0..self.n_points {
                    let scale = (point + 1) as f64 / norm;
                    bias.extend([(x * scale) as f32, (y * scale) as f32]);
                }
            }
        }
        bias
    }
}

/// Where the queries look: normalised `(x, y)` points or normalised `(cx, cy, w, h)` boxes.
#[derive(Debug, Clone)]
pub enum Reference<B: Backend> {
    /// `[B, Q, 2]`; offsets are in pixels of each level (divided by the level's width and
    /// height), as in the encoder.
    Points(Tensor<B, 3>),
    /// `[B, Q, 4]`; offsets are fractions of the box: `loc = c + offset / n_points · wh · 0.5`,
    /// as in the decoder.
    Boxes(Tensor<B, 3>),
}

/// The multi-scale deformable attention layer.
#[derive(Module, Debug)]
pub struct MultiScaleDeformableAttention<B: Backend> {
    /// d → d, applied to the value tokens before sampling.
    pub value_proj: Linear<B>,
    /// d → heads·levels·points·2 sampling offsets.
    pub offsets: Linear<B>,
    /// d → heads·levels·points attention logits.
    pub weights: Linear<B>,
    /// d → d, applied to the concatenated heads.
    pub output_proj: Linear<B>,
    n_heads: usize,
    n_levels: usize,
    n_points: usize,
}

impl<B: BilinearSamplingBackend> MultiScaleDeformableAttention<B> {
    /// Attends from every query to the multi-level `value` tokens around its reference.
    ///
    /// # Shapes
    /// - `query`: `[B, Q, d]`
    /// - `reference`: [`Reference::Points`] `[B, Q, 2]` or [`Reference::Boxes`] `[B, Q, 4]`
    /// - `value`: `[B, S, d]`, the levels of `shapes` flattened level-major, h-major
    /// - returns `[B, Q, d]`
    pub fn forward(
        &self,
        query: Tensor<B, 3>,
        reference: Reference<B>,
        value: Tensor<B, 3>,
        shapes: &LevelShapes,
    ) -> Result<Tensor<B, 3>, TransformerError> {
        let [b, q, d] = query.dims();
        self.check_inputs(&query, &reference, &value, shapes)?;
        let (h, l, p) = (self.n_heads, self.n_levels, self.n_points);
        let locations = self
            .locations(query.clone(), reference, shapes)
            .permute([0, 2, 1, 4, 3, 5])
            .reshape([b * h, q * p, l, 2]);
        let weights = softmax(self.weights.forward(query).reshape([b, q, h, l * p]), 3)
            .reshape([b, q, h, l, p])
            .permute([0, 2, 1, 4, 3])
            .reshape([b * h * q, 1, p * l]);
        let s = value.dims()[1];
        let value = self
            .value_proj
            .forward(value)
            .reshape([b, s, h, d / h])
            .swap_dims(1, 2)
            .reshape([b * h, s, d / h]);
        // The attention-weighted sum over points and levels as one batched [1, P·L] × [P·L, d/h]
        // product per head and query.
        let sampled = sample_levels(value, shapes, locations)?.reshape([b * h * q, p * l, d / h]);
        let heads = weights
            .matmul(sampled)
            .reshape([b, h, q, d / h])
            .swap_dims(1, 2)
            .reshape([b, q, d]);
        Ok(self.output_proj.forward(heads))
    }

    fn check_inputs(
        &self,
        query: &Tensor<B, 3>,
        reference: &Reference<B>,
        value: &Tensor<B, 3>,
        shapes: &LevelShapes,
    ) -> Result<(), TransformerError> {
        if shapes.len() != self.n_levels {
            return Err(TransformerError::LevelCount {
                expected: self.n_levels,
                actual: shapes.len(),
            });
        }
        let [b, q, _] = query.dims();
        let d = self.output_proj.weight.dims()[1];
        check_shape("query", &query.dims(), &[None, None, Some(d)])?;
        let (name, width) = match reference {
            Reference::Points(_) => ("reference points", 2),
            Reference::Boxes(_) => ("reference boxes", 4),
        };
        let (Reference::Points(r) | Reference::Boxes(r)) = reference;
        check_shape(name, &r.dims(), &[Some(b), Some(q), Some(width)])?;
        check_shape(
            "value",
            &value.dims(),
            &[Some(b), Some(shapes.total()), Some(d)],
        )
    }

    /// Normalised sampling locations, `[B, Q, heads, levels, points, 2]`.
    fn locations(
        &self,
        query: Tensor<B, 3>,
        reference: Reference<B>,
        shapes: &LevelShapes,
    ) -> Tensor<B, 6> {
        let [b, q, _] = query.dims();
        let (h, l, p) = (self.n_heads, self.n_levels, self.n_points);
        let offsets = self.offsets.forward(query).reshape([b, q, h, l, p, 2]);
        match reference {
            Reference::Points(points) => {
                let extent: Vec<f32> = shapes
                    .sizes()
                    .iter()
                    .flat_map(|&(lh, lw)| [lw as f32, lh as f32])
                    .collect();
                let extent = Tensor::<B, 1>::from_floats(extent.as_slice(), &points.device())
                    .reshape([1, 1, 1, l, 1, 2]);
                points.reshape([b, q, 1, 1, 1, 2]) + offsets / extent
            }
            Reference::Boxes(boxes) => {
                let centre = boxes
                    .clone()
                    .slice(s![.., .., 0..2])
                    .reshape([b, q, 1, 1, 1, 2]);
                let size = boxes.slice(s![.., .., 2..4]).reshape([b, q, 1, 1, 1, 2]);
                centre + offsets * size * (0.5 / p as f64)
            }
        }
    }
}

/// A Linear layer with Xavier-uniform weights and a zero bias (the initialisation of the
/// deformable-attention projections in Deformable DETR).
fn xavier_linear<B: Backend>(d_in: usize, d_out: usize, device: &B::Device) -> Linear<B> {
    let mut linear = LinearConfig::new(d_in, d_out)
        .with_initializer(Initializer::XavierUniform { gain: 1.0 })
        .init(device);
    linear.bias = Some(Initializer::Zeros.init([d_out], device));
    linear
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    fn random<const D: usize>(dims: [usize; D]) -> Tensor<Nd, D> {
        Tensor::random(dims, Distribution::Normal(0.0, 1.0), &Default::default())
    }

    fn vec_of<const D: usize>(t: Tensor<Nd, D>) -> Vec<f32> {
        t.into_data().to_vec::<f32>().unwrap()
    }

    /// Scalar bilinear read of channel `ch` of one level (zeros outside), written independently
    /// of the tensor implementation.
    fn bilinear(
        map: &[f32],
        (h, w): (usize, usize),
        channels: usize,
        ch: usize,
        u: f32,
        v: f32,
    ) -> f32 {
        let (x, y) = (u * w as f32 - 0.5, v * h as f32 - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let mut sum = 0.0;
        for (cx, cy) in [
            (x0, y0),
            (x0 + 1.0, y0),
            (x0, y0 + 1.0),
            (x0 + 1.0, y0 + 1.0),
        ] {
            if cx < 0.0 || cy < 0.0 || cx >= w as f32 || cy >= h as f32 {
                continue;
            }
            let weight = (1.0 - (x - cx).abs()) * (1.0 - (y - cy).abs());
            sum += weight * map[(cy as usize * w + cx as usize) * channels + ch];
        }
        sum
    }

    /// A module whose offset and weight projections are random, so that the layout of heads,
    /// levels and points matters.
    fn randomised(d: usize, h: usize, l: usize, p: usize) -> MultiScaleDeformableAttention<Nd> {
        let mut attn = MultiScaleDeformableAttentionConfig::new(d, h, l, p)
            .init::<Nd>(&Default::default())
            .unwrap();
        attn.offsets.weight = Param::from_tensor(random([d, h * l * p * 2]) * 0.3);
        attn.weights.weight = Param::from_tensor(random([d, h * l * p]));
        attn
    }

    #[test]
    fn matches_a_scalar_reference_for_points_and_boxes() {
        let (d, h, l, p, b, q) = (4, 2, 2, 3, 2, 3);
        let attn = randomised(d, h, l, p);
        let shapes = LevelShapes::new(vec![(3, 4), (2, 2)]).unwrap();
        let s = shapes.total();
        let query = random([b, q, d]);
        let value = random([b, s, d]);
        let points = Tensor::<Nd, 3>::random(
            [b, q, 2],
            Distribution::Uniform(0.1, 0.9),
            &Default::default(),
        );
        let boxes = Tensor::cat(vec![points.clone(), points.clone() * 0.5], 2);
        for reference in [Reference::Points(points), Reference::Boxes(boxes)] {
            let got = attn
                .forward(query.clone(), reference.clone(), value.clone(), &shapes)
                .unwrap();
            assert_eq!(got.dims(), [b, q, d]);
            let expected =
                scalar_reference(&attn, query.clone(), reference, value.clone(), &shapes);
            got.into_data()
                .assert_approx_eq::<f32>(&expected.into_data(), Tolerance::absolute(1e-5));
        }
    }

    /// Deformable attention written as loops over batch, query, head, level and point.
    fn scalar_reference(
        attn: &MultiScaleDeformableAttention<Nd>,
        query: Tensor<Nd, 3>,
        reference: Reference<Nd>,
        value: Tensor<Nd, 3>,
        shapes: &LevelShapes,
    ) -> Tensor<Nd, 3> {
        let [b, q, d] = query.dims();
        let (h, l, p) = (attn.n_heads, attn.n_levels, attn.n_points);
        let hd = d / h;
        let off = vec_of(attn.offsets.forward(query.clone()));
        let logits = vec_of(attn.weights.forward(query));
        let val = vec_of(attn.value_proj.forward(value));
        let (Reference::Points(r) | Reference::Boxes(r)) = &reference;
        let width = r.dims()[2];
        let r = vec_of(r.clone());
        let s = shapes.total();
        let mut heads = vec![0f32; b * q * d];
        for (bi, qi, hi) in
            (0..b).flat_map(|bi| (0..q).flat_map(move |qi| (0..h).map(move |hi| (bi, qi, hi))))
        {
            let row = (bi * q + qi) * h * l * p + hi * l * p;
            let logit = &logits[row..row + l * p];
            let max = logit.iter().copied().fold(f32::MIN, f32::max);
            let total: f32 = logit.iter().map(|z| (z - max).exp()).sum();
            let rr = &r[(bi * q + qi) * width..(bi * q + qi + 1) * width];
            for (li, &(lh, lw)) in shapes.sizes().iter().enumerate() {
                let start = shapes.starts()[li];
                let level: Vec<f32> =
                    val[(bi * s + start) * d..(bi * s + start + lh * lw) * d].to_vec();
                for pi in 0..p {
                    let o = &off[(row + li * p + pi) * 2..(row + li * p + pi) * 2 + 2];
                    let (u, v) = if width == 2 {
                        (rr[0] + o[0] / lw as f32, rr[1] + o[1] / lh as f32)
                    } else {
                        let k = 0.5 / p as f32;
                        (rr[0] + o[0] * rr[2] * k, rr[1] + o[1] * rr[3] * k)
                    };
                    let a = (logit[li * p + pi] - max).exp() / total;
                    for c in 0..hd {
                        heads[(bi * q + qi) * d + hi * hd + c] +=
                            a * bilinear(&level, (lh, lw), d, hi * hd + c, u, v);
                    }
                }
            }
        }
        let heads = Tensor::from_data(TensorData::new(heads, [b, q, d]), &Default::default());
        attn.output_proj.forward(heads)
    }

    #[test]
    fn initial_offsets_point_each_head_in_its_own_direction() {
        let config = MultiScaleDeformableAttentionConfig::new(8, 4, 1, 2);
        let bias = config.offset_bias();
        // Heads at 0°, 90°, 180°, 270°; point 1 twice as far as point 0.
        let expected = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];
        for (head, dir) in expected.iter().enumerate() {
            for point in 0..2 {
                let at = (head * 2 + point) * 2;
                let scale = (point + 1) as f32;
                assert!((bias[at] - dir[0] * scale).abs() < 1e-6, "{bias:?}");
                assert!((bias[at + 1] - dir[1] * scale).abs() < 1e-6, "{bias:?}");
            }
        }
        // Eight heads: the diagonal directions reach the square's corner.
        let eight = MultiScaleDeformableAttentionConfig::new(8, 8, 1, 1).offset_bias();
        assert!((eight[2] - 1.0).abs() < 1e-6 && (eight[3] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn rejects_wrong_level_counts_and_shapes() {
        let device = Default::default();
        assert!(
            MultiScaleDeformableAttentionConfig::new(6, 4, 1, 1)
                .init::<Nd>(&device)
                .is_err()
        );
        let attn = MultiScaleDeformableAttentionConfig::new(4, 2, 2, 1)
            .init::<Nd>(&device)
            .unwrap();
        let one = LevelShapes::new(vec![(2, 2)]).unwrap();
        let q = random([1, 3, 4]);
        let pts = Reference::Points(random([1, 3, 2]));
        assert!(matches!(
            attn.forward(q.clone(), pts.clone(), random([1, 4, 4]), &one),
            Err(TransformerError::LevelCount {
                expected: 2,
                actual: 1
            })
        ));
        let two = LevelShapes::new(vec![(2, 2), (1, 1)]).unwrap();
        let wrong_box = Reference::Boxes(random([1, 3, 2]));
        assert!(
            attn.forward(q.clone(), wrong_box, random([1, 5, 4]), &two)
                .is_err()
        );
        assert!(attn.forward(q, pts, random([1, 4, 4]), &two).is_err());
    }
}
