//! The BatchNorm modes of the backbone, and a convolution with the norm after it in each mode:
//! batch statistics, frozen running statistics (with or without a trainable affine map), each
//! frame's own statistics at inference, or folded into the convolution once for inference.

use burn::module::{Param, RunningState};
use burn::nn::BatchNorm;
use burn::nn::conv::Conv2d;
use burn::prelude::*;

use super::batch_stats::{batch_norm_own, batch_norm_train, channel_affine};
use crate::ops::conv2d::{Conv2dBackend, conv2d};

/// How the BatchNorm layers normalise.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum BatchNormMode {
    /// Burn's behaviour: batch statistics (and running-average updates) when autodiff is on,
    /// running statistics otherwise.
    Batch,
    /// Always the stored running statistics, never updated; γ and β stay trainable. For batch-1
    /// training on pretrained weights, where batch statistics of one image are too noisy.
    FrozenStats,
    /// The running statistics and γ, β all fixed, as DETR-family trainers freeze the BatchNorm
    /// of an ImageNet backbone: batch-1 statistics are too noisy to learn from, and the
    /// pretrained affine map is kept with them. No gradient reaches γ or β.
    Frozen,
    /// The statistics of the input itself, with autodiff or without, and the running averages
    /// never updated: at inference each frame is normalised as batch-1 training normalised it.
    /// On worlds unlike the training frames, running averages describe the wrong images
    /// (docs/results.md, "BatchNorm at batch 1"). Set by
    /// [`ResNet::with_frame_statistics`](super::ResNet::with_frame_statistics).
    FrameStats,
    /// Already folded into the convolutions by
    /// [`ResNet::fold_batchnorm`](super::ResNet::fold_batchnorm): the norms are skipped. For
    /// inference only.
    Folded,
}

/// A convolution and the BatchNorm after it. Without autodiff (inference) the BatchNorm uses
/// its running statistics in every mode but [`BatchNormMode::FrameStats`], so it is folded
/// into the convolution's kernel and bias: one convolution instead of a convolution and four
/// broadcast element-wise passes over its output, which took about a quarter of a
/// small-preset inference frame on Flex.
///
/// # Shapes
/// - `x`: `[batch, in_channels, height, width]`
/// - output: `[batch, out_channels, height', width']`, as `conv` gives
pub(super) fn conv_norm<B: Conv2dBackend>(
    conv: &Conv2d<B>,
    bn: &BatchNorm<B>,
    x: Tensor<B, 4>,
    mode: BatchNormMode,
) -> Tensor<B, 4> {
    if mode == BatchNormMode::Folded {
        conv2d(conv, x)
    } else if mode == BatchNormMode::FrameStats || B::ad_enabled(&x.device()) {
        norm(bn, conv2d(conv, x), mode)
    } else {
        conv2d(&folded(conv, bn), x)
    }
}

/// Folds `bn` into `conv` in place and resets `bn` to the identity (γ 1, β 0, mean 0, and a
/// variance that makes `var + ε` exactly 1).
pub(super) fn fold<B: Backend>(conv: &mut Conv2d<B>, bn: &mut BatchNorm<B>) {
    *conv = folded(conv, bn);
    let device = conv.weight.device();
    let c = bn.gamma.dims()[0];
    bn.gamma = Param::from_tensor(Tensor::ones([c], &device));
    bn.beta = Param::from_tensor(Tensor::zeros([c], &device));
    bn.running_mean = RunningState::new(Tensor::zeros([c], &device));
    bn.running_var = RunningState::new(Tensor::full([c], 1.0 - bn.epsilon, &device));
}

/// `conv` with `bn`'s running-statistics affine map folded into its kernel and bias.
fn folded<B: Backend>(conv: &Conv2d<B>, bn: &BatchNorm<B>) -> Conv2d<B> {
    let (scale, shift) = running_affine(bn, &conv.weight.device());
    let c = scale.dims()[0];
    let bias = match &conv.bias {
        Some(b) => b.val() * scale.clone() + shift,
        None => shift,
    };
    Conv2d {
        weight: Param::from_tensor(conv.weight.val() * scale.reshape([c, 1, 1, 1])),
        bias: Some(Param::from_tensor(bias)),
        ..conv.clone()
    }
}

/// BatchNorm in the given mode (under autodiff, or `FrameStats` at inference); `FrozenStats`
/// and `Frozen` apply the running statistics as a per-channel affine map so no statistics are
/// computed or updated.
fn norm<B: Backend>(bn: &BatchNorm<B>, x: Tensor<B, 4>, mode: BatchNormMode) -> Tensor<B, 4> {
    match mode {
        BatchNormMode::Batch => batch_norm_train(bn, x),
        BatchNormMode::FrameStats => batch_norm_own(bn, x),
        BatchNormMode::Folded => x,
        BatchNormMode::FrozenStats => {
            let (scale, shift) = running_affine(bn, &x.device());
            channel_affine(x, scale, shift)
        }
        BatchNormMode::Frozen => {
            let (scale, shift) = running_affine(bn, &x.device());
            channel_affine(x, scale.detach(), shift.detach())
        }
    }
}

/// The per-channel `(scale, shift)` that BatchNorm with its running statistics applies.
fn running_affine<B: Backend>(
    bn: &BatchNorm<B>,
    device: &B::Device,
) -> (Tensor<B, 1>, Tensor<B, 1>) {
    let mean = bn.running_mean.value().to_device(device);
    let var = bn.running_var.value().to_device(device);
    let scale = bn.gamma.val() / (var + bn.epsilon).sqrt();
    let shift = bn.beta.val() - mean * scale.clone();
    (scale, shift)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};
    use burn::nn::BatchNormConfig;
    use burn::tensor::Tolerance;

    type Nd = NdArray<f32>;

    /// Without autodiff, `FrameStats` normalises a channel of values 1, 3 and 5, 9 to mean 0
    /// and variance 1 (biased), whatever the running averages hold, and leaves them alone.
    #[test]
    fn frame_stats_use_the_frames_own_statistics_at_inference() {
        let device = Default::default();
        let mut bn = BatchNormConfig::new(2).init::<Nd>(&device);
        bn.running_mean = RunningState::new(Tensor::from_floats([100.0, -100.0], &device));
        bn.running_var = RunningState::new(Tensor::from_floats([50.0, 0.01], &device));
        let x = Tensor::<Nd, 4>::from_floats([[[[1.0, 3.0]], [[5.0, 9.0]]]], &device);
        let conv = burn::nn::conv::Conv2dConfig::new([2, 2], [1, 1])
            .with_bias(false)
            .init::<Nd>(&device);
        let identity = Tensor::<Nd, 2>::eye(2, &device).reshape([2, 2, 1, 1]);
        let conv = Conv2d {
            weight: Param::from_tensor(identity),
            ..conv
        };
        let y = conv_norm(&conv, &bn, x, BatchNormMode::FrameStats);
        let s = 1.0 / (1.0f32 + 1e-5).sqrt();
        let t = 2.0 / (4.0f32 + 1e-5).sqrt();
        y.into_data().assert_approx_eq::<f32>(
            &TensorData::new(vec![-s, s, -t, t], [1, 2, 1, 2]),
            Tolerance::default(),
        );
        bn.running_mean
            .value()
            .into_data()
            .assert_eq(&TensorData::from([100.0f32, -100.0]), false);
    }

    #[test]
    fn frozen_stats_use_running_statistics() {
        let device = Default::default();
        let mut bn = BatchNormConfig::new(2).init::<Autodiff<Nd>>(&device);
        bn.running_mean = RunningState::new(Tensor::from_floats([1.0, -2.0], &device));
        bn.running_var = RunningState::new(Tensor::from_floats([4.0, 0.25], &device));
        let x = Tensor::<Autodiff<Nd>, 4>::from_floats([[[[3.0]], [[-1.0]]]], &device);
        let y = norm(&bn, x, BatchNormMode::FrozenStats);
        let eps = 1e-5f32;
        let expected = [2.0 / (4.0 + eps).sqrt(), 1.0 / (0.25 + eps).sqrt()];
        y.into_data().assert_approx_eq::<f32>(
            &TensorData::new(expected.to_vec(), [1, 2, 1, 1]),
            Tolerance::default(),
        );
        // No statistics were folded into the running averages.
        bn.running_mean
            .value()
            .into_data()
            .assert_eq(&TensorData::from([1.0f32, -2.0]), false);
    }
}
