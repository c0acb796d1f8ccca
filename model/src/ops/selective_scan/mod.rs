//! `SelectiveScan`: Mamba's S6 selective scan as a custom Burn op.
//!
//! For channel `c` of direction `k` (flat index `kc = k·D + c`) and position `l`, with
//! `Δ_l = softplus(δ_l + Δbias[kc])`, `A = −exp(A_log[kc])` (length `N`), and the input-dependent
//! `B_l = B[b, k, :, l]`, `C_l = C[b, k, :, l]` shared by the `D` channels of direction `k`:
//!
//! ```text
//! h_l = exp(Δ_l · A) ⊙ h_{l−1} + (Δ_l · u_l) · B_l        h_{−1} = 0
//! y_l = ⟨C_l, h_l⟩ + D[kc] · u_l
//! ```
//!
//! (Gu & Dao, "Mamba", 2023, Alg. 2 with the zero-order hold on A and the Euler step on B, as
//! `selective_scan_fn` of mamba-ssm computes it.)
//!
//! The op is a backend extension, [`SelectiveScanBackend`]:
//! - NdArray and Flex run one fused CPU kernel ([`cpu`]);
//! - `Autodiff<B>` records the op as one graph node with a hand-written backward ([`autodiff`]);
//! - Burn's CubeCL backends (wgpu, CUDA) run two CubeCL kernels ([`cube`], behind the `wgpu` or
//!   `cuda` feature);
//! - [`reference`] is the composed-tensor-op definition the tests check everything against, and
//!   the baseline of the benchmark (`reference::forward`, `reference::backward_composed`).

pub mod autodiff;
pub mod cpu;
#[cfg(feature = "cube")]
pub mod cube;
pub mod reference;

use burn::tensor::ops::FloatTensor;
use burn::tensor::{Tensor, TensorPrimitive, backend::Backend};

/// Why a selective scan cannot run on the given tensors.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SelectiveScanError {
    /// Two inputs disagree on a dimension.
    #[error("selective scan: {input} has shape {actual:?}, expected {expected:?}")]
    Shape {
        /// Name of the offending input.
        input: &'static str,
        /// Its shape.
        actual: Vec<usize>,
        /// The shape the other inputs imply.
        expected: Vec<usize>,
    },
    /// A dimension is zero.
    #[error("selective scan: empty problem (B, K·D, N, L) = {dims:?}")]
    Empty {
        /// `(B, K·D, N, L)`.
        dims: [usize; 4],
    },
    /// `K·D` is not a multiple of the number of directions `K`.
    #[error("selective scan: {channels} channels cannot be split into {directions} directions")]
    Directions {
        /// `K·D` from `u`.
        channels: usize,
        /// `K` from `B`.
        directions: usize,
    },
}

/// The seven inputs of the scan, as backend primitives or tensors.
///
/// `K` directions, `D` channels per direction, `N` state size, `L` sequence length.
#[derive(Debug, Clone)]
pub struct ScanInputs<T> {
    /// Input sequence `u`, `[B, K·D, L]`.
    pub u: T,
    /// Time step before bias and softplus, `[B, K·D, L]`.
    pub delta: T,
    /// `A_log`, `[K·D, N]`; the scan uses `A = −exp(A_log)`.
    pub a_log: T,
    /// Input matrix `B`, `[B, K, N, L]`.
    pub b: T,
    /// Output matrix `C`, `[B, K, N, L]`.
    pub c: T,
    /// Skip weight `D`, `[K·D]`.
    pub d: T,
    /// Time-step bias, `[K·D]`.
    pub delta_bias: T,
}

/// The outputs of the scan.
#[derive(Debug, Clone)]
pub struct ScanOutputs<T> {
    /// Output sequence `y`, `[B, K·D, L]`.
    pub y: T,
    /// State after the last position, `[B, K·D, N]` (not differentiated: it is meant for
    /// continuing a scan recurrently at inference).
    pub last_state: T,
}

/// Gradients of a scalar loss with respect to every input, in the inputs' shapes.
pub type ScanGrads<T> = ScanInputs<T>;

/// Problem sizes of one scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanShape {
    /// Batch size `B`.
    pub batch: usize,
    /// Number of scan directions `K`.
    pub directions: usize,
    /// Channels per direction `D`.
    pub channels: usize,
    /// State size `N`.
    pub state: usize,
    /// Sequence length `L`.
    pub length: usize,
}

impl ScanShape {
    /// The scan at the `small` preset's S4: a 128×512 input gives an 8×32 S4 map (L = 256);
    /// d_model 64 with expand 2 gives D = 128; K = 4 directions, N = 16, batch 1.
    pub const SMALL_S4: ScanShape = ScanShape {
        batch: 1,
        directions: 4,
        channels: 128,
        state: 16,
        length: 256,
    };

    /// The scan at the `paper` preset's S4 (reference code §3.3–3.4): D = 2048, N = 16, K = 4,
    /// a 30×260 S4 map (L = 7800), batch 1.
    pub const PAPER_S4: ScanShape = ScanShape {
        batch: 1,
        directions: 4,
        channels: 2048,
        state: 16,
        length: 30 * 260,
    };

    /// Total channels `K·D`.
    pub fn total_channels(&self) -> usize {
        self.directions * self.channels
    }

    /// Floating-point operations of one forward scan (state update, readout and skip), used to
    /// report GFLOP/s: per (b, kc, l, n) one exp, four multiplies and two adds, counted as 7.
    pub fn forward_flops(&self) -> f64 {
        let elems = self.batch * self.total_channels() * self.length;
        (elems * self.state) as f64 * 7.0 + elems as f64 * 4.0
    }

    fn check<B: Backend>(inputs: &ScanInputs<FloatTensor<B>>) -> Result<Self, SelectiveScanError> {
        use burn::tensor::TensorMetadata;
        let dims = |t: &FloatTensor<B>| t.shape().to_vec();
        let u = dims(&inputs.u);
        let b = dims(&inputs.b);
        let a = dims(&inputs.a_log);
        let expect = |input, actual: Vec<usize>, expected: Vec<usize>| {
            if actual == expected {
                Ok(())
            } else {
                Err(SelectiveScanError::Shape {
                    input,
                    actual,
                    expected,
                })
            }
        };
        let rank = |input, actual: &Vec<usize>, rank: usize| {
            if actual.len() == rank {
                Ok(())
            } else {
                Err(SelectiveScanError::Shape {
                    input,
                    actual: actual.clone(),
                    expected: vec![0; rank],
                })
            }
        };
        rank("u", &u, 3)?;
        rank("b", &b, 4)?;
        rank("a_log", &a, 2)?;
        let (batch, total, length) = (u[0], u[1], u[2]);
        let (directions, state) = (b[1], b[2]);
        if directions == 0 || total % directions != 0 {
            return Err(SelectiveScanError::Directions {
                channels: total,
                directions,
            });
        }
        if [batch, total, state, length].contains(&0) {
            return Err(SelectiveScanError::Empty {
                dims: [batch, total, state, length],
            });
        }
        expect("delta", dims(&inputs.delta), u.clone())?;
        expect("b", b.clone(), vec![batch, directions, state, length])?;
        expect("c", dims(&inputs.c), b)?;
        expect("a_log", a, vec![total, state])?;
        expect("d", dims(&inputs.d), vec![total])?;
        expect("delta_bias", dims(&inputs.delta_bias), vec![total])?;
        Ok(ScanShape {
            batch,
            directions,
            channels: total / directions,
            state,
            length,
        })
    }
}

/// A backend that can run the selective scan.
///
/// Implemented for NdArray and Flex (fused CPU kernel), for `Autodiff<B>` over any implementing
/// `B` (hand-written backward) and, with the `wgpu` feature, for Burn's CubeCL backends.
/// Callers use [`selective_scan`], which checks shapes first; implementations may assume
/// consistent shapes.
pub trait SelectiveScanBackend: Backend {
    /// Forward scan.
    fn selective_scan(inputs: ScanInputs<FloatTensor<Self>>) -> ScanOutputs<FloatTensor<Self>>;

    /// Gradients of every input given the gradient of `y`, recomputing the states.
    fn selective_scan_backward(
        inputs: ScanInputs<FloatTensor<Self>>,
        grad_y: FloatTensor<Self>,
    ) -> ScanGrads<FloatTensor<Self>>;
}

/// The scan inputs as tensors of their natural ranks (see [`ScanInputs`] for the meaning).
#[derive(Debug, Clone)]
pub struct SelectiveScanInput<B: Backend> {
    /// `[B, K·D, L]`
    pub u: Tensor<B, 3>,
    /// `[B, K·D, L]`
    pub delta: Tensor<B, 3>,
    /// `[K·D, N]`
    pub a_log: Tensor<B, 2>,
    /// `[B, K, N, L]`
    pub b: Tensor<B, 4>,
    /// `[B, K, N, L]`
    pub c: Tensor<B, 4>,
    /// `[K·D]`
    pub d: Tensor<B, 1>,
    /// `[K·D]`
    pub delta_bias: Tensor<B, 1>,
}

impl<B: Backend> SelectiveScanInput<B> {
    /// Wraps backend primitives of the natural ranks.
    pub(crate) fn from_primitives(p: ScanInputs<FloatTensor<B>>) -> Self {
        fn wrap<B: Backend, const R: usize>(p: FloatTensor<B>) -> Tensor<B, R> {
            Tensor::from_primitive(TensorPrimitive::Float(p))
        }
        SelectiveScanInput {
            u: wrap(p.u),
            delta: wrap(p.delta),
            a_log: wrap(p.a_log),
            b: wrap(p.b),
            c: wrap(p.c),
            d: wrap(p.d),
            delta_bias: wrap(p.delta_bias),
        }
    }

    /// The backend primitives, for calling [`SelectiveScanBackend`] directly.
    pub fn into_primitives(self) -> ScanInputs<FloatTensor<B>> {
        ScanInputs {
            u: self.u.into_primitive().tensor(),
            delta: self.delta.into_primitive().tensor(),
            a_log: self.a_log.into_primitive().tensor(),
            b: self.b.into_primitive().tensor(),
            c: self.c.into_primitive().tensor(),
            d: self.d.into_primitive().tensor(),
            delta_bias: self.delta_bias.into_primitive().tensor(),
        }
    }
}

/// Runs the selective scan on tensors, after checking that their shapes agree.
///
/// # Shapes
/// - `u`, `delta`: `[B, K·D, L]`
/// - `a_log`: `[K·D, N]`
/// - `b`, `c`: `[B, K, N, L]`
/// - `d`, `delta_bias`: `[K·D]`
/// - output `y`: `[B, K·D, L]`, `last_state`: `[B, K·D, N]`
pub fn selective_scan<B: SelectiveScanBackend>(
    input: SelectiveScanInput<B>,
) -> Result<ScanOutputs<Tensor<B, 3>>, SelectiveScanError> {
    let prims = input.into_primitives();
    ScanShape::check::<B>(&prims)?;
    let out = B::selective_scan(prims);
    Ok(ScanOutputs {
        y: Tensor::from_primitive(TensorPrimitive::Float(out.y)),
        last_state: Tensor::from_primitive(TensorPrimitive::Float(out.last_state)),
    })
}

impl<T> ScanInputs<T> {
    /// Applies `f` to each of the seven fields.
    pub fn map<U>(self, mut f: impl FnMut(T) -> U) -> ScanInputs<U> {
        ScanInputs {
            u: f(self.u),
            delta: f(self.delta),
            a_log: f(self.a_log),
            b: f(self.b),
            c: f(self.c),
            d: f(self.d),
            delta_bias: f(self.delta_bias),
        }
    }
}

/// Numerically stable softplus, `max(x, 0) + ln(1 + e^{−|x|})`, shared by every path so they
/// agree to rounding.
pub(crate) fn softplus<F: num_traits::Float>(x: F) -> F {
    x.max(F::zero()) + (-x.abs()).exp().ln_1p()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;

    type B = NdArray;

    fn inputs(s: ScanShape) -> SelectiveScanInput<B> {
        let dev = Default::default();
        let kd = s.total_channels();
        let n = || Distribution::Normal(0.0, 1.0);
        SelectiveScanInput {
            u: Tensor::random([s.batch, kd, s.length], n(), &dev),
            delta: Tensor::random([s.batch, kd, s.length], n(), &dev),
            a_log: Tensor::random([kd, s.state], n(), &dev),
            b: Tensor::random([s.batch, s.directions, s.state, s.length], n(), &dev),
            c: Tensor::random([s.batch, s.directions, s.state, s.length], n(), &dev),
            d: Tensor::random([kd], n(), &dev),
            delta_bias: Tensor::random([kd], n(), &dev),
        }
    }

    #[test]
    fn output_shapes() {
        let shape = ScanShape {
            batch: 2,
            directions: 2,
            channels: 3,
            state: 4,
            length: 5,
        };
        let out = selective_scan(inputs(shape)).unwrap();
        assert_eq!(out.y.dims(), [2, 6, 5]);
        assert_eq!(out.last_state.dims(), [2, 6, 4]);
    }

    #[test]
    fn mismatched_shapes_are_errors() {
        let shape = ScanShape {
            batch: 1,
            directions: 2,
            channels: 2,
            state: 3,
            length: 4,
        };
        let mut bad = inputs(shape);
        bad.c = Tensor::zeros([1, 2, 3, 5], &Default::default());
        let err = selective_scan(bad).unwrap_err();
        assert!(
            matches!(err, SelectiveScanError::Shape { input: "c", .. }),
            "{err}"
        );

        let mut empty = shape;
        empty.length = 0;
        let err = selective_scan(inputs(empty)).unwrap_err();
        assert!(matches!(err, SelectiveScanError::Empty { .. }), "{err}");

        let mut bad = inputs(shape);
        bad.b = Tensor::zeros([1, 3, 3, 4], &Default::default());
        let err = selective_scan(bad).unwrap_err();
        assert!(
            matches!(err, SelectiveScanError::Directions { .. }),
            "{err}"
        );
    }

    #[test]
    fn softplus_is_stable_and_exact() {
        assert_eq!(softplus(100.0f64), 100.0);
        assert!((softplus(0.0f64) - 2f64.ln()).abs() < 1e-15);
        assert!((softplus(-3.0f64) - (1.0 + (-3.0f64).exp()).ln()).abs() < 1e-15);
        assert!(softplus(-200.0f32) >= 0.0);
    }
}

/// Deterministic inputs and a tolerance check shared by the op's tests.
#[cfg(test)]
pub(crate) mod tests_support {
    use super::{ScanShape, SelectiveScanInput};
    use burn::tensor::backend::AutodiffBackend;
    use burn::tensor::{Element, Tensor, TensorData, backend::Backend};

    /// The input with every tensor tracked for gradients.
    pub(crate) fn tracked<B: AutodiffBackend>(i: SelectiveScanInput<B>) -> SelectiveScanInput<B> {
        SelectiveScanInput {
            u: i.u.require_grad(),
            delta: i.delta.require_grad(),
            a_log: i.a_log.require_grad(),
            b: i.b.require_grad(),
            c: i.c.require_grad(),
            d: i.d.require_grad(),
            delta_bias: i.delta_bias.require_grad(),
        }
    }

    /// The gradients of the seven inputs (in the order u, Δ, A_log, B, C, D, Δ bias), flattened.
    pub(crate) fn input_grads<B: AutodiffBackend>(
        i: &SelectiveScanInput<B>,
        g: &B::Gradients,
    ) -> Vec<Tensor<B::InnerBackend, 1>> {
        vec![
            i.u.grad(g).unwrap().flatten(0, 2),
            i.delta.grad(g).unwrap().flatten(0, 2),
            i.a_log.grad(g).unwrap().flatten(0, 1),
            i.b.grad(g).unwrap().flatten(0, 3),
            i.c.grad(g).unwrap().flatten(0, 3),
            i.d.grad(g).unwrap(),
            i.delta_bias.grad(g).unwrap(),
        ]
    }

    /// Uniform values in `[lo, hi)` from the workspace's seeded generator
    /// ([`omnitrack_data::rng::Rng`]), identical on every backend.
    pub(crate) fn uniform(seed: u64, count: usize, lo: f64, hi: f64) -> Vec<f64> {
        let mut rng = omnitrack_data::rng::Rng::new(seed);
        (0..count).map(|_| rng.uniform(lo, hi)).collect()
    }

    /// `(B, K, D, N, L)` covering L = 1, N = 1, D = 1, odd sizes, batches and a long sequence.
    pub(crate) const SHAPES: [(usize, usize, usize, usize, usize); 6] = [
        (1, 4, 3, 16, 1),
        (2, 1, 5, 1, 7),
        (3, 2, 7, 5, 13),
        (1, 4, 8, 16, 64),
        (2, 3, 1, 3, 2),
        (1, 2, 4, 8, 1500),
    ];

    /// A [`ScanShape`] from a `(B, K, D, N, L)` tuple.
    pub(crate) fn shape(t: (usize, usize, usize, usize, usize)) -> ScanShape {
        ScanShape {
            batch: t.0,
            directions: t.1,
            channels: t.2,
            state: t.3,
            length: t.4,
        }
    }

    /// A tensor in the backend's own float type (Burn 0.21 would otherwise create f32).
    pub(crate) fn tensor<B: Backend, const R: usize>(
        values: Vec<f64>,
        dims: [usize; R],
    ) -> Tensor<B, R> {
        let dtype = <B::FloatElem as Element>::dtype();
        Tensor::from_data(TensorData::new(values, dims), (&Default::default(), dtype))
    }

    /// Inputs in the ranges a trained S6 layer sees: Δ before softplus in [−4, 1], A_log near
    /// ln(1..N), B, C, u in [−1, 1].
    pub(crate) fn random_input<B: Backend>(s: ScanShape, seed: u64) -> SelectiveScanInput<B> {
        let kd = s.total_channels();
        let seq = s.batch * kd * s.length;
        let mat = s.batch * s.directions * s.state * s.length;
        let a_log = uniform(seed + 3, kd * s.state, -0.3, 0.3)
            .into_iter()
            .enumerate()
            .map(|(i, e)| ((i % s.state + 1) as f64).ln() + e)
            .collect();
        SelectiveScanInput {
            u: tensor(uniform(seed, seq, -1.0, 1.0), [s.batch, kd, s.length]),
            delta: tensor(uniform(seed + 1, seq, -4.0, 1.0), [s.batch, kd, s.length]),
            a_log: tensor(a_log, [kd, s.state]),
            b: tensor(
                uniform(seed + 4, mat, -1.0, 1.0),
                [s.batch, s.directions, s.state, s.length],
            ),
            c: tensor(
                uniform(seed + 5, mat, -1.0, 1.0),
                [s.batch, s.directions, s.state, s.length],
            ),
            d: tensor(uniform(seed + 6, kd, 0.5, 1.5), [kd]),
            delta_bias: tensor(uniform(seed + 7, kd, -1.0, 0.0), [kd]),
        }
    }

    /// Asserts `|a − e| ≤ rtol · max(|e|, rms(e))` elementwise: relative, with the tensor's RMS as
    /// the floor near zero crossings.
    pub(crate) fn assert_close<B: Backend, const R: usize>(
        actual: Tensor<B, R>,
        expected: Tensor<B, R>,
        rtol: f64,
        what: &str,
    ) {
        assert_eq!(actual.dims(), expected.dims(), "{what}: shapes");
        let a: Vec<f64> = actual.into_data().iter::<f64>().collect();
        let e: Vec<f64> = expected.into_data().iter::<f64>().collect();
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt();
        for (i, (x, y)) in a.iter().zip(&e).enumerate() {
            let tol = rtol * y.abs().max(rms).max(f64::MIN_POSITIVE);
            assert!(
                (x - y).abs() <= tol,
                "{what}: element {i}: {x} vs {y} (tol {tol:e})"
            );
        }
    }
}
