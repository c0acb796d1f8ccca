//! The bilinear sampling as CubeCL kernels, for every Burn `CubeBackend` runtime (wgpu, CUDA).
//!
//! - Forward: one invocation per output element `(n, m, l, c)`; adjacent invocations read
//!   adjacent channels of the same corner rows.
//! - Value gradient: one invocation per `(n, m, l, c)` scatters its four weighted corner
//!   contributions into `d value` with an atomic add (native float add where the device
//!   reports it, a compare-and-swap loop on the `u32` bits otherwise; see
//!   [`crate::ops::atomic`]).
//! - Location gradient: one invocation per sample `(n, m, l)`, computed directly as
//!   `Σ_k ∂w_k/∂loc · ⟨grad_out, v_k⟩` over the corners inside the level.
//!
//! Semantics are those of [`super::cpu`] (PyTorch's `grid_sample`, zeros padding,
//! `align_corners = False`). Plain `CubeBackend` and not `Fusion`: see
//! [`crate::ops::selective_scan::cube`].

use burn::tensor::ops::FloatTensor;
use burn::tensor::{DType, Shape};
use burn_cubecl::kernel::{cast, into_contiguous};
use burn_cubecl::ops::numeric::{empty_device_contiguous_dtype, zeros_client};
use burn_cubecl::tensor::CubeTensor;
use burn_cubecl::{BoolElement, CubeBackend, CubeRuntime, FloatElement, IntElement};
use cubecl::prelude::*;

use super::{BilinearSamplingBackend, level_starts};
use crate::ops::atomic::{AtomicAccumulate, CasAdd, NativeAdd, supports_f32_atomic_add};
pub use crate::ops::selective_scan::cube::Scatter;

/// Invocations per cube of the sampling kernels.
const CUBE: u32 = 128;

/// The bilinear footprint of one sample on its level.
#[derive(CubeType)]
struct Footprint<F: Float> {
    /// Integer corner `(x₀, y₀)`, as floats.
    x0: F,
    y0: F,
    /// Fractional parts.
    fx: F,
    fy: F,
    /// Level width and height.
    w: F,
    h: F,
}

#[cube]
fn footprint<F: Float>(loc: &Array<F>, sample: usize, w: u32, h: u32) -> Footprint<F> {
    let wf = F::cast_from(w);
    let hf = F::cast_from(h);
    let px = loc[sample * 2] * wf - F::new(0.5);
    let py = loc[sample * 2 + 1] * hf - F::new(0.5);
    let x0 = px.floor();
    let y0 = py.floor();
    Footprint::<F> {
        x0,
        y0,
        fx: px - x0,
        fy: py - y0,
        w: wf,
        h: hf,
    }
}

/// Corner `k` (`(x₀ + k % 2, y₀ + k / 2)`): whether it is inside, its token row in the level
/// (0 when outside), and its bilinear weight.
#[cube]
fn corner<F: Float>(fp: &Footprint<F>, k: u32, w: u32) -> (bool, usize, F) {
    let kx = k % 2;
    let ky = k / 2;
    let cx = fp.x0 + F::cast_from(kx);
    let cy = fp.y0 + F::cast_from(ky);
    // Comparisons are false for NaN: a non-finite location reads nothing.
    let inside = cx >= F::new(0.0) && cx < fp.w && cy >= F::new(0.0) && cy < fp.h;
    let cx = select(inside, cx, F::new(0.0));
    let cy = select(inside, cy, F::new(0.0));
    let row = usize::cast_from(cy) * w as usize + usize::cast_from(cx);
    let wx = select(kx == 1, fp.fx, F::new(1.0) - fp.fx);
    let wy = select(ky == 1, fp.fy, F::new(1.0) - fp.fy);
    (inside, row, wx * wy)
}

/// Problem sizes.
#[derive(CubeLaunch, CubeType, Clone, Copy)]
struct Dims {
    /// Maps `N`.
    maps: usize,
    /// Tokens per map `S`.
    tokens: usize,
    /// Channels `C`.
    channels: usize,
    /// Samples per level `M`.
    samples: usize,
    /// Levels `L`.
    levels: usize,
}

/// `levels`: per level `[h, w, start]`.
#[cube(launch)]
fn sample_forward_kernel<F: Float>(
    value: &Array<F>,
    loc: &Array<F>,
    levels: &Array<u32>,
    out: &mut Array<F>,
    dims: Dims,
    #[define(F)] _dtype: StorageType,
) {
    let pos = ABSOLUTE_POS;
    if pos >= out.len() {
        terminate!();
    }
    let c = pos % dims.channels;
    let sample = pos / dims.channels; // (n·M + m)·L + l
    let l = sample % dims.levels;
    let n = sample / (dims.levels * dims.samples);
    let h = levels[l * 3];
    let w = levels[l * 3 + 1];
    let start = levels[l * 3 + 2] as usize;
    let fp = footprint::<F>(loc, sample, w, h);
    let base = n * dims.tokens;
    let mut acc = F::new(0.0);
    #[unroll]
    for k in 0..4u32 {
        let (inside, row, weight) = corner::<F>(&fp, k, w);
        if inside {
            acc += weight * value[(base + start + row) * dims.channels + c];
        }
    }
    out[pos] = acc;
}

#[cube(launch)]
fn value_grad_kernel<F: Float, A: AtomicAccumulate>(
    loc: &Array<F>,
    levels: &Array<u32>,
    grad_out: &Array<F>,
    d_value: &mut Array<Atomic<A::Store>>,
    dims: Dims,
    #[define(F)] _dtype: StorageType,
) {
    let pos = ABSOLUTE_POS;
    if pos >= grad_out.len() {
        terminate!();
    }
    let c = pos % dims.channels;
    let sample = pos / dims.channels;
    let l = sample % dims.levels;
    let n = sample / (dims.levels * dims.samples);
    let h = levels[l * 3];
    let w = levels[l * 3 + 1];
    let start = levels[l * 3 + 2] as usize;
    let fp = footprint::<F>(loc, sample, w, h);
    let g = grad_out[pos];
    let base = n * dims.tokens;
    #[unroll]
    for k in 0..4u32 {
        let (inside, row, weight) = corner::<F>(&fp, k, w);
        if inside {
            let at = (base + start + row) * dims.channels + c;
            A::add(&mut d_value[at], f32::cast_from(weight * g));
        }
    }
}

#[cube(launch)]
fn loc_grad_kernel<F: Float>(
    value: &Array<F>,
    loc: &Array<F>,
    levels: &Array<u32>,
    grad_out: &Array<F>,
    d_loc: &mut Array<F>,
    dims: Dims,
    #[define(F)] _dtype: StorageType,
) {
    let sample = ABSOLUTE_POS;
    if sample >= dims.maps * dims.samples * dims.levels {
        terminate!();
    }
    let l = sample % dims.levels;
    let n = sample / (dims.levels * dims.samples);
    let h = levels[l * 3];
    let w = levels[l * 3 + 1];
    let start = levels[l * 3 + 2] as usize;
    let fp = footprint::<F>(loc, sample, w, h);
    let base = n * dims.tokens;
    let go = sample * dims.channels;
    let mut gx = F::new(0.0);
    let mut gy = F::new(0.0);
    #[unroll]
    for k in 0..4u32 {
        let (inside, row, _weight) = corner::<F>(&fp, k, w);
        if inside {
            let at = (base + start + row) * dims.channels;
            let mut dot = F::new(0.0);
            for c in 0..dims.channels {
                dot += grad_out[go + c] * value[at + c];
            }
            // ∂w_k/∂x = ±(y weight)·W, ∂w_k/∂y = ±(x weight)·H.
            let kx = k % 2;
            let ky = k / 2;
            let wx = select(kx == 1, fp.fx, F::new(1.0) - fp.fx);
            let wy = select(ky == 1, fp.fy, F::new(1.0) - fp.fy);
            let sx = select(kx == 1, F::new(1.0), F::new(-1.0));
            let sy = select(ky == 1, F::new(1.0), F::new(-1.0));
            gx += sx * wy * fp.w * dot;
            gy += sy * wx * fp.h * dot;
        }
    }
    d_loc[sample * 2] = gx;
    d_loc[sample * 2 + 1] = gy;
}

fn dims_of<R: CubeRuntime>(value: &CubeTensor<R>, loc: &CubeTensor<R>) -> (Dims, [usize; 5]) {
    let v = value.meta.shape().to_vec();
    let l = loc.meta.shape().to_vec();
    let d = [v[0], v[1], v[2], l[1], l[2]];
    (
        Dims {
            maps: d[0],
            tokens: d[1],
            channels: d[2],
            samples: d[3],
            levels: d[4],
        },
        d,
    )
}

fn launch_dims<R: Runtime>(d: [usize; 5]) -> DimsLaunch<R> {
    DimsLaunch::new(d[0], d[1], d[2], d[3], d[4])
}

/// `[h, w, start]` per level, on the device.
fn level_table<R: CubeRuntime>(like: &CubeTensor<R>, levels: &[(usize, usize)]) -> ArrayArg<R> {
    let table: Vec<u32> = levels
        .iter()
        .zip(level_starts(levels))
        .flat_map(|(&(h, w), start)| [h as u32, w as u32, start as u32])
        .collect();
    let handle = like.client.create_from_slice(u32::as_bytes(&table));
    // SAFETY: the handle holds exactly `table.len()` u32 values.
    unsafe { ArrayArg::from_raw_parts(handle, table.len()) }
}

fn count(elements: usize) -> CubeCount {
    CubeCount::new_1d(elements.div_ceil(CUBE as usize).max(1) as u32)
}

/// The CubeCL forward: `[N, M, L, C]`.
pub fn forward<R: CubeRuntime>(
    value: CubeTensor<R>,
    loc: CubeTensor<R>,
    levels: &[(usize, usize)],
) -> CubeTensor<R> {
    let (value, loc) = (into_contiguous(value), into_contiguous(loc));
    let (_, d) = dims_of(&value, &loc);
    let dtype = value.dtype;
    let out = empty_device_contiguous_dtype(
        value.client.clone(),
        value.device.clone(),
        Shape::from(vec![d[0], d[3], d[4], d[2]]),
        dtype,
    );
    let client = value.client.clone();
    let table = level_table(&value, levels);
    sample_forward_kernel::launch::<R>(
        &client,
        count(d[0] * d[3] * d[4] * d[2]),
        CubeDim::new_1d(CUBE),
        value.into_array_arg(),
        loc.into_array_arg(),
        table,
        out.clone().into_array_arg(),
        launch_dims(d),
        dtype.into(),
    );
    out
}

/// The CubeCL backward: `(d value, d loc)`.
pub fn backward<R: CubeRuntime>(
    value: CubeTensor<R>,
    loc: CubeTensor<R>,
    levels: &[(usize, usize)],
    grad_out: CubeTensor<R>,
    scatter: Scatter,
) -> (CubeTensor<R>, CubeTensor<R>) {
    let (value, loc, grad_out) = (
        into_contiguous(value),
        into_contiguous(loc),
        into_contiguous(grad_out),
    );
    let (_, d) = dims_of(&value, &loc);
    let dtype = value.dtype;
    let client = value.client.clone();
    let elements = d[0] * d[1] * d[2];
    // 1-D zeros are contiguous; viewed as `[N, S, C]` after the scatter.
    let flat = zeros_client(
        client.clone(),
        value.device.clone(),
        Shape::from(vec![elements]),
        DType::F32,
    );
    let d_value = CubeTensor::new_contiguous(
        flat.client.clone(),
        flat.device.clone(),
        Shape::from(vec![d[0], d[1], d[2]]),
        flat.handle.clone(),
        DType::F32,
    );
    let d_loc = empty_device_contiguous_dtype(
        client.clone(),
        value.device.clone(),
        Shape::from(vec![d[0], d[3], d[4], 2]),
        dtype,
    );
    let native = scatter == Scatter::Auto && supports_f32_atomic_add(&client);
    let launch = if native {
        value_grad_kernel::launch::<NativeAdd, R>
    } else {
        value_grad_kernel::launch::<CasAdd, R>
    };
    launch(
        &client,
        count(d[0] * d[3] * d[4] * d[2]),
        CubeDim::new_1d(CUBE),
        loc.clone().into_array_arg(),
        level_table(&value, levels),
        grad_out.clone().into_array_arg(),
        d_value.clone().into_array_arg(),
        launch_dims(d),
        dtype.into(),
    );
    loc_grad_kernel::launch::<R>(
        &client,
        count(d[0] * d[3] * d[4]),
        CubeDim::new_1d(CUBE),
        value.into_array_arg(),
        loc.into_array_arg(),
        level_table(&d_loc, levels),
        grad_out.into_array_arg(),
        d_loc.clone().into_array_arg(),
        launch_dims(d),
        dtype.into(),
    );
    let d_value = if dtype == DType::F32 {
        d_value
    } else {
        cast(d_value, dtype)
    };
    (d_value, d_loc)
}

impl<R: CubeRuntime, F: FloatElement, I: IntElement, BT: BoolElement> BilinearSamplingBackend
    for CubeBackend<R, F, I, BT>
{
    fn bilinear_sample(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
    ) -> FloatTensor<Self> {
        forward(value, loc, levels)
    }

    fn bilinear_sample_backward(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        backward(value, loc, levels, grad_out, Scatter::Auto)
    }
}

#[cfg(all(test, feature = "wgpu"))]
mod tests {
    use super::super::tests_support::{assert_close, tensor, uniform};
    use super::super::{BilinearSamplingBackend, bilinear_sample};
    use super::{Scatter, backward};
    use burn::backend::wgpu::WgpuRuntime;
    use burn::backend::{Autodiff, NdArray, Wgpu};
    use burn::tensor::Tensor;
    use burn::tensor::backend::Backend;

    fn on_ndarray<Bk: Backend, const R: usize>(t: Tensor<Bk, R>) -> Tensor<NdArray, R> {
        tensor(t.to_data().iter::<f64>().collect(), t.dims())
    }

    /// Locations: random ones in and around the unit square, and special ones on every sample
    /// index modulo 8: the border (0 and 1), pixel centres of the border pixels, far outside,
    /// and exactly one corner outside.
    fn locations(count: usize, seed: u64, levels: &[(usize, usize)]) -> Vec<f64> {
        let mut v = uniform(seed, count * 2, -0.2, 1.2);
        let (h, w) = levels[0];
        let special = [
            (0.0, 0.0),
            (1.0, 1.0),
            (0.5 / w as f64, 0.5 / h as f64),
            (1.0 - 0.5 / w as f64, 1.0 - 0.5 / h as f64),
            (-3.0, 0.5),
            (0.5, 7.0),
            (-0.25 / w as f64, 0.5),
        ];
        for (i, pair) in v.chunks_exact_mut(2).enumerate() {
            if let Some(&(x, y)) = special.get(i % 8) {
                pair[0] = x;
                pair[1] = y;
            }
        }
        v
    }

    fn check(n: usize, m: usize, c: usize, levels: &[(usize, usize)], seed: u64) {
        let s: usize = levels.iter().map(|(h, w)| h * w).sum();
        let l = levels.len();
        let values = uniform(seed, n * s * c, -1.0, 1.0);
        let locs = locations(n * m * l, seed + 1, levels);
        let go = uniform(seed + 2, n * m * l * c, -1.0, 1.0);
        let at = format!("(N, M, C, levels) = {:?}", (n, m, c, levels));

        type G = Autodiff<Wgpu>;
        type C = Autodiff<NdArray>;
        let gv: Tensor<G, 3> = tensor::<G, 3>(values.clone(), [n, s, c]).require_grad();
        let gl: Tensor<G, 4> = tensor::<G, 4>(locs.clone(), [n, m, l, 2]).require_grad();
        let cv: Tensor<C, 3> = tensor::<C, 3>(values, [n, s, c]).require_grad();
        let cl: Tensor<C, 4> = tensor::<C, 4>(locs, [n, m, l, 2]).require_grad();
        let go_g: Tensor<G, 4> = tensor(go.clone(), [n, m, l, c]);
        let go_c: Tensor<C, 4> = tensor(go, [n, m, l, c]);
        let out_g = bilinear_sample(gv.clone(), gl.clone(), levels);
        let out_c = bilinear_sample(cv.clone(), cl.clone(), levels);
        assert_close(
            on_ndarray(out_g.clone()),
            on_ndarray(out_c.clone()),
            1e-4,
            &format!("samples at {at}"),
        );
        let gg = (out_g * go_g).sum().backward();
        let cg = (out_c * go_c).sum().backward();
        assert_close(
            on_ndarray(gv.grad(&gg).unwrap()),
            on_ndarray(cv.grad(&cg).unwrap()),
            1e-4,
            &format!("d value at {at}"),
        );
        assert_close(
            on_ndarray(gl.grad(&gg).unwrap()),
            on_ndarray(cl.grad(&cg).unwrap()),
            1e-4,
            &format!("d loc at {at}"),
        );
    }

    /// Deformable attention: maps = batch · heads, samples = queries · points, four levels of
    /// a feature pyramid (down to 1×1), head width 8.
    #[test]
    fn deformable_attention_shapes_match_the_cpu_kernel() {
        check(2 * 4, 6 * 4, 8, &[(6, 20), (3, 10), (2, 5), (1, 1)], 1);
        check(3, 5, 1, &[(2, 3)], 2);
    }

    /// Deformable convolution of the DynamicSSM: one level (the map), maps = batch, samples =
    /// pixels · 9 taps, all channels.
    #[test]
    fn deformable_convolution_shapes_match_the_cpu_kernel() {
        let (h, w) = (5, 7);
        check(2, h * w * 9, 6, &[(h, w)], 3);
    }

    /// The compare-and-swap scatter (what a device without float atomics runs) gives the CPU
    /// kernel's value gradient too.
    #[test]
    fn compare_and_swap_fallback_matches() {
        let levels = [(4, 6), (2, 3)];
        let (n, m, c) = (2, 40, 5);
        let s = 24 + 6;
        let values = uniform(7, n * s * c, -1.0, 1.0);
        let locs = locations(n * m * 2, 8, &levels);
        let go = uniform(9, n * m * 2 * c, -1.0, 1.0);
        let (dv, dl) = backward::<WgpuRuntime>(
            tensor::<Wgpu, 3>(values.clone(), [n, s, c])
                .into_primitive()
                .tensor(),
            tensor::<Wgpu, 4>(locs.clone(), [n, m, 2, 2])
                .into_primitive()
                .tensor(),
            &levels,
            tensor::<Wgpu, 4>(go.clone(), [n, m, 2, c])
                .into_primitive()
                .tensor(),
            Scatter::CompareAndSwap,
        );
        let (ev, el) = NdArray::<f32>::bilinear_sample_backward(
            tensor::<NdArray, 3>(values, [n, s, c])
                .into_primitive()
                .tensor(),
            tensor::<NdArray, 4>(locs, [n, m, 2, 2])
                .into_primitive()
                .tensor(),
            &levels,
            tensor::<NdArray, 4>(go, [n, m, 2, c])
                .into_primitive()
                .tensor(),
        );
        let wrap3 = |p| Tensor::<Wgpu, 3>::from_primitive(burn::tensor::TensorPrimitive::Float(p));
        let wrap4 = |p| Tensor::<Wgpu, 4>::from_primitive(burn::tensor::TensorPrimitive::Float(p));
        let nd3 = |p| Tensor::<NdArray, 3>::from_primitive(burn::tensor::TensorPrimitive::Float(p));
        let nd4 = |p| Tensor::<NdArray, 4>::from_primitive(burn::tensor::TensorPrimitive::Float(p));
        assert_close(on_ndarray(wrap3(dv)), nd3(ev), 1e-4, "d value (CAS)");
        assert_close(on_ndarray(wrap4(dl)), nd4(el), 1e-4, "d loc");
    }
}
