//! Bilinear sampling of flattened multi-level value maps at normalised locations, with the
//! semantics of PyTorch's `grid_sample(…, mode="bilinear", padding_mode="zeros",
//! align_corners=False)` (on the grid `2·u − 1`): the location `u ∈ [0, 1]` of a level of width
//! W is the pixel coordinate `u·W − 0.5`, and corners outside the map contribute zero.
//!
//! The sampling itself is the custom op [`crate::ops::bilinear_sampling`] (fused on the CPU
//! backends, with a hand-written backward); this module owns the level layout and the checks.

use burn::prelude::*;

use crate::ops::bilinear_sampling::{BilinearSamplingBackend, bilinear_sample, level_starts};

use super::{TransformerError, check_shape};

/// Sizes of the feature levels and where each starts in the flattened (level-major, then
/// h-major) token sequence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LevelShapes {
    sizes: Vec<(usize, usize)>,
    starts: Vec<usize>,
}

impl LevelShapes {
    /// Levels of the given `(h, w)` sizes, in order; each must be non-empty.
    pub fn new(sizes: Vec<(usize, usize)>) -> Result<Self, TransformerError> {
        if let Some((level, &(h, w))) = sizes
            .iter()
            .enumerate()
            .find(|(_, (h, w))| *h == 0 || *w == 0)
        {
            return Err(TransformerError::EmptyLevel { level, h, w });
        }
        let starts = level_starts(&sizes);
        Ok(Self { sizes, starts })
    }

    /// Number of levels.
    pub fn len(&self) -> usize {
        self.sizes.len()
    }

    /// Whether there is no level.
    pub fn is_empty(&self) -> bool {
        self.sizes.is_empty()
    }

    /// The `(h, w)` size of each level.
    pub fn sizes(&self) -> &[(usize, usize)] {
        &self.sizes
    }

    /// Index of each level's first token in the flattened sequence.
    pub fn starts(&self) -> &[usize] {
        &self.starts
    }

    /// Number of tokens of all levels together.
    pub fn total(&self) -> usize {
        self.sizes.iter().map(|(h, w)| h * w).sum()
    }
}

/// Samples every level of `value` at the locations `loc` by bilinear interpolation.
///
/// `value` holds, for each of N independent maps (e.g. batch × heads), the tokens of all levels
/// flattened as described by `shapes`; `loc[n, m, l]` is the normalised `(x, y)` location at
/// which level `l` of map `n` is read for sample `m`.
///
/// # Shapes
/// - `value`: `[N, S, C]` with S = `shapes.total()`
/// - `loc`: `[N, M, L, 2]` with L = `shapes.len()`, `(x, y)` in the unit square (any value is
///   accepted; outside the map reads zeros)
/// - returns `[N, M, L, C]`
pub(crate) fn sample_levels<B: BilinearSamplingBackend>(
    value: Tensor<B, 3>,
    shapes: &LevelShapes,
    loc: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, TransformerError> {
    let [n, s, c] = value.dims();
    check_shape(
        "sampled value",
        &[n, s, c],
        &[None, Some(shapes.total()), None],
    )?;
    check_shape(
        "sampling locations",
        &loc.dims(),
        &[Some(n), None, Some(shapes.len()), Some(2)],
    )?;
    Ok(bilinear_sample(value, loc, shapes.sizes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::TestAutodiff;
    use burn::backend::NdArray;
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    /// A single 2×3 map with one channel holding 1…6, h-major.
    fn map() -> (Tensor<Nd, 3>, LevelShapes) {
        let values: Vec<f32> = (1..=6).map(|v| v as f32).collect();
        let value = Tensor::from_data(TensorData::new(values, [1, 6, 1]), &Default::default());
        (value, LevelShapes::new(vec![(2, 3)]).unwrap())
    }

    fn sample_at(points: &[[f32; 2]]) -> Vec<f32> {
        let (value, shapes) = map();
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let loc = Tensor::from_data(
            TensorData::new(flat, [1, points.len(), 1, 2]),
            &Default::default(),
        );
        let out = sample_levels(value, &shapes, loc).unwrap();
        out.into_data().to_vec::<f32>().unwrap()
    }

    #[test]
    fn level_shapes_record_starts_and_reject_empty_levels() {
        let shapes = LevelShapes::new(vec![(2, 3), (1, 2), (4, 1)]).unwrap();
        assert_eq!(shapes.starts(), &[0, 6, 8]);
        assert_eq!(shapes.total(), 12);
        assert_eq!(shapes.len(), 3);
        assert_eq!(
            LevelShapes::new(vec![(2, 3), (0, 2)]),
            Err(TransformerError::EmptyLevel {
                level: 1,
                h: 0,
                w: 2
            })
        );
    }

    #[test]
    fn matches_hand_computed_bilinear_values() {
        // Map (W = 3, H = 2):   1 2 3 / 4 5 6. Pixel coordinate = u·size − 0.5.
        let got = sample_at(&[
            // Centre of pixel (x 1, y 0): exactly its value.
            [1.5 / 3.0, 0.5 / 2.0],
            // Pixel (0.5, 0.5): mean of 1, 2, 4, 5.
            [1.0 / 3.0, 0.5],
            // Pixel (1.25, 0.25): 2·.75·.75 + 3·.25·.75 + 5·.75·.25 + 6·.25·.25.
            [1.75 / 3.0, 0.75 / 2.0],
            // Pixel (−0.5, 0): half outside on the left, 0.5·1 + 0.5·0.
            [0.0, 0.25],
            // Pixel (2.5, 1.5), the bottom-right corner: one quarter of 6.
            [1.0, 1.0],
            // Fully outside: zero.
            [1.5, 0.5],
            [-0.4, 0.5],
        ]);
        let expected = [
            2.0,
            3.0,
            2.0 * 0.5625 + 3.0 * 0.1875 + 5.0 * 0.1875 + 6.0 * 0.0625,
            0.5,
            1.5,
            0.0,
            0.0,
        ];
        for (g, e) in got.iter().zip(expected) {
            assert!((g - e).abs() < 1e-5, "got {got:?}, expected {expected:?}");
        }
    }

    #[test]
    fn samples_each_level_and_each_map_separately() {
        let device = Default::default();
        // Two maps (N = 2), levels 1×2 and 1×1, two channels.
        let shapes = LevelShapes::new(vec![(1, 2), (1, 1)]).unwrap();
        let values: Vec<f32> = (0..12).map(|v| v as f32).collect();
        let value = Tensor::<Nd, 3>::from_data(TensorData::new(values, [2, 3, 2]), &device);
        // Centre of pixel 1 of level 0 and the single pixel of level 1, for both maps.
        let loc = Tensor::<Nd, 4>::from_data(
            TensorData::new(
                vec![0.75f32, 0.5, 0.5, 0.5, 0.75, 0.5, 0.5, 0.5],
                [2, 1, 2, 2],
            ),
            &device,
        );
        let out = sample_levels(value, &shapes, loc).unwrap();
        assert_eq!(out.dims(), [2, 1, 2, 2]);
        let expected = TensorData::new(
            vec![2.0f32, 3.0, 4.0, 5.0, 8.0, 9.0, 10.0, 11.0],
            [2, 1, 2, 2],
        );
        out.into_data()
            .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-6));
    }

    #[test]
    fn rejects_mismatched_inputs() {
        let (value, shapes) = map();
        let bad_levels = Tensor::<Nd, 4>::zeros([1, 1, 2, 2], &Default::default());
        assert!(matches!(
            sample_levels(value.clone(), &shapes, bad_levels),
            Err(TransformerError::Shape {
                input: "sampling locations",
                ..
            })
        ));
        let other = LevelShapes::new(vec![(2, 2)]).unwrap();
        let loc = Tensor::<Nd, 4>::zeros([1, 1, 1, 2], &Default::default());
        assert!(sample_levels(value, &other, loc).is_err());
    }

    /// Sum of the samples weighted by fixed coefficients, so every output element matters.
    fn weighted_sum<B: BilinearSamplingBackend>(
        value: Tensor<B, 3>,
        loc: Tensor<B, 4>,
        shapes: &LevelShapes,
    ) -> Tensor<B, 1> {
        let out = sample_levels(value, shapes, loc).unwrap();
        let dims = out.dims();
        let count = dims.iter().product::<usize>();
        let coeffs: Vec<f32> = (0..count).map(|i| 1.0 + 0.1 * i as f32).collect();
        let w = Tensor::<B, 4>::from_data(TensorData::new(coeffs, dims), &out.device());
        (out * w).sum()
    }

    #[test]
    fn gradients_match_finite_differences() {
        let device = Default::default();
        let shapes = LevelShapes::new(vec![(2, 3), (2, 2)]).unwrap();
        let value =
            Tensor::<TestAutodiff, 3>::random([2, 10, 2], Distribution::Normal(0.0, 1.0), &device);
        // Interior points away from pixel centres, where the sampling is differentiable.
        let locs: Vec<f32> = vec![0.31, 0.42, 0.57, 0.63, 0.12, 0.81, 0.91, 0.28];
        let loc = Tensor::<TestAutodiff, 4>::from_data(
            TensorData::new(locs.clone(), [2, 1, 2, 2]),
            &device,
        );
        let (value, loc) = (value.require_grad(), loc.require_grad());
        let grads = weighted_sum(value.clone(), loc.clone(), &shapes).backward();
        let value_grad = value
            .grad(&grads)
            .unwrap()
            .to_data()
            .to_vec::<f32>()
            .unwrap();
        let loc_grad = loc.grad(&grads).unwrap().to_data().to_vec::<f32>().unwrap();

        let value = value.inner();
        let loc = loc.inner();
        let f = |v: Tensor<Nd, 3>, l: Tensor<Nd, 4>| {
            f64::from(weighted_sum(v, l, &shapes).into_scalar())
        };
        let eps = 1e-3;
        let bump = |t: &Vec<f32>, i: usize, d: f32| {
            let mut t = t.clone();
            t[i] += d;
            t
        };
        let value_data = value.to_data().to_vec::<f32>().unwrap();
        for (i, &grad) in value_grad.iter().enumerate() {
            let at = |d| {
                Tensor::from_data(
                    TensorData::new(bump(&value_data, i, d), [2, 10, 2]),
                    &device,
                )
            };
            let fd = (f(at(eps), loc.clone()) - f(at(-eps), loc.clone())) / (2.0 * eps as f64);
            assert!((fd - grad as f64).abs() < 1e-2, "value {i}: {fd} vs {grad}");
        }
        for (i, &grad) in loc_grad.iter().enumerate() {
            let at =
                |d| Tensor::from_data(TensorData::new(bump(&locs, i, d), [2, 1, 2, 2]), &device);
            let fd = (f(value.clone(), at(eps)) - f(value.clone(), at(-eps))) / (2.0 * eps as f64);
            assert!(grad.abs() > 1e-3, "location {i} has no gradient");
            assert!(
                (fd - grad as f64).abs() < 2e-2 * fd.abs().max(1.0),
                "location {i}: {fd} vs {grad}"
            );
        }
    }
}
