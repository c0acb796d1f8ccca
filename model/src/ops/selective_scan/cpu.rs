//! The fused CPU selective scan, shared by the NdArray and Flex backends.
//!
//! The tensors are copied once into contiguous host vectors (`B` and `C` transposed to
//! `[B, K, L, N]` so each step reads `N` adjacent values); then each channel runs one pass over
//! `L` with its `N`-vector state in a small buffer that stays in L1, channels spread over threads
//! with rayon.
//!
//! The backward pass recomputes the states instead of storing them: a first pass keeps the
//! state at the start of every chunk of `T = ⌈√L⌉` positions, then the chunks are visited in
//! reverse, each one's states recomputed from its checkpoint and the adjoint carried back
//! through it. Extra memory is `O(N·(L/T + T))` per worker thread, plus one partial `dB`/`dC`
//! per task for the reduction over the channels that share them.

use burn::backend::{Flex, NdArray};
use burn::tensor::ops::FloatTensor;
use burn::tensor::{DType, Element, TensorData, TensorMetadata, backend::Backend};
use num_traits::Float;
use rayon::prelude::*;

use crate::ops::host::read;

use super::{ScanGrads, ScanInputs, ScanOutputs, ScanShape, SelectiveScanBackend, softplus};

/// Element types the kernel computes in.
pub trait ScanFloat: Float + Element + Send + Sync {
    /// `exp(x)` for `x ≤ 0` (the decay `exp(Δ·A)`), written so the state loop vectorises.
    fn exp_nonpositive(self) -> Self;
}

impl ScanFloat for f64 {
    #[inline(always)]
    fn exp_nonpositive(self) -> f64 {
        self.exp()
    }
}

impl ScanFloat for f32 {
    /// `2^k · e^{r}` with `k = round(x / ln 2)`, `|r| ≤ ln2 / 2`, and a degree-7 Taylor
    /// polynomial for `e^{r}` (truncation error below 1e-8 relative, under f32 rounding).
    /// Branch-free with integer scaling, so LLVM vectorises it across the state.
    #[inline(always)]
    fn exp_nonpositive(self) -> f32 {
        // ln 2 split in two (Cody & Waite) so k·ln2 stays exact for |k| ≤ 126.
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        let x = self.clamp(-87.0, 0.0);
        // For t ≤ 0, truncating t − ½ rounds t to the nearest integer.
        let k = (x * std::f32::consts::LOG2_E - 0.5) as i32;
        let r = (x - k as f32 * LN2_HI) - k as f32 * LN2_LO;
        let mut p = 1.0 / 5040.0;
        for c in [
            1.0 / 720.0,
            1.0 / 120.0,
            1.0 / 24.0,
            1.0 / 6.0,
            0.5,
            1.0,
            1.0,
        ] {
            p = p * r + c;
        }
        // k ≥ −126 here, so 2^k is a normal float.
        p * f32::from_bits(((k + 127) as u32) << 23)
    }
}

/// Implements the op for a host backend with the fused kernel.
macro_rules! fused_on_host {
    ($($backend:ty),*) => {$(
        impl SelectiveScanBackend for $backend {
            fn selective_scan(
                inputs: ScanInputs<FloatTensor<Self>>,
            ) -> ScanOutputs<FloatTensor<Self>> {
                forward::<Self>(inputs)
            }

            fn selective_scan_backward(
                inputs: ScanInputs<FloatTensor<Self>>,
                grad_y: FloatTensor<Self>,
            ) -> ScanGrads<FloatTensor<Self>> {
                backward::<Self>(inputs, grad_y)
            }
        }
    )*};
}

fused_on_host!(NdArray<f32>, NdArray<f64>, Flex);

/// Fused forward on any backend whose tensors can be read on the host.
pub fn forward<B: Backend>(inputs: ScanInputs<FloatTensor<B>>) -> ScanOutputs<FloatTensor<B>> {
    let device = B::float_device(&inputs.u);
    let shape = shape_of::<B>(&inputs);
    let out = match inputs.u.dtype() {
        DType::F64 => forward_host(&Host::<f64>::read::<B>(inputs, shape), shape).map(to_data),
        _ => forward_host(&Host::<f32>::read::<B>(inputs, shape), shape).map(to_data),
    };
    let dims = |c| vec![shape.batch, shape.total_channels(), c];
    ScanOutputs {
        y: B::float_from_data(out.y.reshaped(dims(shape.length)), &device),
        last_state: B::float_from_data(out.last_state.reshaped(dims(shape.state)), &device),
    }
}

/// Fused backward on any backend whose tensors can be read on the host.
pub fn backward<B: Backend>(
    inputs: ScanInputs<FloatTensor<B>>,
    grad_y: FloatTensor<B>,
) -> ScanGrads<FloatTensor<B>> {
    let device = B::float_device(&inputs.u);
    let shape = shape_of::<B>(&inputs);
    let grads = match inputs.u.dtype() {
        DType::F64 => {
            let gy = read::<B, f64>(grad_y);
            backward_host(&Host::<f64>::read::<B>(inputs, shape), &gy, shape).map(to_data)
        }
        _ => {
            let gy = read::<B, f32>(grad_y);
            backward_host(&Host::<f32>::read::<B>(inputs, shape), &gy, shape).map(to_data)
        }
    };
    let s = shape;
    let (kd, k) = (s.total_channels(), s.directions);
    let dims = ScanInputs {
        u: vec![s.batch, kd, s.length],
        delta: vec![s.batch, kd, s.length],
        a_log: vec![kd, s.state],
        b: vec![s.batch, k, s.state, s.length],
        c: vec![s.batch, k, s.state, s.length],
        d: vec![kd],
        delta_bias: vec![kd],
    };
    grads.zip(dims, |g, d| B::float_from_data(g.reshaped(d), &device))
}

/// A host vector on its way into a tensor (shape set by the caller).
struct Flat(TensorData);

impl Flat {
    fn reshaped(self, dims: Vec<usize>) -> TensorData {
        let mut data = self.0;
        data.shape = dims.into();
        data
    }
}

fn to_data<F: ScanFloat>(v: Vec<F>) -> Flat {
    let len = v.len();
    Flat(TensorData::new(v, [len]))
}

impl<T> ScanInputs<T> {
    fn zip<S, U>(self, other: ScanInputs<S>, mut f: impl FnMut(T, S) -> U) -> ScanInputs<U> {
        ScanInputs {
            u: f(self.u, other.u),
            delta: f(self.delta, other.delta),
            a_log: f(self.a_log, other.a_log),
            b: f(self.b, other.b),
            c: f(self.c, other.c),
            d: f(self.d, other.d),
            delta_bias: f(self.delta_bias, other.delta_bias),
        }
    }
}

fn shape_of<B: Backend>(inputs: &ScanInputs<FloatTensor<B>>) -> ScanShape {
    let u = inputs.u.shape().to_vec();
    let b = inputs.b.shape().to_vec();
    ScanShape {
        batch: u[0],
        directions: b[1],
        channels: u[1] / b[1],
        state: b[2],
        length: u[2],
    }
}

/// The inputs as host vectors; `a = −exp(A_log)` and `B`, `C` transposed to `[B, K, L, N]`.
struct Host<F> {
    u: Vec<F>,
    delta: Vec<F>,
    a: Vec<F>,
    bt: Vec<F>,
    ct: Vec<F>,
    d: Vec<F>,
    bias: Vec<F>,
}

impl<F: ScanFloat> Host<F> {
    fn read<B: Backend>(inputs: ScanInputs<FloatTensor<B>>, s: ScanShape) -> Self {
        let lane = |m: Vec<F>| transpose(&m, s.batch * s.directions, s.state, s.length);
        Host {
            u: read::<B, F>(inputs.u),
            delta: read::<B, F>(inputs.delta),
            a: read::<B, F>(inputs.a_log)
                .into_iter()
                .map(|x| -x.exp())
                .collect(),
            bt: lane(read::<B, F>(inputs.b)),
            ct: lane(read::<B, F>(inputs.c)),
            d: read::<B, F>(inputs.d),
            bias: read::<B, F>(inputs.delta_bias),
        }
    }

    /// The slices one channel (flat index `i = b·K·D + kc`) reads.
    fn channel(&self, i: usize, s: ScanShape) -> Channel<'_, F> {
        let kd = s.total_channels();
        let (b, kc) = (i / kd, i % kd);
        let lane = (b * s.directions + kc / s.channels) * s.length * s.state;
        let seq = i * s.length..(i + 1) * s.length;
        Channel {
            u: &self.u[seq.clone()],
            dt: &self.delta[seq],
            a: &self.a[kc * s.state..(kc + 1) * s.state],
            b: &self.bt[lane..lane + s.length * s.state],
            c: &self.ct[lane..lane + s.length * s.state],
            d: self.d[kc],
            bias: self.bias[kc],
        }
    }
}

/// Transposes `count` row-major `[rows, cols]` matrices to `[cols, rows]`.
fn transpose<F: Copy>(m: &[F], count: usize, rows: usize, cols: usize) -> Vec<F> {
    let mut out = Vec::with_capacity(m.len());
    for mat in m.chunks_exact(rows * cols).take(count) {
        for col in 0..cols {
            out.extend((0..rows).map(|row| mat[row * cols + col]));
        }
    }
    out
}

/// What one channel of the scan reads: sequences of length `L`, `N`-vectors, and `[L, N]` lanes.
struct Channel<'a, F> {
    u: &'a [F],
    dt: &'a [F],
    a: &'a [F],
    b: &'a [F],
    c: &'a [F],
    d: F,
    bias: F,
}

impl<F: ScanFloat> Channel<'_, F> {
    /// One recurrence step from `h_{l−1}` (in `h`) to `h_l`; returns `Δ_l`. `decay` receives
    /// `exp(Δ_l·A)` when the caller needs it again.
    #[inline(always)]
    fn step(&self, l: usize, h: &mut [F], mut decay: Option<&mut [F]>) -> F {
        let n = self.a.len();
        let delta = softplus(self.dt[l] + self.bias);
        let du = delta * self.u[l];
        let bl = &self.b[l * n..(l + 1) * n];
        for j in 0..n {
            let e = (delta * self.a[j]).exp_nonpositive();
            h[j] = e * h[j] + du * bl[j];
            if let Some(dec) = decay.as_deref_mut() {
                dec[j] = e;
            }
        }
        delta
    }

    fn forward(&self, y: &mut [F], h: &mut [F]) {
        h.fill(F::zero());
        let n = self.a.len();
        for (l, yl) in y.iter_mut().enumerate() {
            self.step(l, h, None);
            let cl = &self.c[l * n..(l + 1) * n];
            let read = cl
                .iter()
                .zip(h.iter())
                .fold(F::zero(), |acc, (&c, &x)| acc + c * x);
            *yl = read + self.d * self.u[l];
        }
    }
}

struct Forward<F> {
    y: Vec<F>,
    last_state: Vec<F>,
}

impl<F> Forward<F> {
    fn map<U>(self, f: impl Fn(Vec<F>) -> U) -> ScanOutputs<U> {
        ScanOutputs {
            y: f(self.y),
            last_state: f(self.last_state),
        }
    }
}

fn forward_host<F: ScanFloat>(host: &Host<F>, s: ScanShape) -> Forward<F> {
    let rows = s.batch * s.total_channels();
    let mut y = vec![F::zero(); rows * s.length];
    let mut last_state = vec![F::zero(); rows * s.state];
    y.par_chunks_mut(s.length)
        .zip(last_state.par_chunks_mut(s.state))
        .enumerate()
        .for_each(|(i, (y, h))| host.channel(i, s).forward(y, h));
    Forward { y, last_state }
}

/// Per-thread buffers of the backward pass.
struct Scratch<F> {
    checkpoints: Vec<F>,
    states: Vec<F>,
    decays: Vec<F>,
    deltas: Vec<F>,
    adjoint: Vec<F>,
}

impl<F: ScanFloat> Scratch<F> {
    fn new(s: ScanShape, chunk: usize) -> Self {
        let chunks = s.length.div_ceil(chunk);
        Scratch {
            checkpoints: vec![F::zero(); chunks * s.state],
            states: vec![F::zero(); chunk * s.state],
            decays: vec![F::zero(); chunk * s.state],
            deltas: vec![F::zero(); chunk],
            adjoint: vec![F::zero(); s.state],
        }
    }
}

/// Gradient slices of one channel.
struct ChannelGrads<'a, F> {
    u: &'a mut [F],
    dt: &'a mut [F],
    a_log: &'a mut [F],
    d: &'a mut F,
    bias: &'a mut F,
}

impl<F: ScanFloat> Channel<'_, F> {
    /// Reverse scan of one channel. `gb`, `gc` (`[L, N]`) accumulate over the channels of a
    /// direction.
    fn backward(
        &self,
        gy: &[F],
        chunk: usize,
        scratch: &mut Scratch<F>,
        g: ChannelGrads<'_, F>,
        gb: &mut [F],
        gc: &mut [F],
    ) {
        let (n, len) = (self.a.len(), self.u.len());
        // Pass 1: the state entering every chunk.
        let mut h = vec![F::zero(); n];
        for (k, ck) in scratch.checkpoints.chunks_exact_mut(n).enumerate() {
            ck.copy_from_slice(&h);
            for l in k * chunk..((k + 1) * chunk).min(len) {
                self.step(l, &mut h, None);
            }
        }
        // Pass 2: chunks in reverse.
        let gh = &mut scratch.adjoint;
        gh.fill(F::zero());
        for g_a in g.a_log.iter_mut() {
            *g_a = F::zero();
        }
        let (mut g_d, mut g_bias) = (F::zero(), F::zero());
        for (k, ck) in scratch.checkpoints.chunks_exact(n).enumerate().rev() {
            let (l0, l1) = (k * chunk, ((k + 1) * chunk).min(len));
            h.copy_from_slice(ck);
            for l in l0..l1 {
                let r = (l - l0) * n..(l - l0 + 1) * n;
                scratch.deltas[l - l0] = self.step(l, &mut h, Some(&mut scratch.decays[r.clone()]));
                scratch.states[r].copy_from_slice(&h);
            }
            for l in (l0..l1).rev() {
                let r = (l - l0) * n..(l - l0 + 1) * n;
                let prev = if l > l0 {
                    &scratch.states[r.start - n..r.start]
                } else {
                    ck
                };
                let (gyl, ul, delta) = (gy[l], self.u[l], scratch.deltas[l - l0]);
                let (bl, cl) = (&self.b[l * n..(l + 1) * n], &self.c[l * n..(l + 1) * n]);
                let (gbl, gcl) = (&mut gb[l * n..(l + 1) * n], &mut gc[l * n..(l + 1) * n]);
                let (hs, decay) = (&scratch.states[r.clone()], &scratch.decays[r]);
                let mut g_u = gyl * self.d;
                let mut g_delta = F::zero();
                for j in 0..n {
                    gh[j] = gh[j] + gyl * cl[j];
                    gcl[j] = gcl[j] + gyl * hs[j];
                    gbl[j] = gbl[j] + gh[j] * delta * ul;
                    let g_decay = gh[j] * prev[j] * decay[j];
                    g_delta = g_delta + gh[j] * ul * bl[j] + g_decay * self.a[j];
                    g_u = g_u + gh[j] * delta * bl[j];
                    g.a_log[j] = g.a_log[j] + g_decay * delta;
                    gh[j] = gh[j] * decay[j];
                }
                g_d = g_d + gyl * ul;
                // d softplus(x)/dx = σ(x).
                let x = self.dt[l] + self.bias;
                let g_x = g_delta / (F::one() + (-x).exp());
                g.u[l] = g_u;
                g.dt[l] = g_x;
                g_bias = g_bias + g_x;
            }
        }
        // dA_log = dA · A, since A = −exp(A_log).
        for (g_a, &a) in g.a_log.iter_mut().zip(self.a) {
            *g_a = *g_a * a;
        }
        *g.d = g_d;
        *g.bias = g_bias;
    }
}

/// Splits `s` into consecutive pieces of the given sizes.
fn split_by<T>(mut s: &mut [T], sizes: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    sizes
        .map(|n| {
            let (head, tail) = std::mem::take(&mut s).split_at_mut(n);
            s = tail;
            head
        })
        .collect()
}

/// One backward task: channels `first..first + count` (flat indices) of one (batch, direction).
struct Task {
    first: usize,
    count: usize,
}

fn tasks(s: ScanShape) -> Vec<Task> {
    let groups_per_lane = (2 * rayon::current_num_threads())
        .div_ceil(s.batch * s.directions)
        .clamp(1, s.channels);
    let per_group = s.channels.div_ceil(groups_per_lane);
    let mut out = Vec::new();
    for lane in 0..s.batch * s.directions {
        let mut c = 0;
        while c < s.channels {
            let count = per_group.min(s.channels - c);
            out.push(Task {
                first: lane * s.channels + c,
                count,
            });
            c += count;
        }
    }
    out
}

fn backward_host<F: ScanFloat>(host: &Host<F>, gy: &[F], s: ScanShape) -> ScanGrads<Vec<F>> {
    let (rows, kd, n, len) = (
        s.batch * s.total_channels(),
        s.total_channels(),
        s.state,
        s.length,
    );
    let chunk = ((len as f64).sqrt().ceil() as usize).max(1);
    let mut g_u = vec![F::zero(); rows * len];
    let mut g_dt = vec![F::zero(); rows * len];
    // Per batch item; summed over the batch below.
    let mut g_a = vec![F::zero(); rows * n];
    let mut g_d = vec![F::zero(); rows];
    let mut g_bias = vec![F::zero(); rows];
    let tasks = tasks(s);
    let sizes = |m: usize| tasks.iter().map(move |t| t.count * m);
    let work: Vec<_> = tasks
        .iter()
        .zip(split_by(&mut g_u, sizes(len)))
        .zip(split_by(&mut g_dt, sizes(len)))
        .zip(split_by(&mut g_a, sizes(n)))
        .zip(split_by(&mut g_d, sizes(1)))
        .zip(split_by(&mut g_bias, sizes(1)))
        .map(|(((((t, u), dt), a), d), bias)| (t, u, dt, a, d, bias))
        .collect();
    let partials: Vec<(usize, Vec<F>, Vec<F>)> = work
        .into_par_iter()
        .map(|(t, u, dt, a, d, bias)| {
            let mut scratch = Scratch::new(s, chunk);
            let mut gb = vec![F::zero(); len * n];
            let mut gc = vec![F::zero(); len * n];
            for c in 0..t.count {
                let i = t.first + c;
                let grads = ChannelGrads {
                    u: &mut u[c * len..(c + 1) * len],
                    dt: &mut dt[c * len..(c + 1) * len],
                    a_log: &mut a[c * n..(c + 1) * n],
                    d: &mut d[c],
                    bias: &mut bias[c],
                };
                let gy_i = &gy[i * len..(i + 1) * len];
                host.channel(i, s)
                    .backward(gy_i, chunk, &mut scratch, grads, &mut gb, &mut gc);
            }
            (t.first / s.channels, gb, gc)
        })
        .collect();
    let mut gbt = vec![F::zero(); s.batch * s.directions * len * n];
    let mut gct = gbt.clone();
    for (lane, gb, gc) in partials {
        let range = lane * len * n..(lane + 1) * len * n;
        add_into(&mut gbt[range.clone()], &gb);
        add_into(&mut gct[range], &gc);
    }
    let lanes = s.batch * s.directions;
    ScanGrads {
        u: g_u,
        delta: g_dt,
        a_log: sum_batch(&g_a, kd * n),
        b: transpose(&gbt, lanes, len, n),
        c: transpose(&gct, lanes, len, n),
        d: sum_batch(&g_d, kd),
        delta_bias: sum_batch(&g_bias, kd),
    }
}

fn add_into<F: ScanFloat>(acc: &mut [F], x: &[F]) {
    for (a, &v) in acc.iter_mut().zip(x) {
        *a = *a + v;
    }
}

/// Sums consecutive blocks of `size` (one per batch item).
fn sum_batch<F: ScanFloat>(v: &[F], size: usize) -> Vec<F> {
    let mut out = vec![F::zero(); size];
    for block in v.chunks_exact(size) {
        add_into(&mut out, block);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::selective_scan::tests_support::{SHAPES, assert_close, random_input, shape};
    use crate::ops::selective_scan::{reference, selective_scan};

    fn check_forward<B: SelectiveScanBackend>() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let input = random_input::<B>(shape(t), seed as u64);
            let fused = selective_scan(input.clone()).unwrap();
            let expected = reference::forward(input);
            assert_close(fused.y, expected.y, 1e-5, &format!("y at {t:?}"));
            assert_close(
                fused.last_state,
                expected.last_state,
                1e-5,
                &format!("h at {t:?}"),
            );
        }
    }

    #[test]
    fn fused_forward_matches_reference_on_ndarray() {
        check_forward::<NdArray>();
    }

    #[test]
    fn fused_forward_matches_reference_on_flex() {
        check_forward::<Flex>();
    }

    #[test]
    fn flex_agrees_with_ndarray() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let a = selective_scan(random_input::<NdArray>(shape(t), seed as u64)).unwrap();
            let b = selective_scan(random_input::<Flex>(shape(t), seed as u64)).unwrap();
            let b_y =
                burn::tensor::Tensor::<NdArray, 3>::from_data(b.y.into_data(), &Default::default());
            assert_close(b_y, a.y, 1e-5, &format!("flex vs ndarray at {t:?}"));
        }
    }

    #[test]
    fn fast_exp_is_accurate_to_f32_rounding() {
        let mut worst = 0f64;
        for i in 0..=200_000 {
            let x = -(i as f32) * 90.0 / 200_000.0;
            let want = (x as f64).exp();
            let got = x.exp_nonpositive() as f64;
            if want > 1e-37 {
                worst = worst.max((got - want).abs() / want);
            } else {
                assert!(got <= 2e-37, "exp({x}) = {got}");
            }
        }
        assert!(worst < 5e-7, "worst relative error {worst:e}");
    }

    #[test]
    fn transpose_round_trips() {
        let m: Vec<i32> = (0..12).collect();
        let t = transpose(&m, 2, 2, 3);
        assert_eq!(t, vec![0, 3, 1, 4, 2, 5, 6, 9, 7, 10, 8, 11]);
        assert_eq!(transpose(&t, 2, 3, 2), m);
    }

    #[test]
    fn tasks_cover_every_channel_once() {
        let s = shape((2, 3, 5, 4, 9));
        let t = tasks(s);
        let mut next = 0;
        for task in &t {
            assert_eq!(task.first, next);
            assert!(task.first / s.channels == (task.first + task.count - 1) / s.channels);
            next += task.count;
        }
        assert_eq!(next, s.batch * s.total_channels());
    }
}
