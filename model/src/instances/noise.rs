//! Training noise drawn on the host from a seed.
//!
//! Burn's backends keep one random generator per process, so clips trained at the same time on
//! several devices (or threads) would interleave its draws, and a clip's noise would depend on
//! timing. The denoising and FlexiTrack noise come from a seeded host generator instead: a
//! clip's noise is then fixed by its seed alone.

use burn::prelude::*;

/// A tensor of `shape` filled by `draw`, in row-major order.
pub(crate) fn host_noise<B: Backend, const D: usize>(
    shape: [usize; D],
    device: &B::Device,
    mut draw: impl FnMut() -> f64,
) -> Tensor<B, D> {
    let values: Vec<f32> = (0..shape.iter().product()).map(|_| draw() as f32).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}
