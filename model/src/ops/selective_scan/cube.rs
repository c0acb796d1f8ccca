//! The selective scan as CubeCL kernels, for every Burn `CubeBackend` runtime (wgpu, CUDA).
//!
//! - Forward: one invocation per channel `(b, kc)`; the `N`-vector state stays in registers
//!   (a local array of comptime size) while the invocation walks the `L` positions, writing `y`
//!   and, at the end, the last state.
//! - Backward: the reverse scan of [`super::cpu`]. A first pass stores the state entering every
//!   chunk of `T = ⌈√L⌉` positions; then the chunks are visited in reverse, each one's `T`
//!   states recomputed from its checkpoint into a per-channel scratch, and the adjoint carried
//!   back through it. Scratch is `O(B·K·D·N·√L)`: nothing of size `B·K·D·N·L` is allocated.
//!   `dB` and `dC` are shared by the `D` channels of a direction: a cube holds [`GROUP`]
//!   channels of one direction, reduces their contributions in shared memory at each position,
//!   and adds the sums into the `[B, K, N, L]` gradients atomically (float atomic add where the
//!   device has it, a compare-and-swap loop on the `u32` bits otherwise).
//!
//! Why the plain `CubeBackend` and not `Fusion<CubeBackend>`: the workspace builds Burn with
//! `default-features = false` and never enables `fusion`, so `burn::backend::Wgpu` and
//! `burn::backend::Cuda` are `CubeBackend<WgpuRuntime | CudaRuntime, f32, i32, _>`. If fusion
//! is ever turned on, these impls stop matching the binaries' backend type and the build fails
//! (the network requires `TrackerBackend`) rather than silently falling back.

use burn::tensor::ops::FloatTensor;
use burn::tensor::{DType, Shape, Tensor, TensorPrimitive};
use burn_cubecl::kernel::{cast, into_contiguous};
use burn_cubecl::ops::numeric::{empty_device_contiguous_dtype, zeros_client};
use burn_cubecl::tensor::CubeTensor;
use burn_cubecl::{BoolElement, CubeBackend, CubeRuntime, FloatElement, IntElement};
use cubecl::prelude::*;

use super::{ScanGrads, ScanInputs, ScanOutputs, ScanShape, SelectiveScanBackend};
use crate::ops::atomic::{AtomicAccumulate, CasAdd, NativeAdd, supports_f32_atomic_add};

/// Channels per cube in the backward kernel (the width of the `dB`/`dC` reduction).
pub const GROUP: usize = 32;

/// `max(x, 0) + ln(1 + e^{−|x|})`, as [`super::softplus`].
#[cube]
fn softplus<F: Float>(x: F) -> F {
    F::max(x, F::new(0.0)) + F::log1p(F::exp(-F::abs(x)))
}

#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn scan_forward_kernel<F: Float>(
    u: &Array<F>,
    delta: &Array<F>,
    a_log: &Array<F>,
    b: &Array<F>,
    c: &Array<F>,
    d: &Array<F>,
    bias: &Array<F>,
    y: &mut Array<F>,
    last: &mut Array<F>,
    rows: usize,
    channels: usize,
    directions: usize,
    length: usize,
    #[comptime] n: usize,
    #[define(F)] _dtype: StorageType,
) {
    let row = ABSOLUTE_POS;
    if row >= rows {
        terminate!();
    }
    let kd = channels * directions;
    let kc = row % kd;
    // (b, k) of this channel: B and C rows `[N, L]` start at `lane · N · L`.
    let lane = (row / kd) * directions + kc / channels;
    let mat = lane * n * length;
    let seq = row * length;
    let mut a = Array::<F>::new(n);
    let mut h = Array::<F>::new(n);
    #[unroll]
    for j in 0..n {
        a[j] = -F::exp(a_log[kc * n + j]);
        h[j] = F::new(0.0);
    }
    let skip = d[kc];
    let shift = bias[kc];
    for l in 0..length {
        let dt = softplus::<F>(delta[seq + l] + shift);
        let ul = u[seq + l];
        let du = dt * ul;
        let mut acc = F::new(0.0);
        #[unroll]
        for j in 0..n {
            let at = mat + j * length + l;
            let hj = F::exp(dt * a[j]) * h[j] + du * b[at];
            h[j] = hj;
            acc += c[at] * hj;
        }
        y[seq + l] = acc + skip * ul;
    }
    #[unroll]
    for j in 0..n {
        last[row * n + j] = h[j];
    }
}

/// Sizes of the backward kernel, beyond those of the forward.
#[derive(CubeLaunch, CubeType, Clone, Copy)]
struct BackwardDims {
    /// `D`.
    channels: usize,
    /// `K`.
    directions: usize,
    /// `L`.
    length: usize,
    /// Chunk length `T`.
    chunk: usize,
    /// `⌈L / T⌉`.
    chunks: usize,
    /// Rows of the scratch buffers: `B·K·⌈D/G⌉·G`, one per invocation.
    slots: usize,
}

#[cube(launch)]
#[allow(clippy::too_many_arguments, unused_assignments)]
fn scan_backward_kernel<F: Float, A: AtomicAccumulate>(
    u: &Array<F>,
    delta: &Array<F>,
    a_log: &Array<F>,
    b: &Array<F>,
    c: &Array<F>,
    d: &Array<F>,
    bias: &Array<F>,
    grad_y: &Array<F>,
    g_u: &mut Array<F>,
    g_delta: &mut Array<F>,
    g_a: &mut Array<F>,
    g_d: &mut Array<F>,
    g_bias: &mut Array<F>,
    g_b: &mut Array<Atomic<A::Store>>,
    g_c: &mut Array<Atomic<A::Store>>,
    checkpoints: &mut Array<F>,
    states: &mut Array<F>,
    dims: BackwardDims,
    #[comptime] n: usize,
    #[comptime] group: usize,
    #[define(F)] _dtype: StorageType,
) {
    let local = UNIT_POS_X as usize;
    let lane = CUBE_POS_Y as usize; // b·K + k
    let channel = CUBE_POS_X as usize * group + local;
    let active = channel < dims.channels;
    // Inactive invocations (past the last channel) mirror the last channel, with a zero
    // output gradient so that they add nothing: they must stay for the cube's barriers.
    let row = lane * dims.channels + select(active, channel, dims.channels - 1);
    let groups = (dims.channels + group - 1) / group;
    let slot = (lane * groups + CUBE_POS_X as usize) * group + local;
    let kd = dims.channels * dims.directions;
    let kc = row % kd;
    let length = dims.length;
    let mat = lane * n * length;
    let seq = row * length;

    let mut a = Array::<F>::new(n);
    let mut h = Array::<F>::new(n);
    let mut gh = Array::<F>::new(n);
    let mut ga = Array::<F>::new(n);
    #[unroll]
    for j in 0..n {
        a[j] = -F::exp(a_log[kc * n + j]);
        h[j] = F::new(0.0);
        gh[j] = F::new(0.0);
        ga[j] = F::new(0.0);
    }
    let skip = d[kc];
    let shift = bias[kc];

    // Pass 1: the state entering every chunk.
    for k in 0..dims.chunks {
        #[unroll]
        for j in 0..n {
            checkpoints[(k * n + j) * dims.slots + slot] = h[j];
        }
        let l1 = min(k * dims.chunk + dims.chunk, length);
        for l in k * dims.chunk..l1 {
            let dt = softplus::<F>(delta[seq + l] + shift);
            let du = dt * u[seq + l];
            #[unroll]
            for j in 0..n {
                h[j] = F::exp(dt * a[j]) * h[j] + du * b[mat + j * length + l];
            }
        }
    }

    // Pass 2: chunks in reverse.
    let mut sum_d = F::new(0.0);
    let mut sum_bias = F::new(0.0);
    let mut shared = SharedMemory::<F>::new(comptime!(2 * n * group));
    for kr in 0..dims.chunks {
        let k = dims.chunks - 1 - kr;
        let l0 = k * dims.chunk;
        let l1 = min(l0 + dims.chunk, length);
        // Recompute the chunk's states from its checkpoint.
        #[unroll]
        for j in 0..n {
            h[j] = checkpoints[(k * n + j) * dims.slots + slot];
        }
        for l in l0..l1 {
            let dt = softplus::<F>(delta[seq + l] + shift);
            let du = dt * u[seq + l];
            #[unroll]
            for j in 0..n {
                let hj = F::exp(dt * a[j]) * h[j] + du * b[mat + j * length + l];
                h[j] = hj;
                states[((l - l0) * n + j) * dims.slots + slot] = hj;
            }
        }
        for i in 0..l1 - l0 {
            let l = l1 - 1 - i;
            let x = delta[seq + l] + shift;
            let dt = softplus::<F>(x);
            let ul = u[seq + l];
            let gyl = select(active, grad_y[seq + l], F::new(0.0));
            let mut gu = gyl * skip;
            let mut gdt = F::new(0.0);
            #[unroll]
            for j in 0..n {
                let at = mat + j * length + l;
                let bl = b[at];
                let hj = states[((l - l0) * n + j) * dims.slots + slot];
                let mut prev = F::new(0.0);
                if l > l0 {
                    prev = states[((l - l0 - 1) * n + j) * dims.slots + slot];
                } else {
                    prev = checkpoints[(k * n + j) * dims.slots + slot];
                }
                let decay = F::exp(dt * a[j]);
                let g = gh[j] + gyl * c[at];
                shared[(2 * j + 1) * group + local] = gyl * hj;
                shared[(2 * j) * group + local] = g * dt * ul;
                let g_decay = g * prev * decay;
                gdt += g * ul * bl + g_decay * a[j];
                gu += g * dt * bl;
                ga[j] += g_decay * dt;
                gh[j] = g * decay;
            }
            sum_d += gyl * ul;
            // d softplus(x)/dx = σ(x).
            let gx = gdt / (F::new(1.0) + F::exp(-x));
            sum_bias += gx;
            if active {
                g_u[seq + l] = gu;
                g_delta[seq + l] = gx;
            }
            sync_cube();
            // Sum the cube's channels, one (B or C, state) entry per invocation.
            #[unroll]
            for r in 0..comptime!((2 * n).div_ceil(group)) {
                let e = r * group + local;
                if e < 2 * n {
                    let mut total = F::new(0.0);
                    for t in 0..group {
                        total += shared[e * group + t];
                    }
                    let at = (lane * n + e / 2) * length + l;
                    if e % 2 == 0 {
                        A::add(&mut g_b[at], f32::cast_from(total));
                    } else {
                        A::add(&mut g_c[at], f32::cast_from(total));
                    }
                }
            }
            sync_cube();
        }
    }
    if active {
        // dA_log = dA · A, since A = −exp(A_log).
        #[unroll]
        for j in 0..n {
            g_a[row * n + j] = ga[j] * a[j];
        }
        g_d[row] = sum_d;
        g_bias[row] = sum_bias;
    }
}

type Cube<R, F, I, BT> = CubeBackend<R, F, I, BT>;

fn float<R: CubeRuntime, F: FloatElement, I: IntElement, BT: BoolElement, const D: usize>(
    t: CubeTensor<R>,
) -> Tensor<Cube<R, F, I, BT>, D> {
    Tensor::from_primitive(TensorPrimitive::Float(t))
}

fn shape_of<R: CubeRuntime>(inputs: &ScanInputs<CubeTensor<R>>) -> ScanShape {
    let u = inputs.u.meta.shape().to_vec();
    let b = inputs.b.meta.shape().to_vec();
    ScanShape {
        batch: u[0],
        directions: b[1],
        channels: u[1] / b[1],
        state: b[2],
        length: u[2],
    }
}

/// A contiguous uninitialised tensor on the inputs' device.
fn empty<R: CubeRuntime>(like: &CubeTensor<R>, dims: Vec<usize>, dtype: DType) -> CubeTensor<R> {
    empty_device_contiguous_dtype(
        like.client.clone(),
        like.device.clone(),
        Shape::from(dims),
        dtype,
    )
}

/// A contiguous zero tensor: 1-D zeros (always contiguous) viewed with `dims`.
fn zeros<R: CubeRuntime>(like: &CubeTensor<R>, dims: Vec<usize>, dtype: DType) -> CubeTensor<R> {
    let count = dims.iter().product::<usize>();
    let flat = zeros_client(
        like.client.clone(),
        like.device.clone(),
        Shape::from(vec![count]),
        dtype,
    );
    CubeTensor::new_contiguous(
        flat.client,
        flat.device,
        Shape::from(dims),
        flat.handle,
        dtype,
    )
}

/// The CubeCL forward: `y` `[B, K·D, L]` and the last state `[B, K·D, N]`.
pub fn forward<R: CubeRuntime>(inputs: ScanInputs<CubeTensor<R>>) -> ScanOutputs<CubeTensor<R>> {
    let s = shape_of(&inputs);
    let inputs = inputs.map(into_contiguous);
    let dtype = inputs.u.dtype;
    let rows = s.batch * s.total_channels();
    let y = empty(
        &inputs.u,
        vec![s.batch, s.total_channels(), s.length],
        dtype,
    );
    let last = empty(&inputs.u, vec![s.batch, s.total_channels(), s.state], dtype);
    let client = inputs.u.client.clone();
    let cube_dim = CubeDim::new_1d(64);
    let cube_count = CubeCount::new_1d(rows.div_ceil(64) as u32);
    scan_forward_kernel::launch::<R>(
        &client,
        cube_count,
        cube_dim,
        inputs.u.into_array_arg(),
        inputs.delta.into_array_arg(),
        inputs.a_log.into_array_arg(),
        inputs.b.into_array_arg(),
        inputs.c.into_array_arg(),
        inputs.d.into_array_arg(),
        inputs.delta_bias.into_array_arg(),
        y.clone().into_array_arg(),
        last.clone().into_array_arg(),
        rows,
        s.channels,
        s.directions,
        s.length,
        s.state,
        dtype.into(),
    );
    ScanOutputs {
        y,
        last_state: last,
    }
}

/// Which scatter the `dB`/`dC` (and sampling value-gradient) kernels use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scatter {
    /// Native float atomic add where the device reports it, the CAS loop otherwise.
    Auto,
    /// Always the compare-and-swap loop (tests of the fallback).
    CompareAndSwap,
}

/// The CubeCL backward: gradients of the seven inputs.
pub fn backward<R: CubeRuntime, F: FloatElement, I: IntElement, BT: BoolElement>(
    inputs: ScanInputs<CubeTensor<R>>,
    grad_y: CubeTensor<R>,
    scatter: Scatter,
) -> ScanGrads<CubeTensor<R>> {
    let s = shape_of(&inputs);
    let inputs = inputs.map(into_contiguous);
    let grad_y = into_contiguous(grad_y);
    let dtype = inputs.u.dtype;
    let (kd, n, len) = (s.total_channels(), s.state, s.length);
    let chunk = ((len as f64).sqrt().ceil() as usize).max(1);
    let chunks = len.div_ceil(chunk);
    let groups = s.channels.div_ceil(GROUP);
    let lanes = s.batch * s.directions;
    let slots = lanes * groups * GROUP;
    let like = &inputs.u;
    let g_u = empty(like, vec![s.batch, kd, len], dtype);
    let g_delta = empty(like, vec![s.batch, kd, len], dtype);
    let g_a = empty(like, vec![s.batch, kd, n], dtype);
    let g_d = empty(like, vec![s.batch, kd], dtype);
    let g_bias = empty(like, vec![s.batch, kd], dtype);
    let mat = vec![s.batch, s.directions, n, len];
    let g_b = zeros(like, mat.clone(), DType::F32);
    let g_c = zeros(like, mat, DType::F32);
    let checkpoints = empty(like, vec![chunks * n * slots], dtype);
    let states = empty(like, vec![chunk * n * slots], dtype);
    let client = like.client.clone();
    let native = scatter == Scatter::Auto && supports_f32_atomic_add(&client);
    let launch = if native {
        scan_backward_kernel::launch::<NativeAdd, R>
    } else {
        scan_backward_kernel::launch::<CasAdd, R>
    };
    launch(
        &client,
        CubeCount::new_2d(groups as u32, lanes as u32),
        CubeDim::new_1d(GROUP as u32),
        inputs.u.into_array_arg(),
        inputs.delta.into_array_arg(),
        inputs.a_log.into_array_arg(),
        inputs.b.into_array_arg(),
        inputs.c.into_array_arg(),
        inputs.d.into_array_arg(),
        inputs.delta_bias.into_array_arg(),
        grad_y.into_array_arg(),
        g_u.clone().into_array_arg(),
        g_delta.clone().into_array_arg(),
        g_a.clone().into_array_arg(),
        g_d.clone().into_array_arg(),
        g_bias.clone().into_array_arg(),
        g_b.clone().into_array_arg(),
        g_c.clone().into_array_arg(),
        checkpoints.into_array_arg(),
        states.into_array_arg(),
        BackwardDimsLaunch::new(s.channels, s.directions, len, chunk, chunks, slots),
        n,
        GROUP,
        dtype.into(),
    );
    let to_dtype = |t: CubeTensor<R>| {
        if dtype == DType::F32 {
            t
        } else {
            cast(t, dtype)
        }
    };
    // The per-batch-item parameter gradients, summed over the batch on the device.
    let g_a = float::<R, F, I, BT, 3>(g_a).sum_dim(0).reshape([kd, n]);
    let per_channel = |t: CubeTensor<R>| -> CubeTensor<R> {
        float::<R, F, I, BT, 2>(t)
            .sum_dim(0)
            .reshape([kd])
            .into_primitive()
            .tensor()
    };
    ScanGrads {
        u: g_u,
        delta: g_delta,
        a_log: g_a.into_primitive().tensor(),
        b: to_dtype(g_b),
        c: to_dtype(g_c),
        d: per_channel(g_d),
        delta_bias: per_channel(g_bias),
    }
}

impl<R: CubeRuntime, F: FloatElement, I: IntElement, BT: BoolElement> SelectiveScanBackend
    for CubeBackend<R, F, I, BT>
{
    fn selective_scan(inputs: ScanInputs<FloatTensor<Self>>) -> ScanOutputs<FloatTensor<Self>> {
        forward(inputs)
    }

    fn selective_scan_backward(
        inputs: ScanInputs<FloatTensor<Self>>,
        grad_y: FloatTensor<Self>,
    ) -> ScanGrads<FloatTensor<Self>> {
        backward::<R, F, I, BT>(inputs, grad_y, Scatter::Auto)
    }
}

#[cfg(all(test, feature = "wgpu"))]
mod tests {
    use super::{Scatter, backward};
    use crate::ops::selective_scan::tests_support::{
        assert_close, input_grads, random_input, shape, tracked,
    };
    use crate::ops::selective_scan::{
        SelectiveScanBackend, SelectiveScanInput, reference, selective_scan,
    };
    use burn::backend::wgpu::WgpuRuntime;
    use burn::backend::{Autodiff, NdArray, Wgpu};
    use burn::tensor::backend::AutodiffBackend;
    use burn::tensor::{Distribution, Tensor};

    /// `(B, K, D, N, L)`: L = 1; N = 1 with an odd D; batch 3; D past one cube of channels (a
    /// partial second group); and the paper's L = 7800 with a small D. Small otherwise:
    /// software Vulkan is slow.
    const SHAPES: [(usize, usize, usize, usize, usize); 5] = [
        (1, 4, 3, 16, 1),
        (2, 1, 5, 1, 7),
        (3, 2, 7, 5, 13),
        (1, 2, 33, 4, 20),
        (1, 2, 2, 4, 7800),
    ];

    fn on_ndarray<const R: usize>(t: Tensor<Wgpu, R>) -> Tensor<NdArray, R> {
        Tensor::from_data(t.into_data(), &Default::default())
    }

    fn loss_grads<B: AutodiffBackend + SelectiveScanBackend>(
        i: SelectiveScanInput<B>,
        w: Tensor<B, 3>,
    ) -> Vec<Tensor<B::InnerBackend, 1>> {
        let i = tracked(i);
        let y = selective_scan(i.clone()).unwrap().y;
        let g = (y * w).sum().backward();
        input_grads(&i, &g)
    }

    const NAMES: [&str; 7] = ["u", "delta", "a_log", "b", "c", "d", "delta_bias"];

    #[test]
    fn cubecl_kernels_agree_with_the_cpu_kernel() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let s = shape(t);
            let seed = seed as u64;
            let gpu = selective_scan(random_input::<Wgpu>(s, seed)).unwrap();
            let cpu = selective_scan(random_input::<NdArray>(s, seed)).unwrap();
            assert_close(on_ndarray(gpu.y), cpu.y, 1e-4, &format!("y at {t:?}"));
            assert_close(
                on_ndarray(gpu.last_state),
                cpu.last_state,
                1e-4,
                &format!("last state at {t:?}"),
            );
            // A random upstream gradient, so that every position and channel weighs differently.
            let dims = [s.batch, s.total_channels(), s.length];
            let w = Tensor::<NdArray, 3>::random(
                dims,
                Distribution::Uniform(-1.0, 1.0),
                &Default::default(),
            );
            let wg = Tensor::from_data(w.to_data(), &Default::default());
            let wc = Tensor::from_data(w.to_data(), &Default::default());
            let gg = loss_grads::<Autodiff<Wgpu>>(random_input(s, seed), wg);
            let gc = loss_grads::<Autodiff<NdArray>>(random_input(s, seed), wc);
            for (i, (a, b)) in gg.into_iter().zip(gc).enumerate() {
                assert_close(on_ndarray(a), b, 1e-4, &format!("d {} at {t:?}", NAMES[i]));
            }
        }
    }

    /// The compare-and-swap scatter (what a device without float atomics runs) gives the same
    /// gradients as the default, and both match the composed reference backward.
    #[test]
    fn compare_and_swap_fallback_matches() {
        let s = shape((2, 2, 37, 3, 9));
        let i = random_input::<Wgpu>(s, 5);
        let dims = [s.batch, s.total_channels(), s.length];
        let gy =
            Tensor::<Wgpu, 3>::random(dims, Distribution::Uniform(-1.0, 1.0), &Default::default());
        let prims = || {
            let i = i.clone();
            crate::ops::selective_scan::ScanInputs {
                u: i.u.into_primitive().tensor(),
                delta: i.delta.into_primitive().tensor(),
                a_log: i.a_log.into_primitive().tensor(),
                b: i.b.into_primitive().tensor(),
                c: i.c.into_primitive().tensor(),
                d: i.d.into_primitive().tensor(),
                delta_bias: i.delta_bias.into_primitive().tensor(),
            }
        };
        let grad = || gy.clone().into_primitive().tensor();
        type Run = WgpuRuntime;
        let auto = backward::<Run, f32, i32, u32>(prims(), grad(), Scatter::Auto);
        let cas = backward::<Run, f32, i32, u32>(prims(), grad(), Scatter::CompareAndSwap);
        let composed = reference::backward_composed::<Wgpu>(prims(), grad());
        let flat = |t| on_ndarray(super::float::<Run, f32, i32, u32, 1>(t));
        let (a, c, r) = (auto.b, cas.b, composed.b);
        let view = |t: burn_cubecl::tensor::CubeTensor<Run>| {
            flat(
                super::float::<Run, f32, i32, u32, 4>(t)
                    .flatten::<1>(0, 3)
                    .into_primitive()
                    .tensor(),
            )
        };
        assert_close(view(c.clone()), view(a), 1e-5, "d b: CAS vs auto");
        assert_close(view(c), view(r), 1e-4, "d b: CAS vs composed");
        let (a, c) = (auto.c, cas.c);
        assert_close(view(c.clone()), view(a), 1e-5, "d c: CAS vs auto");
        assert_close(view(c), view(composed.c), 1e-4, "d c: CAS vs composed");
    }
}
