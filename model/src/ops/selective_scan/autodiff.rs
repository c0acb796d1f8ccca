//! `Autodiff<B>` support: the scan is one graph node whose backward calls the inner backend's
//! [`SelectiveScanBackend::selective_scan_backward`].
//!
//! The node keeps only its seven inputs (checkpointed like any Burn op input); the states are
//! recomputed by the backward kernel, so no `[B, K·D, N, L]` tensor is ever stored.

use burn::backend::Autodiff;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::ops::FloatTensor;

use super::{ScanGrads, ScanInputs, ScanOutputs, SelectiveScanBackend};

/// The backward step of the scan node.
#[derive(Debug)]
struct ScanBackward;

impl<B: SelectiveScanBackend> Backward<B, 7> for ScanBackward {
    type State = ScanInputs<NodeId>;

    fn backward(
        self,
        ops: Ops<Self::State, 7>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad_y = grads.consume::<B>(&ops.node);
        let inputs = ops.state.map(|id| checkpointer.retrieve_node_output(id));
        let g = B::selective_scan_backward(inputs, grad_y);
        let [u, delta, a_log, b, c, d, delta_bias] = ops.parents;
        let pairs = [
            (u, g.u),
            (delta, g.delta),
            (a_log, g.a_log),
            (b, g.b),
            (c, g.c),
            (d, g.d),
            (delta_bias, g.delta_bias),
        ];
        for (parent, grad) in pairs {
            if let Some(node) = parent {
                grads.register::<B>(node.id, grad);
            }
        }
    }
}

impl<B: SelectiveScanBackend, C: CheckpointStrategy> SelectiveScanBackend for Autodiff<B, C> {
    fn selective_scan(inputs: ScanInputs<FloatTensor<Self>>) -> ScanOutputs<FloatTensor<Self>> {
        let nodes = [
            inputs.u.node.clone(),
            inputs.delta.node.clone(),
            inputs.a_log.node.clone(),
            inputs.b.node.clone(),
            inputs.c.node.clone(),
            inputs.d.node.clone(),
            inputs.delta_bias.node.clone(),
        ];
        match ScanBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = ScanInputs {
                    u: prep.checkpoint(&inputs.u),
                    delta: prep.checkpoint(&inputs.delta),
                    a_log: prep.checkpoint(&inputs.a_log),
                    b: prep.checkpoint(&inputs.b),
                    c: prep.checkpoint(&inputs.c),
                    d: prep.checkpoint(&inputs.d),
                    delta_bias: prep.checkpoint(&inputs.delta_bias),
                };
                let out = B::selective_scan(inputs.map(|t| t.primitive));
                ScanOutputs {
                    y: prep.finish(state, out.y),
                    last_state: Self::from_inner(out.last_state),
                }
            }
            OpsKind::UnTracked(prep) => {
                let out = B::selective_scan(inputs.map(|t| t.primitive));
                ScanOutputs {
                    y: prep.finish(out.y),
                    last_state: Self::from_inner(out.last_state),
                }
            }
        }
    }

    /// First-order only: the gradients are computed on the inner backend and returned as
    /// constants (no second derivatives).
    fn selective_scan_backward(
        inputs: ScanInputs<FloatTensor<Self>>,
        grad_y: FloatTensor<Self>,
    ) -> ScanGrads<FloatTensor<Self>> {
        B::selective_scan_backward(inputs.map(|t| t.primitive), grad_y.primitive)
            .map(Self::from_inner)
    }
}

#[cfg(test)]
mod tests {
    use crate::ops::selective_scan::tests_support::{
        SHAPES, assert_close, input_grads, random_input, shape, tensor, tracked, uniform,
    };
    use crate::ops::selective_scan::{
        ScanShape, SelectiveScanBackend, SelectiveScanInput, reference, selective_scan,
    };
    use burn::backend::{Autodiff, Flex, NdArray};
    use burn::tensor::Tensor;
    use burn::tensor::backend::{AutodiffBackend, Backend};

    /// Makes every input of the scan a tracked leaf.
    /// A fixed random weighting of y, so the loss Σ w ⊙ y probes every output.
    fn weights<B: Backend>(s: ScanShape, seed: u64) -> Tensor<B, 3> {
        let dims = [s.batch, s.total_channels(), s.length];
        tensor(uniform(seed + 100, dims.iter().product(), -1.0, 1.0), dims)
    }

    /// Gradients of Σ w ⊙ y, flattened per input in the order u, Δ, A_log, B, C, D, Δbias.
    fn grads<B: AutodiffBackend + SelectiveScanBackend>(
        input: SelectiveScanInput<B>,
        w: Tensor<B, 3>,
        fused: bool,
    ) -> Vec<Tensor<B::InnerBackend, 1>> {
        let input = tracked(input);
        let y = if fused {
            selective_scan(input.clone()).unwrap().y
        } else {
            reference::forward(input.clone()).y
        };
        let g = (y * w).sum().backward();
        input_grads(&input, &g)
    }

    const NAMES: [&str; 7] = ["u", "delta", "a_log", "b", "c", "d", "delta_bias"];

    fn check_against_reference<B: AutodiffBackend + SelectiveScanBackend>() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let s = shape(t);
            let fused = grads::<B>(random_input(s, seed as u64), weights(s, seed as u64), true);
            let refd = grads::<B>(random_input(s, seed as u64), weights(s, seed as u64), false);
            for ((f, r), name) in fused.into_iter().zip(refd).zip(NAMES) {
                assert_close(f, r, 1e-4, &format!("d{name} at {t:?}"));
            }
        }
    }

    #[test]
    fn gradients_match_reference_autodiff_on_ndarray() {
        check_against_reference::<Autodiff<NdArray>>();
    }

    #[test]
    fn gradients_match_reference_autodiff_in_f64() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let s = shape(t);
            type A = Autodiff<NdArray<f64>>;
            let fused = grads::<A>(random_input(s, seed as u64), weights(s, seed as u64), true);
            let refd = grads::<A>(random_input(s, seed as u64), weights(s, seed as u64), false);
            for ((f, r), name) in fused.into_iter().zip(refd).zip(NAMES) {
                assert_close(f, r, 1e-9, &format!("d{name} at {t:?}"));
            }
        }
    }

    #[test]
    fn flex_gradients_agree_with_ndarray() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let s = shape(t);
            let nd = grads::<Autodiff<NdArray>>(
                random_input(s, seed as u64),
                weights(s, seed as u64),
                true,
            );
            let fx = grads::<Autodiff<Flex>>(
                random_input(s, seed as u64),
                weights(s, seed as u64),
                true,
            );
            for ((f, n), name) in fx.into_iter().zip(nd).zip(NAMES) {
                let f = Tensor::<NdArray, 1>::from_data(f.into_data(), &Default::default());
                assert_close(f, n, 1e-5, &format!("flex d{name} at {t:?}"));
            }
        }
    }

    /// Central differences in f64 on every element of every input.
    #[test]
    fn gradients_match_finite_differences() {
        type Inner = NdArray<f64>;
        let s = shape((2, 2, 3, 4, 6));
        let w = weights::<Inner>(s, 9);
        let loss = |i: SelectiveScanInput<Inner>| -> f64 {
            (selective_scan(i).unwrap().y * w.clone())
                .sum()
                .into_scalar()
        };
        let base = random_input::<Inner>(s, 9);
        let analytic = grads::<Autodiff<Inner>>(random_input(s, 9), weights(s, 9), true);
        let eps = 1e-6;
        for (which, (g, name)) in analytic.into_iter().zip(NAMES).enumerate() {
            let g: Vec<f64> = g.into_data().iter::<f64>().collect();
            for (e, &ge) in g.iter().enumerate() {
                let at = |sign: f64| loss(perturb(base.clone(), which, e, sign * eps));
                let fd = (at(1.0) - at(-1.0)) / (2.0 * eps);
                let tol = 1e-6 * fd.abs().max(1.0);
                assert!(
                    (fd - ge).abs() <= tol,
                    "d{name}[{e}]: fd {fd} vs analytic {ge}"
                );
            }
        }
    }

    /// Adds `delta` to element `e` of input number `which`.
    fn perturb<B: Backend>(
        mut i: SelectiveScanInput<B>,
        which: usize,
        e: usize,
        delta: f64,
    ) -> SelectiveScanInput<B> {
        fn bump<B: Backend, const R: usize>(t: Tensor<B, R>, e: usize, delta: f64) -> Tensor<B, R> {
            let dims = t.dims();
            let mut v: Vec<f64> = t.into_data().iter::<f64>().collect();
            v[e] += delta;
            tensor(v, dims)
        }
        match which {
            0 => i.u = bump(i.u, e, delta),
            1 => i.delta = bump(i.delta, e, delta),
            2 => i.a_log = bump(i.a_log, e, delta),
            3 => i.b = bump(i.b, e, delta),
            4 => i.c = bump(i.c, e, delta),
            5 => i.d = bump(i.d, e, delta),
            _ => i.delta_bias = bump(i.delta_bias, e, delta),
        }
        i
    }

    #[test]
    fn last_state_is_a_constant_and_y_still_trains() {
        type A = Autodiff<NdArray>;
        let s = shape((1, 2, 2, 3, 5));
        let input = tracked(random_input::<A>(s, 1));
        let out = selective_scan(input.clone()).unwrap();
        let g = (out.y.sum() + out.last_state.sum()).backward();
        // Only y contributes: the gradient equals that of Σ y alone.
        let alone = grads::<A>(
            random_input(s, 1),
            Tensor::ones([1, 4, 5], &Default::default()),
            true,
        );
        assert_close(
            input.u.grad(&g).unwrap().flatten(0, 2),
            alone[0].clone(),
            1e-6,
            "du",
        );
    }
}
