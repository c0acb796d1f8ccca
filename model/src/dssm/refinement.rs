//! Stage (2) of the DynamicSSM block: distortion-aware refinement (Eq. 6),
//! `Z = Dconv(D ⊙ S, S4)`, a modulated deformable 3×3 convolution of S4 (DCNv2, Zhu et al. 2019)
//! whose sampling offsets and modulation mask are predicted from the modulated cue `D ⊙ S`.
//!
//! The convolution samples S4 through the [`crate::ops::bilinear_sampling`] op and contracts
//! the nine masked taps with the kernel in one matmul, instead of Burn's `deform_conv2d`, whose
//! CPU backward dominated the training step; the kernel and bias are those of the
//! `DeformConv2d` module, and a test checks the result against `deform_conv2d`.
//!
//! The offset and mask predictors start at zero, so at initialisation the block is a plain 3×3
//! convolution (offsets 0, mask 2·σ(0) = 1); offsets are clamped to a quarter of the map's
//! smaller side, as the reference code does.

use burn::nn::Initializer;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig, DeformConv2d, DeformConv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use crate::ops::bilinear_sampling::{BilinearSamplingBackend, bilinear_sample};
use crate::ops::conv2d::{Conv2dBackend, conv2d};

/// Kernel size of the deformable convolution.
const KERNEL: usize = 3;

/// Configuration of a [`DistortionAwareRefinement`].
#[derive(Config, Debug)]
pub(crate) struct DistortionAwareRefinementConfig {
    /// Channels of S4 and of the cue.
    pub channels: usize,
}

/// Modulated deformable convolution guided by `D ⊙ S`.
#[derive(Module, Debug)]
pub struct DistortionAwareRefinement<B: Backend> {
    /// Predicts 2·3·3 offsets from the cue.
    pub offset: Conv2d<B>,
    /// Predicts 3·3 mask logits from the cue.
    pub mask: Conv2d<B>,
    /// The deformable convolution of S4.
    pub deform: DeformConv2d<B>,
}

impl DistortionAwareRefinementConfig {
    /// Initialises the predictors at zero and the deformable conv with Burn's default.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> DistortionAwareRefinement<B> {
        let taps = KERNEL * KERNEL;
        let same = PaddingConfig2d::Explicit(1, 1, 1, 1);
        let predictor = |out: usize| {
            Conv2dConfig::new([self.channels, out], [KERNEL, KERNEL])
                .with_padding(same.clone())
                .with_initializer(Initializer::Zeros)
                .init(device)
        };
        DistortionAwareRefinement {
            offset: predictor(2 * taps),
            mask: predictor(taps),
            deform: DeformConv2dConfig::new([self.channels, self.channels], [KERNEL, KERNEL])
                .with_padding(same)
                .init(device),
        }
    }
}

impl<B: BilinearSamplingBackend + Conv2dBackend> DistortionAwareRefinement<B> {
    /// # Shapes
    /// - `cue` (D ⊙ S) and `s4`: `[batch, channels, height, width]`
    /// - output Z: `[batch, channels, height, width]`
    pub fn forward(&self, cue: Tensor<B, 4>, s4: Tensor<B, 4>) -> Tensor<B, 4> {
        let [_, _, height, width] = s4.dims();
        let limit = (height.min(width) / 4).max(1) as f32;
        let offset = conv2d(&self.offset, cue.clone()).clamp(-limit, limit);
        let mask = sigmoid(conv2d(&self.mask, cue)).mul_scalar(2.0);
        self.modulated_deform_conv(s4, offset, mask)
    }

    /// The modulated deformable 3×3 convolution (stride 1, padding 1) of `input`.
    ///
    /// # Shapes
    /// - `input`: `[batch, channels, height, width]`
    /// - `offset`: `[batch, 2·9, height, width]`, a `(dy, dx)` pair per tap, taps row-major (the
    ///   layout of torchvision and Burn)
    /// - `mask`: `[batch, 9, height, width]`
    /// - output: `[batch, out channels, height, width]`
    fn modulated_deform_conv(
        &self,
        input: Tensor<B, 4>,
        offset: Tensor<B, 4>,
        mask: Tensor<B, 4>,
    ) -> Tensor<B, 4> {
        let [b, c, h, w] = input.dims();
        let taps = KERNEL * KERNEL;
        let value = input.permute([0, 2, 3, 1]).reshape([b, h * w, c]);
        let offset = offset
            .reshape([b, taps, 2, h, w])
            .permute([0, 3, 4, 1, 2])
            .reshape([b, h * w * taps, 2]);
        // (dy, dx) → (dx, dy), then the pixel coordinate of each tap as a normalised location.
        let offset = offset.flip([2]);
        let grid = tap_grid::<B>(h, w, &value.device()).unsqueeze::<3>();
        let extent = Tensor::<B, 1>::from_floats([w as f32, h as f32], &value.device());
        let loc =
            ((grid + offset + 0.5) / extent.reshape([1, 1, 2])).reshape([b, h * w * taps, 1, 2]);
        let sampled = bilinear_sample(value, loc, &[(h, w)]).reshape([b, h * w, taps, c]);
        let mask = mask
            .reshape([b, taps, h * w])
            .swap_dims(1, 2)
            .reshape([b, h * w, taps, 1]);
        let columns = (sampled * mask).reshape([b * h * w, taps * c]);
        let weight = self.deform.weight.val();
        let out_channels = weight.dims()[0];
        let kernel = weight
            .permute([2, 3, 1, 0])
            .reshape([taps * c, out_channels]);
        let mut out = columns.matmul(kernel);
        if let Some(bias) = &self.deform.bias {
            out = out + bias.val().unsqueeze::<2>();
        }
        out.reshape([b, h, w, out_channels]).permute([0, 3, 1, 2])
    }
}

/// Pixel coordinates `(x, y)` of the undeformed taps of every output pixel (padding 1), as
/// `[h·w·9, 2]`, output pixels row-major and taps row-major within each.
fn tap_grid<B: Backend>(h: usize, w: usize, device: &B::Device) -> Tensor<B, 2> {
    let taps = KERNEL * KERNEL;
    let mut coords = Vec::with_capacity(h * w * taps * 2);
    for oy in 0..h {
        for ox in 0..w {
            for tap in 0..taps {
                coords.push((ox + tap % KERNEL) as f32 - 1.0);
                coords.push((oy + tap / KERNEL) as f32 - 1.0);
            }
        }
    }
    Tensor::from_data(TensorData::new(coords, [h * w * taps, 2]), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;

    #[test]
    fn starts_as_a_plain_convolution() {
        let dev = Default::default();
        let block = DistortionAwareRefinementConfig::new(4).init::<NdArray>(&dev);
        let x = Tensor::<NdArray, 4>::random([1, 4, 5, 6], Distribution::Normal(0.0, 1.0), &dev);
        let cue = Tensor::<NdArray, 4>::random([1, 4, 5, 6], Distribution::Normal(0.0, 1.0), &dev);
        let z = block.forward(cue, x.clone());
        let plain = conv2d(
            x,
            block.deform.weight.val(),
            block.deform.bias.as_ref().map(|b| b.val()),
            ConvOptions::new([1, 1], [1, 1], [1, 1], 1),
        );
        let (z, p): (Vec<f32>, Vec<f32>) = (
            z.into_data().to_vec().unwrap(),
            plain.into_data().to_vec().unwrap(),
        );
        for (a, b) in z.iter().zip(&p) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    /// With random offsets (some pointing outside the map) and masks, the sampled convolution
    /// equals Burn's `deform_conv2d`, and so do its gradients.
    #[test]
    fn matches_burn_deform_conv2d() {
        type A = crate::testing::TestAutodiff;
        let dev = Default::default();
        let block = DistortionAwareRefinementConfig::new(3).init::<A>(&dev);
        let n = |s| Distribution::Normal(0.0, s);
        let x = Tensor::<A, 4>::random([2, 3, 4, 5], n(1.0), &dev).require_grad();
        let offset = Tensor::<A, 4>::random([2, 18, 4, 5], n(1.5), &dev).require_grad();
        let mask = Tensor::<A, 4>::random([2, 9, 4, 5], Distribution::Uniform(0.0, 2.0), &dev);
        let ours = block.modulated_deform_conv(x.clone(), offset.clone(), mask.clone());
        let burn = block.deform.forward(x.clone(), offset.clone(), Some(mask));
        let close = |a: Tensor<NdArray, 4>, b: Tensor<NdArray, 4>, what: &str| {
            let (a, b): (Vec<f32>, Vec<f32>) = (
                a.into_data().to_vec().unwrap(),
                b.into_data().to_vec().unwrap(),
            );
            for (i, (p, q)) in a.iter().zip(&b).enumerate() {
                assert!(
                    (p - q).abs() < 1e-4 * q.abs().max(1.0),
                    "{what} {i}: {p} vs {q}"
                );
            }
        };
        close(ours.clone().inner(), burn.clone().inner(), "output");
        let w = Tensor::<A, 4>::random(ours.dims(), n(1.0), &dev);
        let g_ours = (ours * w.clone()).sum().backward();
        let g_burn = (burn * w).sum().backward();
        close(
            x.grad(&g_ours).unwrap(),
            x.grad(&g_burn).unwrap(),
            "d input",
        );
        close(
            offset.grad(&g_ours).unwrap(),
            offset.grad(&g_burn).unwrap(),
            "d offset",
        );
    }
}
