//! Stage (2) of the DynamicSSM block: distortion-aware refinement (Eq. 6),
//! `Z = Dconv(D ⊙ S, S4)`, a modulated deformable 3×3 convolution of S4 (DCNv2, Zhu et al. 2019)
//! whose sampling offsets and modulation mask are predicted from the modulated cue `D ⊙ S`.
//!
//! The offset and mask predictors start at zero, so at initialisation the block is a plain 3×3
//! convolution (offsets 0, mask 2·σ(0) = 1); offsets are clamped to a quarter of the map's
//! smaller side, as the reference code does.

use burn::nn::Initializer;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig, DeformConv2d, DeformConv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

/// Kernel size of the deformable convolution.
const KERNEL: usize = 3;

/// Configuration of a [`DistortionAwareRefinement`].
#[derive(Config, Debug)]
pub struct DistortionAwareRefinementConfig {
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
    pub fn init<B: Backend>(&self, device: &B::Device) -> DistortionAwareRefinement<B> {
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

impl<B: Backend> DistortionAwareRefinement<B> {
    /// # Shapes
    /// - `cue` (D ⊙ S) and `s4`: `[batch, channels, height, width]`
    /// - output Z: `[batch, channels, height, width]`
    pub fn forward(&self, cue: Tensor<B, 4>, s4: Tensor<B, 4>) -> Tensor<B, 4> {
        let [_, _, height, width] = s4.dims();
        let limit = (height.min(width) / 4).max(1) as f32;
        let offset = self.offset.forward(cue.clone()).clamp(-limit, limit);
        let mask = sigmoid(self.mask.forward(cue)).mul_scalar(2.0);
        self.deform.forward(s4, offset, Some(mask))
    }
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
}
