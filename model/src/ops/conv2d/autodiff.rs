//! `Autodiff<B>` support: the convolution is one graph node, as in Burn's own autodiff, whose
//! weight gradient is the inner backend's [`Conv2dBackend::conv2d_weight_grad`].

use burn::backend::Autodiff;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::ops::{ConvOptions, FloatTensor};

use super::Conv2dBackend;

/// The backward step of a convolution without bias.
#[derive(Debug)]
struct ConvBackward;

/// The backward step of a convolution with bias.
#[derive(Debug)]
struct ConvBiasBackward;

/// What a backward step keeps: the input, the weight and the options.
#[derive(Debug, Clone)]
struct ConvState {
    x: NodeId,
    weight: NodeId,
    options: ConvOptions<2>,
}

/// Registers the input and weight gradients for the parents that track them; `x` and
/// `weight` are the checkpointed inputs, each retrieved once.
fn register_input_and_weight<B: Conv2dBackend>(
    parents: [Option<NodeId>; 2],
    (x, weight): (FloatTensor<B>, FloatTensor<B>),
    grad: &FloatTensor<B>,
    options: &ConvOptions<2>,
    grads: &mut Gradients,
) {
    let [x_parent, weight_parent] = parents;
    if let Some(id) = x_parent {
        let dx = B::conv2d_x_backward(x.clone(), weight.clone(), grad.clone(), options.clone());
        grads.register::<B>(id, dx);
    }
    if let Some(id) = weight_parent {
        let dw = B::conv2d_weight_grad(x, weight, grad.clone(), options.clone());
        grads.register::<B>(id, dw);
    }
}

impl ConvState {
    /// The checkpointed input and weight.
    fn retrieve<B: Conv2dBackend>(
        &self,
        checkpointer: &mut Checkpointer,
    ) -> (FloatTensor<B>, FloatTensor<B>) {
        (
            checkpointer.retrieve_node_output(self.x),
            checkpointer.retrieve_node_output(self.weight),
        )
    }
}

impl<B: Conv2dBackend> Backward<B, 2> for ConvBackward {
    type State = ConvState;

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let parents = ops.parents.map(|p| p.map(|node| node.id));
        let inputs = ops.state.retrieve::<B>(checkpointer);
        register_input_and_weight::<B>(parents, inputs, &grad, &ops.state.options, grads);
    }
}

impl<B: Conv2dBackend> Backward<B, 3> for ConvBiasBackward {
    type State = (ConvState, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let [x_parent, weight_parent, bias_parent] = ops.parents.map(|p| p.map(|node| node.id));
        let (state, bias) = ops.state;
        let (x, weight) = state.retrieve::<B>(checkpointer);
        let bias: FloatTensor<B> = checkpointer.retrieve_node_output(bias);
        let parents = [x_parent, weight_parent];
        register_input_and_weight::<B>(parents, (x.clone(), weight), &grad, &state.options, grads);
        if let Some(id) = bias_parent {
            grads.register::<B>(id, B::conv2d_bias_backward(x, bias, grad));
        }
    }
}

impl<B: Conv2dBackend, C: CheckpointStrategy> Conv2dBackend for Autodiff<B, C> {
    fn conv2d_forward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: Option<FloatTensor<Self>>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let Some(bias) = bias else {
            let nodes = [x.node.clone(), weight.node.clone()];
            return match ConvBackward.prepare::<C>(nodes).compute_bound().stateful() {
                OpsKind::Tracked(mut prep) => {
                    let state = ConvState {
                        x: prep.checkpoint(&x),
                        weight: prep.checkpoint(&weight),
                        options: options.clone(),
                    };
                    let out = B::conv2d_forward(x.primitive, weight.primitive, None, options);
                    prep.finish(state, out)
                }
                OpsKind::UnTracked(prep) => prep.finish(B::conv2d_forward(
                    x.primitive,
                    weight.primitive,
                    None,
                    options,
                )),
            };
        };
        let nodes = [x.node.clone(), weight.node.clone(), bias.node.clone()];
        match ConvBiasBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let state = ConvState {
                    x: prep.checkpoint(&x),
                    weight: prep.checkpoint(&weight),
                    options: options.clone(),
                };
                let bias_state = prep.checkpoint(&bias);
                let out =
                    B::conv2d_forward(x.primitive, weight.primitive, Some(bias.primitive), options);
                prep.finish((state, bias_state), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::conv2d_forward(
                x.primitive,
                weight.primitive,
                Some(bias.primitive),
                options,
            )),
        }
    }

    /// First-order only: computed on the inner backend and returned as a constant.
    fn conv2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::from_inner(B::conv2d_weight_grad(
            x.primitive,
            weight.primitive,
            output_grad.primitive,
            options,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::super::conv2d;
    use super::super::tests_support::{CASES, conv, random};
    use super::Conv2dBackend;
    use burn::backend::{Autodiff, Flex, NdArray};
    use burn::tensor::backend::AutodiffBackend;
    use burn::tensor::{TensorData, Tolerance};

    /// Input, weight and bias gradients of `Σ w ⊙ conv(x)` for a fixed random `w`, through the
    /// op or through Burn's module.
    fn grads<A: AutodiffBackend + Conv2dBackend>(
        case: (usize, usize, usize, usize, usize, bool),
        ours: bool,
    ) -> Vec<TensorData> {
        let c = conv::<A>(case, 1);
        let x = random::<A, 4>([2, case.0, 11, 14], 2).require_grad();
        let out = if ours {
            conv2d(&c, x.clone())
        } else {
            c.forward(x.clone())
        };
        let g = (out.clone() * random::<A, 4>(out.dims(), 3))
            .sum()
            .backward();
        let grad_of = |t: burn::tensor::Tensor<A, 4>| t.grad(&g).map(|t| t.into_data());
        let mut all = vec![grad_of(x), c.weight.grad(&g).map(|t| t.into_data())];
        all.push(
            c.bias
                .as_ref()
                .and_then(|b| b.grad(&g))
                .map(|t| t.into_data()),
        );
        all.into_iter().flatten().collect()
    }

    /// Every case, on NdArray and on Flex, gives Burn's gradients.
    #[test]
    fn gradients_are_burns() {
        fn check<A: AutodiffBackend + Conv2dBackend>() {
            for case in CASES {
                let (ours, burns) = (grads::<A>(case, true), grads::<A>(case, false));
                assert_eq!(ours.len(), 2 + usize::from(case.5), "{case:?}");
                assert_eq!(ours.len(), burns.len(), "{case:?}");
                for (o, b) in ours.iter().zip(&burns) {
                    o.assert_approx_eq::<f32>(b, Tolerance::rel_abs(1e-4, 1e-4));
                }
            }
        }
        check::<Autodiff<NdArray>>();
        check::<Autodiff<Flex>>();
    }
}
