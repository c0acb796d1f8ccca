//! The selective scan on Burn's wgpu backend, in composed tensor ops: the forward of
//! [`reference::forward`] and the hand-written reverse scan of [`reference::backward_composed`].
//!
//! Why composed ops and not a CubeCL kernel (yet): the composed path is exact, runs on every
//! wgpu device (including Mesa's software Vulkan, which CI uses to prove this path), and reuses
//! the tested reference math. Its cost is `L` sequential steps of small kernels and all `L`
//! states kept during the backward pass (O(B·K·D·N·L) memory). A CubeCL kernel (one invocation
//! per channel looping over `L` with the state in registers, and a chunked reverse scan like
//! [`super::cpu`]) is the replacement needed for GPU training at the paper's sizes.

use burn::backend::wgpu::{BoolElement, CubeBackend, FloatElement, IntElement, WgpuRuntime};
use burn::tensor::ops::FloatTensor;

use super::{
    ScanGrads, ScanInputs, ScanOutputs, SelectiveScanBackend, SelectiveScanInput, reference,
};

impl<F: FloatElement, I: IntElement, BT: BoolElement> SelectiveScanBackend
    for CubeBackend<WgpuRuntime, F, I, BT>
{
    fn selective_scan(inputs: ScanInputs<FloatTensor<Self>>) -> ScanOutputs<FloatTensor<Self>> {
        let out = reference::forward(SelectiveScanInput::<Self>::from_primitives(inputs));
        ScanOutputs {
            y: out.y.into_primitive().tensor(),
            last_state: out.last_state.into_primitive().tensor(),
        }
    }

    fn selective_scan_backward(
        inputs: ScanInputs<FloatTensor<Self>>,
        grad_y: FloatTensor<Self>,
    ) -> ScanGrads<FloatTensor<Self>> {
        reference::backward_composed::<Self>(inputs, grad_y)
    }
}

#[cfg(test)]
mod tests {
    use crate::ops::selective_scan::tests_support::{
        assert_close, input_grads, random_input, shape, tracked,
    };
    use crate::ops::selective_scan::{SelectiveScanInput, selective_scan};
    use burn::backend::{Autodiff, NdArray, Wgpu};
    use burn::tensor::Tensor;
    use burn::tensor::backend::AutodiffBackend;

    /// Small shapes: software Vulkan is slow.
    const SHAPES: [(usize, usize, usize, usize, usize); 3] =
        [(1, 2, 3, 4, 1), (2, 1, 2, 1, 5), (1, 4, 3, 5, 9)];

    fn on_ndarray<const R: usize>(t: Tensor<Wgpu, R>) -> Tensor<NdArray, R> {
        Tensor::from_data(t.into_data(), &Default::default())
    }

    fn loss_grads<B: AutodiffBackend + crate::ops::selective_scan::SelectiveScanBackend>(
        i: SelectiveScanInput<B>,
    ) -> Vec<Tensor<B::InnerBackend, 1>> {
        let i = tracked(i);
        let y = selective_scan(i.clone()).unwrap().y;
        let g = (y.clone() * y).sum().backward();
        input_grads(&i, &g)
    }

    #[test]
    fn wgpu_agrees_with_ndarray() {
        for (seed, &t) in SHAPES.iter().enumerate() {
            let s = shape(t);
            let gpu = selective_scan(random_input::<Wgpu>(s, seed as u64)).unwrap();
            let cpu = selective_scan(random_input::<NdArray>(s, seed as u64)).unwrap();
            assert_close(on_ndarray(gpu.y), cpu.y, 1e-4, &format!("y at {t:?}"));
            assert_close(
                on_ndarray(gpu.last_state),
                cpu.last_state,
                1e-4,
                &format!("h at {t:?}"),
            );
            let gg = loss_grads::<Autodiff<Wgpu>>(random_input(s, seed as u64));
            let gc = loss_grads::<Autodiff<NdArray>>(random_input(s, seed as u64));
            for (i, (a, b)) in gg.into_iter().zip(gc).enumerate() {
                assert_close(on_ndarray(a), b, 1e-4, &format!("grad {i} at {t:?}"));
            }
        }
    }
}
