//! `BilinearSampling`: reading flattened multi-level feature maps at fractional locations, the
//! inner loop of multi-scale deformable attention (Zhu et al., "Deformable DETR", 2021, Eq. 3)
//! and of the modulated deformable convolution of the DynamicSSM block.
//!
//! Semantics are those of PyTorch's `grid_sample(…, mode="bilinear", padding_mode="zeros",
//! align_corners=False)` on the grid `2·u − 1`: the location `u ∈ [0, 1]` on a level of width
//! `W` is the pixel coordinate `u·W − 0.5`, and corners outside the level contribute zero.
//! For sample `m` of map `n` on level `l` at pixel `(x, y)`, with `x₀ = ⌊x⌋`, `f = x − x₀`,
//! `y₀ = ⌊y⌋`, `g = y − y₀`:
//!
//! ```text
//! out[n, m, l] = (1−f)(1−g)·v(x₀, y₀) + f(1−g)·v(x₀+1, y₀) + (1−f)g·v(x₀, y₀+1) + fg·v(x₀+1, y₀+1)
//! ```
//!
//! The op is a backend extension, [`BilinearSamplingBackend`], laid out like the selective
//! scan:
//! - NdArray and Flex run one fused CPU kernel ([`cpu`]) and its hand-written backward;
//! - `Autodiff<B>` records the op as one graph node ([`autodiff`]);
//! - Burn's CubeCL backends (wgpu, CUDA) run CubeCL kernels for the forward and both gradients
//!   ([`cube`], behind the `wgpu` or `cuda` feature): nothing goes to the host;
//! - [`reference`] is the composed-tensor-op definition the tests check against.
//!
//! Composed of gathers, the sampling costs dozens of small tensor ops per call and a scatter
//! per gather in the backward pass; fused, it is one pass over the samples.

pub mod autodiff;
pub mod cpu;
#[cfg(feature = "cube")]
pub mod cube;
pub mod reference;

use burn::tensor::ops::FloatTensor;
use burn::tensor::{Tensor, TensorPrimitive, backend::Backend};

/// A backend that can run the bilinear sampling.
///
/// Callers use `sample_levels` of the transformer, which checks the shapes first;
/// implementations may assume `value` is `[N, S, C]` with `S` the total size of `levels`, and
/// `loc` is `[N, M, L, 2]` with `L = levels.len()`.
pub trait BilinearSamplingBackend: Backend {
    /// Samples: returns `[N, M, L, C]`.
    fn bilinear_sample(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
    ) -> FloatTensor<Self>;

    /// Gradients `(d value, d loc)` of a loss given its gradient `grad_out` with respect to the
    /// samples. The integer corner positions are constants, so the location gradient is that of
    /// the bilinear weights (zero where every corner is outside).
    fn bilinear_sample_backward(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
}

/// Runs the op on tensors (shapes as [`BilinearSamplingBackend::bilinear_sample`]).
pub(crate) fn bilinear_sample<B: BilinearSamplingBackend>(
    value: Tensor<B, 3>,
    loc: Tensor<B, 4>,
    levels: &[(usize, usize)],
) -> Tensor<B, 4> {
    let out = B::bilinear_sample(
        value.into_primitive().tensor(),
        loc.into_primitive().tensor(),
        levels,
    );
    Tensor::from_primitive(TensorPrimitive::Float(out))
}

/// Index of each level's first token in the flattened sequence.
pub(crate) fn level_starts(levels: &[(usize, usize)]) -> Vec<usize> {
    levels
        .iter()
        .scan(0, |total, &(h, w)| {
            let start = *total;
            *total += h * w;
            Some(start)
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests_support {
    pub(crate) use crate::ops::selective_scan::tests_support::{assert_close, tensor, uniform};
    use burn::tensor::{Tensor, backend::Backend};

    /// Levels of the tests: several sizes, including a 1×1 level.
    pub(crate) const LEVELS: [(usize, usize); 3] = [(3, 5), (2, 2), (1, 1)];

    /// Random values `[N, S, C]` and locations `[N, M, L, 2]`, some of them outside the unit
    /// square so the zero padding is exercised.
    pub(crate) fn problem<B: Backend>(
        n: usize,
        m: usize,
        c: usize,
        seed: u64,
    ) -> (Tensor<B, 3>, Tensor<B, 4>) {
        let s: usize = LEVELS.iter().map(|(h, w)| h * w).sum();
        let l = LEVELS.len();
        let value = tensor(uniform(seed, n * s * c, -1.0, 1.0), [n, s, c]);
        let loc = tensor(uniform(seed + 1, n * m * l * 2, -0.2, 1.2), [n, m, l, 2]);
        (value, loc)
    }

    /// Wraps a backend primitive.
    pub(crate) fn wrap<B: Backend, const R: usize>(
        p: burn::tensor::ops::FloatTensor<B>,
    ) -> Tensor<B, R> {
        Tensor::from_primitive(burn::tensor::TensorPrimitive::Float(p))
    }
}
