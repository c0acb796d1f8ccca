//! The bilinear sampling on Burn's wgpu backend: the forward in composed tensor ops
//! ([`reference`], four gathers on the device), the backward by the CPU kernel on host copies.
//!
//! Why the backward is not composed: differentiating the gathers means running `Autodiff<Wgpu>`
//! inside the backward pass of an `Autodiff<Wgpu>` graph, which re-enters the autodiff runtime
//! and blocks. The host round trip is exact and runs on every wgpu device (including Mesa's
//! software Vulkan, which CI uses to prove this path); a CubeCL kernel with one invocation per
//! (sample, channel block) is the replacement needed for GPU training at the paper's sizes.

use burn::backend::wgpu::{BoolElement, CubeBackend, FloatElement, IntElement, WgpuRuntime};
use burn::tensor::ops::FloatTensor;
use burn::tensor::{Tensor, TensorPrimitive};

use super::{BilinearSamplingBackend, cpu, reference};

type Gpu<F, I, BT> = CubeBackend<WgpuRuntime, F, I, BT>;

fn wrap<F: FloatElement, I: IntElement, BT: BoolElement, const R: usize>(
    p: FloatTensor<Gpu<F, I, BT>>,
) -> Tensor<Gpu<F, I, BT>, R> {
    Tensor::from_primitive(TensorPrimitive::Float(p))
}

impl<F: FloatElement, I: IntElement, BT: BoolElement> BilinearSamplingBackend for Gpu<F, I, BT> {
    fn bilinear_sample(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
    ) -> FloatTensor<Self> {
        reference::forward(wrap::<F, I, BT, 3>(value), wrap(loc), levels)
            .into_primitive()
            .tensor()
    }

    fn bilinear_sample_backward(
        value: FloatTensor<Self>,
        loc: FloatTensor<Self>,
        levels: &[(usize, usize)],
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        cpu::backward::<Self>(value, loc, levels, grad_out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::bilinear_sample;
    use super::super::tests_support::{LEVELS, assert_close, problem, tensor};
    use burn::backend::{Autodiff, NdArray, Wgpu};
    use burn::tensor::Tensor;
    use burn::tensor::backend::Backend;

    fn on_ndarray<Bk: Backend, const R: usize>(t: Tensor<Bk, R>) -> Tensor<NdArray, R> {
        tensor(t.to_data().iter::<f64>().collect(), t.dims())
    }

    #[test]
    fn wgpu_agrees_with_ndarray() {
        let (gv, gl) = problem::<Autodiff<Wgpu>>(2, 6, 3, 8);
        let (cv, cl) = problem::<Autodiff<NdArray>>(2, 6, 3, 8);
        let (gv, gl) = (gv.require_grad(), gl.require_grad());
        let (cv, cl) = (cv.require_grad(), cl.require_grad());
        let go = bilinear_sample(gv.clone(), gl.clone(), &LEVELS);
        let co = bilinear_sample(cv.clone(), cl.clone(), &LEVELS);
        assert_close(
            on_ndarray(go.clone()),
            on_ndarray(co.clone()),
            1e-4,
            "samples",
        );
        let gg = (go.clone() * go).sum().backward();
        let cg = (co.clone() * co).sum().backward();
        assert_close(
            on_ndarray(gv.grad(&gg).unwrap()),
            on_ndarray(cv.grad(&cg).unwrap()),
            1e-4,
            "d value",
        );
        assert_close(
            on_ndarray(gl.grad(&gg).unwrap()),
            on_ndarray(cl.grad(&cg).unwrap()),
            1e-4,
            "d loc",
        );
    }
}
