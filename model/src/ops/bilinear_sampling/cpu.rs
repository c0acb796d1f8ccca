//! The fused CPU bilinear sampling, shared by the NdArray and Flex backends.
//!
//! Values and locations are copied once into contiguous host vectors; each map `n` is then one
//! rayon task that walks its samples, computing the four corners once per sample and reading
//! (forward) or accumulating into (backward) `C` adjacent channels per corner. A map's value
//! gradient is written only by its own task, so the scatter needs no synchronisation.

use burn::backend::{Flex, NdArray};
use burn::tensor::ops::FloatTensor;
use burn::tensor::{DType, Element, TensorData, TensorMetadata, backend::Backend};
use num_traits::Float;
use rayon::prelude::*;

use super::{BilinearSamplingBackend, level_starts};
use crate::ops::host::read;

/// Implements the op for a host backend with the fused kernel.
macro_rules! fused_on_host {
    ($($backend:ty),*) => {$(
        impl BilinearSamplingBackend for $backend {
            fn bilinear_sample(
                value: FloatTensor<Self>,
                loc: FloatTensor<Self>,
                levels: &[(usize, usize)],
            ) -> FloatTensor<Self> {
                forward::<Self>(value, loc, levels)
            }

            fn bilinear_sample_backward(
                value: FloatTensor<Self>,
                loc: FloatTensor<Self>,
                levels: &[(usize, usize)],
                grad_out: FloatTensor<Self>,
            ) -> (FloatTensor<Self>, FloatTensor<Self>) {
                backward::<Self>(value, loc, levels, grad_out)
            }
        }
    )*};
}

fused_on_host!(NdArray<f32>, NdArray<f64>, Flex);

/// Element types the kernel computes in.
trait SampleFloat: Float + Element + Send + Sync {}

impl<F: Float + Element + Send + Sync> SampleFloat for F {}

/// Problem sizes, read from the tensors' shapes.
#[derive(Debug, Clone, Copy)]
struct Dims {
    maps: usize,
    tokens: usize,
    channels: usize,
    samples: usize,
    levels: usize,
}

impl Dims {
    fn of<B: Backend>(value: &FloatTensor<B>, loc: &FloatTensor<B>) -> Self {
        let v = value.shape().to_vec();
        let l = loc.shape().to_vec();
        Dims {
            maps: v[0],
            tokens: v[1],
            channels: v[2],
            samples: l[1],
            levels: l[2],
        }
    }
}

/// Fused forward on any backend whose tensors can be read on the host.
pub fn forward<B: Backend>(
    value: FloatTensor<B>,
    loc: FloatTensor<B>,
    levels: &[(usize, usize)],
) -> FloatTensor<B> {
    fn run<B: Backend, F: SampleFloat>(
        value: FloatTensor<B>,
        loc: FloatTensor<B>,
        levels: &[(usize, usize)],
        d: Dims,
    ) -> TensorData {
        let out = forward_host::<F>(&read::<B, F>(value), &read::<B, F>(loc), levels, d);
        TensorData::new(out, [d.maps, d.samples, d.levels, d.channels])
    }
    let device = B::float_device(&value);
    let d = Dims::of::<B>(&value, &loc);
    let data = match value.dtype() {
        DType::F64 => run::<B, f64>(value, loc, levels, d),
        _ => run::<B, f32>(value, loc, levels, d),
    };
    B::float_from_data(data, &device)
}

/// Fused backward on any backend whose tensors can be read on the host.
pub fn backward<B: Backend>(
    value: FloatTensor<B>,
    loc: FloatTensor<B>,
    levels: &[(usize, usize)],
    grad_out: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>) {
    fn run<B: Backend, F: SampleFloat>(
        value: FloatTensor<B>,
        loc: FloatTensor<B>,
        levels: &[(usize, usize)],
        grad_out: FloatTensor<B>,
        d: Dims,
    ) -> (TensorData, TensorData) {
        let (v, l) = backward_host::<F>(
            &read::<B, F>(value),
            &read::<B, F>(loc),
            levels,
            &read::<B, F>(grad_out),
            d,
        );
        (
            TensorData::new(v, [d.maps, d.tokens, d.channels]),
            TensorData::new(l, [d.maps, d.samples, d.levels, 2]),
        )
    }
    let device = B::float_device(&value);
    let d = Dims::of::<B>(&value, &loc);
    let (d_value, d_loc) = match value.dtype() {
        DType::F64 => run::<B, f64>(value, loc, levels, grad_out, d),
        _ => run::<B, f32>(value, loc, levels, grad_out, d),
    };
    (
        B::float_from_data(d_value, &device),
        B::float_from_data(d_loc, &device),
    )
}

/// The bilinear footprint of one sample: up to four in-level token rows with their weights,
/// and the two coordinate differences the location gradient needs.
struct Footprint<F> {
    /// `(row, weight, corner)` of the corners inside the level; corner `k` is
    /// `(x₀ + k % 2, y₀ + k / 2)`.
    taps: [(usize, F, usize); 4],
    count: usize,
    /// Fractional parts `(f, g)` of the pixel coordinates.
    frac: (F, F),
    /// `(W, H)` of the level: d(pixel)/d(location).
    scale: (F, F),
}

impl<F: SampleFloat> Footprint<F> {
    fn new(x: F, y: F, (h, w): (usize, usize), start: usize) -> Self {
        let half = F::from(0.5).unwrap_or_else(F::zero);
        let (wf, hf) = (
            F::from(w).unwrap_or_else(F::zero),
            F::from(h).unwrap_or_else(F::zero),
        );
        let (px, py) = (x * wf - half, y * hf - half);
        let (x0, y0) = (px.floor(), py.floor());
        let (f, g) = (px - x0, py - y0);
        let one = F::one();
        let weights = [(one - f) * (one - g), f * (one - g), (one - f) * g, f * g];
        let mut taps = [(0, F::zero(), 0); 4];
        let mut count = 0;
        for (k, &weight) in weights.iter().enumerate() {
            let cx = x0 + F::from(k % 2).unwrap_or_else(F::zero);
            let cy = y0 + F::from(k / 2).unwrap_or_else(F::zero);
            // Comparisons are false for NaN, so a non-finite location reads nothing.
            let inside = cx >= F::zero() && cx < wf && cy >= F::zero() && cy < hf;
            if inside {
                let index = |p: F| num_traits::ToPrimitive::to_usize(&p).unwrap_or(0);
                let (cx, cy) = (index(cx), index(cy));
                taps[count] = (start + cy * w + cx, weight, k);
                count += 1;
            }
        }
        Footprint {
            taps,
            count,
            frac: (f, g),
            scale: (wf, hf),
        }
    }

    fn taps(&self) -> &[(usize, F, usize)] {
        &self.taps[..self.count]
    }

    /// `(∂w_k/∂x, ∂w_k/∂y)` of corner `k`'s weight with respect to the location.
    fn weight_grad(&self, k: usize) -> (F, F) {
        let one = F::one();
        let (f, g) = self.frac;
        let (dx, dy) = match k {
            0 => (-(one - g), -(one - f)),
            1 => (one - g, -f),
            2 => (-g, one - f),
            _ => (g, f),
        };
        (dx * self.scale.0, dy * self.scale.1)
    }
}

/// Calls `visit(sample·L + level, footprint)` for every sample of map `n`, in order.
fn for_each_sample<F: SampleFloat>(
    loc: &[F],
    levels: &[(usize, usize)],
    starts: &[usize],
    d: Dims,
    n: usize,
    mut visit: impl FnMut(usize, Footprint<F>),
) {
    for ml in 0..d.samples * d.levels {
        let at = (n * d.samples * d.levels + ml) * 2;
        let l = ml % d.levels;
        visit(
            ml,
            Footprint::new(loc[at], loc[at + 1], levels[l], starts[l]),
        );
    }
}

fn forward_host<F: SampleFloat>(
    value: &[F],
    loc: &[F],
    levels: &[(usize, usize)],
    d: Dims,
) -> Vec<F> {
    let starts = level_starts(levels);
    let c = d.channels;
    let mut out = vec![F::zero(); d.maps * d.samples * d.levels * c];
    out.par_chunks_mut((d.samples * d.levels * c).max(1))
        .enumerate()
        .for_each(|(n, out)| {
            let map = &value[n * d.tokens * c..(n + 1) * d.tokens * c];
            for_each_sample(loc, levels, &starts, d, n, |ml, fp| {
                let dst = &mut out[ml * c..(ml + 1) * c];
                for &(row, weight, _) in fp.taps() {
                    for (o, &v) in dst.iter_mut().zip(&map[row * c..(row + 1) * c]) {
                        *o = *o + weight * v;
                    }
                }
            });
        });
    out
}

fn backward_host<F: SampleFloat>(
    value: &[F],
    loc: &[F],
    levels: &[(usize, usize)],
    grad_out: &[F],
    d: Dims,
) -> (Vec<F>, Vec<F>) {
    let starts = level_starts(levels);
    let c = d.channels;
    let per_map = d.samples * d.levels;
    let mut d_value = vec![F::zero(); d.maps * d.tokens * c];
    let mut d_loc = vec![F::zero(); d.maps * per_map * 2];
    d_value
        .par_chunks_mut((d.tokens * c).max(1))
        .zip(d_loc.par_chunks_mut((per_map * 2).max(1)))
        .enumerate()
        .for_each(|(n, (dv, dl))| {
            let map = &value[n * d.tokens * c..(n + 1) * d.tokens * c];
            let go = &grad_out[n * per_map * c..(n + 1) * per_map * c];
            for_each_sample(loc, levels, &starts, d, n, |ml, fp| {
                let g = &go[ml * c..(ml + 1) * c];
                let (mut gx, mut gy) = (F::zero(), F::zero());
                for &(row, weight, k) in fp.taps() {
                    let v = &map[row * c..(row + 1) * c];
                    // ⟨grad_out, v_k⟩ drives the location; weight·grad_out goes to v_k.
                    let mut dot = F::zero();
                    for ((acc, &gc), &vc) in dv[row * c..(row + 1) * c].iter_mut().zip(g).zip(v) {
                        *acc = *acc + weight * gc;
                        dot = dot + gc * vc;
                    }
                    let (wx, wy) = fp.weight_grad(k);
                    gx = gx + wx * dot;
                    gy = gy + wy * dot;
                }
                dl[ml * 2] = gx;
                dl[ml * 2 + 1] = gy;
            });
        });
    (d_value, d_loc)
}

#[cfg(test)]
mod tests {
    use super::super::tests_support::{LEVELS, assert_close, problem, tensor, uniform, wrap};
    use super::super::{BilinearSamplingBackend, bilinear_sample, reference};
    use burn::backend::{Flex, NdArray};
    use burn::tensor::Tensor;
    use burn::tensor::backend::Backend;

    /// f32: the composed reference creates tensors with the device's default float type, and
    /// NdArray<f32> and NdArray<f64> share one device whose defaults the first tensor fixes.
    type B = NdArray;

    /// `(N, M, C)`: single elements, odd sizes, several maps.
    const SIZES: [(usize, usize, usize); 3] = [(1, 1, 1), (2, 7, 3), (4, 33, 16)];

    #[test]
    fn forward_matches_the_composed_reference() {
        for (seed, (n, m, c)) in SIZES.into_iter().enumerate() {
            let (value, loc) = problem::<B>(n, m, c, seed as u64);
            let fused = bilinear_sample(value.clone(), loc.clone(), &LEVELS);
            let composed = reference::forward(value, loc, &LEVELS);
            assert_close(
                fused,
                composed,
                1e-5,
                &format!("forward at {:?}", (n, m, c)),
            );
        }
    }

    #[test]
    fn backward_matches_the_composed_reference() {
        for (seed, (n, m, c)) in SIZES.into_iter().enumerate() {
            let (value, loc) = problem::<B>(n, m, c, 10 + seed as u64);
            let dims = [n, m, LEVELS.len(), c];
            let go: Tensor<B, 4> = tensor(uniform(99, dims.iter().product(), -1.0, 1.0), dims);
            let (dv, dl) = B::bilinear_sample_backward(
                value.clone().into_primitive().tensor(),
                loc.clone().into_primitive().tensor(),
                &LEVELS,
                go.clone().into_primitive().tensor(),
            );
            let (rv, rl) = reference::backward(value, loc, &LEVELS, go);
            let at = format!("{:?}", (n, m, c));
            assert_close(wrap::<B, 3>(dv), rv, 1e-5, &format!("d value at {at}"));
            assert_close(wrap::<B, 4>(dl), rl, 1e-5, &format!("d loc at {at}"));
        }
    }

    type Exact = NdArray<f64>;

    fn back<Other: Backend>(t: Tensor<Other, 4>) -> Tensor<Exact, 4> {
        tensor(t.to_data().iter::<f64>().collect(), t.dims())
    }

    #[test]
    fn flex_and_f32_agree_with_f64() {
        let (value, loc) = problem::<Exact>(2, 9, 5, 3);
        let exact = bilinear_sample(value.clone(), loc.clone(), &LEVELS);
        let flex = bilinear_sample(
            Tensor::<Flex, 3>::from_data(value.to_data().convert::<f32>(), &Default::default()),
            Tensor::<Flex, 4>::from_data(loc.to_data().convert::<f32>(), &Default::default()),
            &LEVELS,
        );
        let single = bilinear_sample(
            Tensor::<NdArray, 3>::from_data(value.to_data().convert::<f32>(), &Default::default()),
            Tensor::<NdArray, 4>::from_data(loc.to_data().convert::<f32>(), &Default::default()),
            &LEVELS,
        );
        let (flex, single) = (back(flex), back(single));
        assert_close(flex, exact.clone(), 1e-5, "flex");
        assert_close(single, exact, 1e-5, "f32");
    }
}
