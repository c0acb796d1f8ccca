//! The selective scan composed from ordinary tensor ops: one step of the recurrence per sequence
//! position on the whole `[B, K·D, N]` state.
//!
//! It is the definition the fused kernels are tested against (forward values, and gradients
//! through Burn's own autodiff), and the path of backends without a fused kernel. It runs `L`
//! small steps and, under autodiff, keeps every step's state: O(B·K·D·N·L) memory.

use burn::backend::Autodiff;
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::ops::FloatTensor;
use burn::tensor::{Tensor, TensorPrimitive, backend::Backend};

use super::{ScanGrads, ScanInputs, ScanOutputs, SelectiveScanInput};

/// Softplus on tensors with the same stable formula as the kernels.
fn softplus<B: Backend, const R: usize>(x: Tensor<B, R>) -> Tensor<B, R> {
    x.clone().clamp_min(0.0) + x.abs().neg().exp().log1p()
}

/// Broadcasts a per-direction `[B, K, N, 1]` column to every channel: `[B, K·D, N]`.
fn per_channel<B: Backend>(column: Tensor<B, 4>, channels: usize) -> Tensor<B, 3> {
    let [batch, directions, state, _] = column.dims();
    column
        .reshape([batch, directions, 1, state])
        .expand([batch, directions, channels, state])
        .reshape([batch, directions * channels, state])
}

/// Forward scan by composed tensor ops.
///
/// # Shapes
/// As [`super::selective_scan`].
pub fn forward<B: Backend>(input: SelectiveScanInput<B>) -> ScanOutputs<Tensor<B, 3>> {
    let [batch, total, length] = input.u.dims();
    let [_, directions, state, _] = input.b.dims();
    let channels = total / directions;
    let delta = softplus(input.delta + input.delta_bias.reshape([1, total, 1]));
    let a = input.a_log.exp().neg().unsqueeze_dim::<3>(0);
    let mut h = Tensor::<B, 3>::zeros([batch, total, state], (&input.u.device(), input.u.dtype()));
    let mut ys = Vec::with_capacity(length);
    for l in 0..length {
        let d_l = delta.clone().slice([0..batch, 0..total, l..l + 1]);
        let u_l = input.u.clone().slice([0..batch, 0..total, l..l + 1]);
        let pick = |m: &Tensor<B, 4>| {
            per_channel(
                m.clone()
                    .slice([0..batch, 0..directions, 0..state, l..l + 1]),
                channels,
            )
        };
        let decay = (d_l.clone() * a.clone()).exp();
        h = decay * h + (d_l * u_l) * pick(&input.b);
        ys.push((h.clone() * pick(&input.c)).sum_dim(2));
    }
    let y = Tensor::cat(ys, 2) + input.u * input.d.reshape([1, total, 1]);
    ScanOutputs { y, last_state: h }
}

fn float<B: Backend, const R: usize>(p: FloatTensor<B>) -> Tensor<B, R> {
    Tensor::from_primitive(TensorPrimitive::Float(p))
}

/// Gradients of `Σ y ⊙ grad_y` with respect to every input, by running [`forward`] under
/// Burn's autodiff (the test oracle).
pub fn backward<B: Backend>(
    inputs: ScanInputs<FloatTensor<B>>,
    grad_y: FloatTensor<B>,
) -> ScanGrads<FloatTensor<B>> {
    fn tracked<B: Backend, const R: usize>(p: FloatTensor<B>) -> Tensor<Autodiff<B>, R> {
        Tensor::from_inner(float(p)).require_grad()
    }
    let input = SelectiveScanInput::<Autodiff<B>> {
        u: tracked(inputs.u),
        delta: tracked(inputs.delta),
        a_log: tracked(inputs.a_log),
        b: tracked(inputs.b),
        c: tracked(inputs.c),
        d: tracked(inputs.d),
        delta_bias: tracked(inputs.delta_bias),
    };
    let y = forward(input.clone()).y;
    let grads = (y * Tensor::from_inner(float::<B, 3>(grad_y)))
        .sum()
        .backward();
    ScanInputs {
        u: grad_of(&input.u, &grads),
        delta: grad_of(&input.delta, &grads),
        a_log: grad_of(&input.a_log, &grads),
        b: grad_of(&input.b, &grads),
        c: grad_of(&input.c, &grads),
        d: grad_of(&input.d, &grads),
        delta_bias: grad_of(&input.delta_bias, &grads),
    }
}

/// The hand-written reverse scan in composed tensor ops, for backends without a fused kernel.
/// It needs no autodiff (so it can run inside an autodiff backward pass) and keeps all `L`
/// states: O(B·K·D·N·L) memory.
pub fn backward_composed<B: Backend>(
    inputs: ScanInputs<FloatTensor<B>>,
    grad_y: FloatTensor<B>,
) -> ScanGrads<FloatTensor<B>> {
    let i = SelectiveScanInput::<B>::from_primitives(inputs);
    let gy: Tensor<B, 3> = float(grad_y);
    let [batch, total, length] = i.u.dims();
    let [_, k, n, _] = i.b.dims();
    let ch = total / k;
    let x = i.delta + i.delta_bias.reshape([1, total, 1]);
    let delta = softplus(x.clone());
    let a = i.a_log.exp().neg().unsqueeze_dim::<3>(0);
    let at = |t: &Tensor<B, 3>, l: usize| t.clone().slice([0..batch, 0..total, l..l + 1]);
    let pick = |m: &Tensor<B, 4>, l: usize| {
        per_channel(m.clone().slice([0..batch, 0..k, 0..n, l..l + 1]), ch)
    };
    // Per direction: sum over its D channels, [B, K·D, N] -> [B, K, N, 1].
    let per_direction = |g: Tensor<B, 3>| {
        g.reshape([batch, k, ch, n])
            .sum_dim(2)
            .reshape([batch, k, n, 1])
    };
    let zeros = Tensor::<B, 3>::zeros([batch, total, n], (&i.u.device(), i.u.dtype()));
    let mut states = Vec::with_capacity(length);
    let mut h = zeros.clone();
    for l in 0..length {
        let d_l = at(&delta, l);
        h = (d_l.clone() * a.clone()).exp() * h + (d_l * at(&i.u, l)) * pick(&i.b, l);
        states.push(h.clone());
    }
    let mut gh = zeros.clone();
    let mut ga = zeros;
    let (mut gu, mut gdelta, mut gb, mut gc) = (vec![], vec![], vec![], vec![]);
    for l in (0..length).rev() {
        let (d_l, u_l, gy_l) = (at(&delta, l), at(&i.u, l), at(&gy, l));
        let (b_l, c_l) = (pick(&i.b, l), pick(&i.c, l));
        let decay = (d_l.clone() * a.clone()).exp();
        gh = gh + gy_l.clone() * c_l;
        gc.push(per_direction(gy_l.clone() * states[l].clone()));
        gb.push(per_direction(gh.clone() * (d_l.clone() * u_l.clone())));
        let g_decay = match l {
            0 => gh.clone().zeros_like(),
            _ => gh.clone() * states[l - 1].clone() * decay.clone(),
        };
        gdelta.push(
            (gh.clone() * u_l.clone() * b_l.clone() + g_decay.clone() * a.clone()).sum_dim(2),
        );
        gu.push(
            (gh.clone() * d_l.clone() * b_l).sum_dim(2) + gy_l * i.d.clone().reshape([1, total, 1]),
        );
        ga = ga + g_decay * d_l;
        gh = gh * decay;
    }
    let rev = |mut v: Vec<Tensor<B, 3>>| {
        v.reverse();
        Tensor::cat(v, 2)
    };
    let rev4 = |mut v: Vec<Tensor<B, 4>>| {
        v.reverse();
        Tensor::cat(v, 3)
    };
    // d softplus(x)/dx = σ(x).
    let g_x = rev(gdelta) * burn::tensor::activation::sigmoid(x);
    let over_batch_and_length = |t: Tensor<B, 3>| t.sum_dim(2).sum_dim(0).reshape([total]);
    let g_d = over_batch_and_length(gy * i.u);
    ScanInputs {
        u: rev(gu).into_primitive().tensor(),
        delta: g_x.clone().into_primitive().tensor(),
        a_log: (ga.sum_dim(0).squeeze_dim::<2>(0) * a.squeeze_dim::<2>(0))
            .into_primitive()
            .tensor(),
        b: rev4(gb).into_primitive().tensor(),
        c: rev4(gc).into_primitive().tensor(),
        d: g_d.into_primitive().tensor(),
        delta_bias: over_batch_and_length(g_x).into_primitive().tensor(),
    }
}

/// The gradient of a tracked tensor; zeros when the loss does not depend on it.
fn grad_of<B: Backend, const R: usize>(
    t: &Tensor<Autodiff<B>, R>,
    grads: &<Autodiff<B> as AutodiffBackend>::Gradients,
) -> FloatTensor<B> {
    t.grad(grads)
        .unwrap_or_else(|| t.clone().inner().zeros_like())
        .into_primitive()
        .tensor()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::selective_scan::tests_support::tensor;
    use burn::backend::NdArray;

    type B = NdArray<f64>;

    /// One channel, N = 1, hand-computed: h_l = e^{Δa} h_{l−1} + Δ u_l b_l, y = c h + d u.
    #[test]
    fn matches_hand_computed_recurrence() {
        let (u, dt, a_log, b, c, d, bias) = (
            [1.0, -2.0, 0.5],
            [0.3, -0.7, 1.2],
            0.2,
            [0.4, 1.5, -1.0],
            [2.0, -0.5, 0.25],
            0.7,
            0.1,
        );
        let input = SelectiveScanInput::<B> {
            u: tensor(u.to_vec(), [1, 1, 3]),
            delta: tensor(dt.to_vec(), [1, 1, 3]),
            a_log: tensor(vec![a_log], [1, 1]),
            b: tensor(b.to_vec(), [1, 1, 1, 3]),
            c: tensor(c.to_vec(), [1, 1, 1, 3]),
            d: tensor(vec![d], [1]),
            delta_bias: tensor(vec![bias], [1]),
        };
        let out = forward(input);
        let a = -f64::exp(a_log);
        let mut h = 0.0;
        let mut expected = vec![];
        for l in 0..3 {
            let delta = super::super::softplus(dt[l] + bias);
            h = (delta * a).exp() * h + delta * u[l] * b[l];
            expected.push(c[l] * h + d * u[l]);
        }
        let y = out.y.into_data().to_vec::<f64>().unwrap();
        for (got, want) in y.iter().zip(&expected) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        let last = out.last_state.into_data().to_vec::<f64>().unwrap();
        assert!((last[0] - h).abs() < 1e-12);
    }

    #[test]
    fn composed_backward_matches_autodiff() {
        use crate::ops::selective_scan::tests_support::{
            SHAPES, assert_close, random_input, shape, tensor, uniform,
        };
        for (seed, &t) in SHAPES.iter().enumerate() {
            let s = shape(t);
            let prims = |i: SelectiveScanInput<B>| ScanInputs {
                u: i.u.into_primitive().tensor(),
                delta: i.delta.into_primitive().tensor(),
                a_log: i.a_log.into_primitive().tensor(),
                b: i.b.into_primitive().tensor(),
                c: i.c.into_primitive().tensor(),
                d: i.d.into_primitive().tensor(),
                delta_bias: i.delta_bias.into_primitive().tensor(),
            };
            let dims = [s.batch, s.total_channels(), s.length];
            let gy = || {
                tensor::<B, 3>(
                    uniform(50 + seed as u64, dims.iter().product(), -1.0, 1.0),
                    dims,
                )
                .into_primitive()
                .tensor()
            };
            let by_hand = backward_composed::<B>(prims(random_input(s, seed as u64)), gy());
            let oracle = backward::<B>(prims(random_input(s, seed as u64)), gy());
            let flat = |p| Tensor::<B, 1>::from_primitive(TensorPrimitive::Float(p));
            let pairs = [
                (by_hand.u, oracle.u),
                (by_hand.delta, oracle.delta),
                (by_hand.a_log, oracle.a_log),
                (by_hand.b, oracle.b),
                (by_hand.c, oracle.c),
                (by_hand.d, oracle.d),
                (by_hand.delta_bias, oracle.delta_bias),
            ];
            for (j, (h, o)) in pairs.into_iter().enumerate() {
                let (h, o) = (flat(h), flat(o));
                let n = h.shape().num_elements();
                assert_close(
                    h.reshape([n]),
                    o.reshape([n]),
                    1e-6,
                    &format!("input {j} at {t:?}"),
                );
            }
        }
    }
}
