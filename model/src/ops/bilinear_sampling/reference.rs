//! The bilinear sampling in composed tensor ops: four gathers (`select`) weighted by the
//! bilinear coefficients. It runs and differentiates on every backend; the tests check the fused
//! kernel against it, and wgpu runs it.

use burn::backend::Autodiff;
use burn::prelude::*;

use super::level_starts;

/// Forward sampling (shapes as [`super::BilinearSamplingBackend::bilinear_sample`]).
pub fn forward<B: Backend>(
    value: Tensor<B, 3>,
    loc: Tensor<B, 4>,
    levels: &[(usize, usize)],
) -> Tensor<B, 4> {
    let [n, s, c] = value.dims();
    let [_, m, l, _] = loc.dims();
    let device = loc.device();
    // Constants follow the inputs' float type (NdArray<f64> would otherwise mix in f32).
    let dtype = loc.dtype();
    let (width, height) = extents::<B>(levels, &device);
    let (width, height) = (width.cast(dtype), height.cast(dtype));
    let x = loc.clone().slice(s![.., .., .., 0..1]).reshape([n, m, l]) * width.clone() - 0.5;
    let y = loc.slice(s![.., .., .., 1..2]).reshape([n, m, l]) * height.clone() - 0.5;
    let base = token_base::<B>(n, s, levels, &device);
    let table = value.reshape([n * s, c]);
    let width = width.expand([n, m, l]);
    let height = height.expand([n, m, l]);
    let read = |corner: Corner<B>| {
        let (index, inside) = corner_index(&corner, &width, &height, base.clone());
        let weight = (corner.weight * inside.cast(dtype)).reshape([n, m, l, 1]);
        table.clone().select(0, index).reshape([n, m, l, c]) * weight
    };
    let [c00, c10, c01, c11] = corners(x, y);
    read(c00) + read(c10) + read(c01) + read(c11)
}

/// Gradients `(d value, d loc)` of `Σ grad_out ⊙ forward(value, loc)`, by running [`forward`]
/// under `Autodiff<B>`: the reference the tests check the fused backward against. Not for use
/// inside a backward pass of `Autodiff<B>` itself, whose runtime it would re-enter.
pub fn backward<B: Backend>(
    value: Tensor<B, 3>,
    loc: Tensor<B, 4>,
    levels: &[(usize, usize)],
    grad_out: Tensor<B, 4>,
) -> (Tensor<B, 3>, Tensor<B, 4>) {
    let value = Tensor::<Autodiff<B>, 3>::from_inner(value).require_grad();
    let loc = Tensor::<Autodiff<B>, 4>::from_inner(loc).require_grad();
    let out = forward(value.clone(), loc.clone(), levels);
    let grads = (out * Tensor::from_inner(grad_out)).sum().backward();
    // Both inputs reach the output (values through the gathers, locations through the
    // bilinear weights), so both always have a gradient.
    let d_value = value.grad(&grads).expect("value is an input of the graph");
    let d_loc = loc.grad(&grads).expect("loc is an input of the graph");
    (d_value, d_loc)
}

/// Per-level widths and heights as `[1, 1, L]` float tensors, for broadcasting.
fn extents<B: Backend>(
    levels: &[(usize, usize)],
    device: &B::Device,
) -> (Tensor<B, 3>, Tensor<B, 3>) {
    let column = |f: fn(&(usize, usize)) -> usize| {
        let values: Vec<f32> = levels.iter().map(|s| f(s) as f32).collect();
        Tensor::<B, 1>::from_floats(values.as_slice(), device).reshape([1, 1, levels.len()])
    };
    (column(|s| s.1), column(|s| s.0))
}

/// One of the four neighbours of a sampling location on its level's pixel grid.
struct Corner<B: Backend> {
    /// Pixel column, `[N, M, L]` (whole numbers, possibly outside the map).
    x: Tensor<B, 3>,
    /// Pixel row, like `x`.
    y: Tensor<B, 3>,
    /// Bilinear weight, `[N, M, L]`.
    weight: Tensor<B, 3>,
}

/// The four neighbours of the pixel coordinates `(x, y)`; the weights carry the gradient with
/// respect to the coordinates, the integer positions are constants.
fn corners<B: Backend>(x: Tensor<B, 3>, y: Tensor<B, 3>) -> [Corner<B>; 4] {
    let x0 = x.clone().detach().floor();
    let y0 = y.clone().detach().floor();
    let fx = x - x0.clone();
    let fy = y - y0.clone();
    let (gx, gy) = (fx.clone().neg() + 1.0, fy.clone().neg() + 1.0);
    let (x1, y1) = (x0.clone() + 1.0, y0.clone() + 1.0);
    [
        Corner {
            x: x0.clone(),
            y: y0.clone(),
            weight: gx.clone() * gy.clone(),
        },
        Corner {
            x: x1.clone(),
            y: y0,
            weight: fx.clone() * gy,
        },
        Corner {
            x: x0,
            y: y1.clone(),
            weight: gx * fy.clone(),
        },
        Corner {
            x: x1,
            y: y1,
            weight: fx * fy,
        },
    ]
}

/// Row of each corner in the `[N·S, C]` table (clamped into its level, so always valid) and a
/// 0/1 mask of the corners that lie inside their level.
fn corner_index<B: Backend>(
    corner: &Corner<B>,
    width: &Tensor<B, 3>,
    height: &Tensor<B, 3>,
    base: Tensor<B, 3, Int>,
) -> (Tensor<B, 1, Int>, Tensor<B, 3>) {
    let inside_axis = |p: &Tensor<B, 3>, extent: &Tensor<B, 3>| {
        p.clone()
            .greater_equal_elem(0.0)
            .bool_and(p.clone().lower(extent.clone()))
    };
    let inside = inside_axis(&corner.x, width).bool_and(inside_axis(&corner.y, height));
    let clamp = |p: &Tensor<B, 3>, extent: &Tensor<B, 3>| {
        p.clone().clamp_min(0.0).min_pair(extent.clone() - 1.0)
    };
    // Pixel indices within a level stay far below 2^24, so the float arithmetic is exact.
    let local = clamp(&corner.y, height) * width.clone() + clamp(&corner.x, width);
    let index = base + local.int();
    let count = index.shape().num_elements();
    (index.reshape([count]), inside.float())
}

/// `n·S + start_l`, the table row of the first token of level `l` of map `n`, as `[N, 1, L]`.
fn token_base<B: Backend>(
    n: usize,
    s: usize,
    levels: &[(usize, usize)],
    device: &B::Device,
) -> Tensor<B, 3, Int> {
    let maps = Tensor::<B, 1, Int>::arange(0..n as i64, device).reshape([n, 1, 1]) * s as i64;
    let starts: Vec<i64> = level_starts(levels).iter().map(|&v| v as i64).collect();
    let starts = Tensor::<B, 1, Int>::from_ints(starts.as_slice(), device);
    maps + starts.reshape([1, 1, levels.len()])
}
