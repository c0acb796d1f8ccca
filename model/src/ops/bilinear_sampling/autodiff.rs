//! `Autodiff<B>` support: the sampling is one graph node whose backward calls the inner
//! backend's [`BilinearSamplingBackend::bilinear_sample_backward`].

use burn::backend::Autodiff;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::ops::FloatTensor;

use super::BilinearSamplingBackend;

/// The backward step of the sampling node.
#[derive(Debug)]
struct SampleBackward;

/// What the backward step keeps: its two inputs and the level sizes.
#[derive(Debug, Clone)]
struct SampleState {
    value: NodeId,
    loc: NodeId,
    levels: Vec<(usize, usize)>,
}

impl<B: BilinearSamplingBackend> Backward<B, 2> for SampleBackward {
    type State = SampleState;

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad_out = grads.consume::<B>(&ops.node);
        let value = checkpointer.retrieve_node_output(ops.state.value);
        let loc = checkpointer.retrieve_node_output(ops.state.loc);
        let (d_value, d_loc) = B::bilinear_sample_backward(value, loc, &ops.state.levels, grad_out);
        let [value_parent, loc_parent] = ops.parents;
        for (parent, grad) in [(value_parent, d_value), (loc_parent, d_loc)] {
            if let Some(node) = parent {
                grads.register::<B>(node.id, grad);
            }
        }
    }
}

impl<B: BilinearSamplingBackend, C: CheckpointStrategy> BilinearSamplingBackend for Autodiff<B, C> {
    fn bilinear_sample(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
    ) -> FloatTensor<Self> {
        let nodes = [value.node.clone(), loc.node.clone()];
        match SampleBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let state = SampleState {
                    value: prep.checkpoint(&value),
                    loc: prep.checkpoint(&loc),
                    levels: levels.to_vec(),
                };
                prep.finish(
                    state,
                    B::bilinear_sample(value.primitive, loc.primitive, levels),
                )
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::bilinear_sample(value.primitive, loc.primitive, levels))
            }
        }
    }

    /// First-order only: the gradients are computed on the inner backend and returned as
    /// constants.
    fn bilinear_sample_backward(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let (d_value, d_loc) =
            B::bilinear_sample_backward(value.primitive, loc.primitive, levels, grad_out.primitive);
        (Self::from_inner(d_value), Self::from_inner(d_loc))
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests_support::{LEVELS, assert_close, problem, tensor, uniform};
    use super::super::{BilinearSamplingBackend, bilinear_sample, reference};
    use burn::backend::{Autodiff, Flex, NdArray};
    use burn::tensor::Tensor;
    use burn::tensor::backend::{AutodiffBackend, Backend};

    /// Gradients of `Σ w ⊙ sample(value, loc)` for a fixed random `w`.
    fn grads<A: AutodiffBackend + BilinearSamplingBackend>(
        fused: bool,
        seed: u64,
    ) -> (Tensor<A::InnerBackend, 3>, Tensor<A::InnerBackend, 4>) {
        let (n, m, c) = (3, 11, 4);
        let (value, loc) = problem::<A>(n, m, c, seed);
        let (value, loc) = (value.require_grad(), loc.require_grad());
        let out = if fused {
            bilinear_sample(value.clone(), loc.clone(), &LEVELS)
        } else {
            reference::forward(value.clone(), loc.clone(), &LEVELS)
        };
        let dims = out.dims();
        let w: Tensor<A, 4> = tensor(uniform(seed + 7, dims.iter().product(), -1.0, 1.0), dims);
        let g = (out * w).sum().backward();
        (value.grad(&g).unwrap(), loc.grad(&g).unwrap())
    }

    fn on_f64<Bk: Backend, const R: usize>(t: Tensor<Bk, R>) -> Tensor<NdArray<f64>, R> {
        tensor(t.to_data().iter::<f64>().collect(), t.dims())
    }

    #[test]
    fn the_graph_node_gives_the_reference_gradients() {
        // f32: see the note on `B` in the tests of `cpu.rs`.
        type A = Autodiff<NdArray>;
        let (fv, fl) = grads::<A>(true, 1);
        let (rv, rl) = grads::<A>(false, 1);
        assert_close(fv, rv, 1e-5, "d value");
        assert_close(fl, rl, 1e-5, "d loc");
    }

    #[test]
    fn flex_gradients_agree_with_ndarray() {
        let (nv, nl) = grads::<Autodiff<NdArray>>(true, 2);
        let (fv, fl) = grads::<Autodiff<Flex>>(true, 2);
        assert_close(on_f64(fv), on_f64(nv), 1e-5, "d value");
        assert_close(on_f64(fl), on_f64(nl), 1e-5, "d loc");
    }

    /// Central differences in f64 on every element of both inputs, at locations away from the
    /// pixel-grid lines where the sampling is not differentiable.
    #[test]
    fn gradients_match_finite_differences() {
        type Inner = NdArray<f64>;
        let (value, loc) = problem::<Inner>(2, 5, 3, 4);
        let dims = [2, 5, LEVELS.len(), 3];
        let w: Tensor<Inner, 4> = tensor(uniform(5, dims.iter().product(), -1.0, 1.0), dims);
        let f = |v: Tensor<Inner, 3>, l: Tensor<Inner, 4>| -> f64 {
            (bilinear_sample(v, l, &LEVELS) * w.clone())
                .sum()
                .into_scalar()
        };
        let (tv, tl) = (
            Tensor::<Autodiff<Inner>, 3>::from_inner(value.clone()).require_grad(),
            Tensor::<Autodiff<Inner>, 4>::from_inner(loc.clone()).require_grad(),
        );
        let wa = Tensor::<Autodiff<Inner>, 4>::from_inner(w.clone());
        let g = (bilinear_sample(tv.clone(), tl.clone(), &LEVELS) * wa)
            .sum()
            .backward();
        let analytic_v: Vec<f64> = tv.grad(&g).unwrap().to_data().iter().collect();
        let numeric_v = central_differences(&value, |v| f(v, loc.clone()));
        let analytic_l: Vec<f64> = tl.grad(&g).unwrap().to_data().iter().collect();
        let numeric_l = central_differences(&loc, |l| f(value.clone(), l));
        for (i, (fd, a)) in numeric_v.iter().zip(&analytic_v).enumerate() {
            assert!((fd - a).abs() < 1e-6, "value {i}: {fd} vs {a}");
        }
        for (i, (fd, a)) in numeric_l.iter().zip(&analytic_l).enumerate() {
            assert!(
                (fd - a).abs() < 1e-5 * fd.abs().max(1.0),
                "loc {i}: {fd} vs {a}"
            );
        }
    }

    /// `∂f/∂x_i` by central differences (step 1e-6) for every element of `x`.
    fn central_differences<const R: usize>(
        x: &Tensor<NdArray<f64>, R>,
        f: impl Fn(Tensor<NdArray<f64>, R>) -> f64,
    ) -> Vec<f64> {
        let eps = 1e-6;
        let base: Vec<f64> = x.to_data().iter().collect();
        let at = |i: usize, d: f64| {
            let mut v = base.clone();
            v[i] += d;
            tensor::<NdArray<f64>, R>(v, x.dims())
        };
        (0..base.len())
            .map(|i| (f(at(i, eps)) - f(at(i, -eps))) / (2.0 * eps))
            .collect()
    }
}
