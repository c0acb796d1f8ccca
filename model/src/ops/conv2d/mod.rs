//! `Conv2d`: Burn's 2-D convolution as a backend extension, so that a backend can steer a
//! shape away from a kernel that is slow for it. The backbone's convolutions run through it.
//!
//! Why: for a convolution with at most 4 input and at most 16 output channels, Flex (Burn 0.21)
//! takes a direct path without im2col and gemm (`burn-flex` 0.21, `ops/conv.rs`,
//! `should_use_small_channel_conv`). Burn computes a weight gradient as a convolution of the
//! input with the output gradient as the kernel, the batch taking the place of the channels
//! (`burn-backend` 0.21, `conv2d_weight_grad_no_groups`): at batch 1 that is 1 input channel,
//! `C_out` output channels and a kernel as large as the feature map. So every weight gradient
//! of a layer with 16 output channels, the first stage of the `small` preset's backbone, and
//! the forward pass of its 3 → 16 stem took the direct path, which there accumulates rows of
//! only 3 to 7 elements: a third of the CPU time of a small-preset training run on Flex went
//! to it (docs/results.md, "The first convolutions on Flex").
//!
//! - [`Conv2dBackend`] has Burn's kernels as its defaults; NdArray and the CubeCL backends use
//!   them unchanged.
//! - Flex ([`flex`]) adds zero output channels to such a convolution, so that it takes the
//!   im2col + gemm path, and drops them from the result.
//! - `Autodiff<B>` ([`autodiff`]) records the convolution as one graph node; its weight
//!   gradient is the inner backend's [`Conv2dBackend::conv2d_weight_grad`], its input and bias
//!   gradients are Burn's.

pub mod autodiff;
pub mod flex;

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::ops::{ConvOptions, FloatTensor};
use burn::tensor::{Tensor, TensorPrimitive, backend::Backend};

/// A backend whose 2-D convolution can differ from Burn's in the kernels it picks, never in
/// its result.
pub trait Conv2dBackend: Backend {
    /// The convolution; Burn's `conv2d` unless overridden.
    ///
    /// # Shapes
    /// - `x`: `[batch, in_channels, height, width]`
    /// - `weight`: `[out_channels, in_channels / groups, kernel_h, kernel_w]`
    /// - `bias`: `[out_channels]`
    /// - output: `[batch, out_channels, height', width']`
    fn conv2d_forward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: Option<FloatTensor<Self>>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d(x, weight, bias, options)
    }

    /// The gradient of a loss with respect to `weight`, given its gradient `output_grad`
    /// with respect to the output (shapes as [`Conv2dBackend::conv2d_forward`]); Burn's
    /// unless overridden.
    fn conv2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        Self::conv2d_weight_backward(x, weight, output_grad, options)
    }
}

impl Conv2dBackend for burn::backend::NdArray<f32> {}

impl Conv2dBackend for burn::backend::NdArray<f64> {}

#[cfg(feature = "cube")]
impl<R, F, I, BT> Conv2dBackend for burn_cubecl::CubeBackend<R, F, I, BT>
where
    R: burn_cubecl::CubeRuntime,
    F: burn_cubecl::FloatElement,
    I: burn_cubecl::IntElement,
    BT: burn_cubecl::BoolElement,
{
}

/// `conv` applied to `x` through the backend's [`Conv2dBackend::conv2d_forward`]; the same
/// result as `conv.forward(x)`, which it falls back to for padding other than symmetric.
///
/// # Shapes
/// - `x`: `[batch, in_channels, height, width]`
/// - output: `[batch, out_channels, height', width']`
pub fn conv2d<B: Conv2dBackend>(conv: &Conv2d<B>, x: Tensor<B, 4>) -> Tensor<B, 4> {
    let padding = match conv.padding {
        PaddingConfig2d::Valid => [0, 0],
        PaddingConfig2d::Explicit(top, left, bottom, right) if top == bottom && left == right => {
            [top, left]
        }
        _ => return conv.forward(x),
    };
    let options = ConvOptions::new(conv.stride, padding, conv.dilation, conv.groups);
    let out = B::conv2d_forward(
        x.into_primitive().tensor(),
        conv.weight.val().into_primitive().tensor(),
        conv.bias
            .as_ref()
            .map(|b| b.val().into_primitive().tensor()),
        options,
    );
    Tensor::from_primitive(TensorPrimitive::Float(out))
}

#[cfg(test)]
pub(crate) mod tests_support {
    pub(crate) use crate::ops::selective_scan::tests_support::{tensor, uniform};
    use burn::module::Param;
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::{Conv2d, Conv2dConfig};
    use burn::tensor::Tensor;
    use burn::tensor::backend::Backend;

    /// The convolutions the tests run: `(in, out, kernel, stride, groups, bias)`. The first
    /// four take Flex's direct path in the forward pass or in their weight gradient at
    /// batch 2; the others do not.
    pub(crate) const CASES: [(usize, usize, usize, usize, usize, bool); 7] = [
        (3, 16, 7, 2, 1, false),
        (16, 16, 3, 1, 1, false),
        (4, 9, 3, 1, 1, true),
        (2, 1, 3, 1, 1, true),
        (16, 32, 1, 2, 1, false),
        (6, 6, 3, 1, 6, true),
        (5, 17, 3, 1, 1, false),
    ];

    /// A convolution of one case with padding `kernel / 2` and weights and bias drawn from
    /// `seed` (not from the backend's generator, which tests running alongside share).
    pub(crate) fn conv<B: Backend>(
        case: (usize, usize, usize, usize, usize, bool),
        seed: u64,
    ) -> Conv2d<B> {
        let (c_in, c_out, k, stride, groups, bias) = case;
        let p = k / 2;
        let mut conv = Conv2dConfig::new([c_in, c_out], [k, k])
            .with_stride([stride, stride])
            .with_groups(groups)
            .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
            .with_bias(bias)
            .init(&Default::default());
        let dims = conv.weight.dims();
        conv.weight = Param::from_tensor(random(dims, seed));
        conv.bias = conv
            .bias
            .map(|_| Param::from_tensor(random([c_out], seed + 1)));
        conv
    }

    /// Values uniform in [−1, 1) drawn from `seed`.
    pub(crate) fn random<B: Backend, const R: usize>(dims: [usize; R], seed: u64) -> Tensor<B, R> {
        tensor(uniform(seed, dims.iter().product(), -1.0, 1.0), dims)
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::{CASES, conv, random};
    use super::*;
    use burn::backend::{Flex, NdArray};
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Tolerance;

    /// Through the op, every case gives Burn's output, on NdArray and on Flex (whose direct
    /// path is replaced for the first cases).
    #[test]
    fn forward_is_burns_convolution() {
        fn check<B: Conv2dBackend>() {
            for (i, case) in CASES.into_iter().enumerate() {
                let c = conv::<B>(case, i as u64);
                let x = random::<B, 4>([2, case.0, 9, 13], 100 + i as u64);
                let ours = conv2d(&c, x.clone()).into_data();
                ours.assert_approx_eq::<f32>(&c.forward(x).into_data(), Tolerance::default());
            }
        }
        check::<NdArray>();
        check::<Flex>();
    }

    /// `Same` padding is not one `ConvOptions` padding; the op hands it to Burn's module.
    #[test]
    fn same_padding_falls_back_to_burns_module() {
        let c = Conv2dConfig::new([2, 3], [2, 2])
            .with_padding(PaddingConfig2d::Same)
            .init::<Flex>(&Default::default());
        let x = random::<Flex, 4>([1, 2, 5, 6], 3);
        let ours = conv2d(&c, x.clone());
        assert_eq!(ours.dims(), [1, 3, 5, 6]);
        ours.into_data()
            .assert_approx_eq::<f32>(&c.forward(x).into_data(), Tolerance::default());
    }
}
