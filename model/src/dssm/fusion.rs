//! Stage (4) of the DynamicSSM block (Eq. 8): `F = Fuse(C(S4) ⊕ Z*)`, with `C` a residual
//! Conv3×3-BN-GELU branch on S4, `⊕` channel concatenation and `Fuse` a Conv1×1-BN-GELU back to
//! the input width.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::gelu;

/// Configuration of a [`FeatureFusion`].
#[derive(Config, Debug)]
pub(crate) struct FeatureFusionConfig {
    /// Channels of S4, of Z* and of the output.
    pub channels: usize,
}

/// Convolution, batch norm, GELU.
#[derive(Module, Debug)]
pub struct ConvBnAct<B: Backend> {
    /// The convolution (no bias: the norm has one).
    pub conv: Conv2d<B>,
    /// Batch normalisation.
    pub norm: BatchNorm<B>,
}

impl<B: Backend> ConvBnAct<B> {
    fn new(channels: [usize; 2], kernel: usize, device: &B::Device) -> Self {
        let pad = kernel / 2;
        ConvBnAct {
            conv: Conv2dConfig::new(channels, [kernel, kernel])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(device),
            norm: BatchNormConfig::new(channels[1]).init(device),
        }
    }

    /// # Shapes
    /// - input: `[batch, in, height, width]`, output: `[batch, out, height, width]`
    pub fn forward(&self, x: Tensor<B, 4>) -> Tensor<B, 4> {
        gelu(self.norm.forward(self.conv.forward(x)))
    }
}

/// The fusion of the CNN branch with the SSM output.
#[derive(Module, Debug)]
pub struct FeatureFusion<B: Backend> {
    /// `C(S4)`: Conv3×3-BN-GELU.
    pub residual: ConvBnAct<B>,
    /// `Fuse`: Conv1×1-BN-GELU over the concatenation.
    pub fuse: ConvBnAct<B>,
}

impl FeatureFusionConfig {
    /// Initialises both convolutions with Burn's defaults.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> FeatureFusion<B> {
        let c = self.channels;
        FeatureFusion {
            residual: ConvBnAct::new([c, c], 3, device),
            fuse: ConvBnAct::new([2 * c, c], 1, device),
        }
    }
}

impl<B: Backend> FeatureFusion<B> {
    /// # Shapes
    /// - `s4`, `z_star`: `[batch, channels, height, width]`
    /// - output F: `[batch, channels, height, width]`
    pub fn forward(&self, s4: Tensor<B, 4>, z_star: Tensor<B, 4>) -> Tensor<B, 4> {
        let both = Tensor::cat(vec![self.residual.forward(s4), z_star], 1);
        self.fuse.forward(both)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;

    #[test]
    fn fuses_two_maps_into_one() {
        let dev = Default::default();
        let f = FeatureFusionConfig::new(3).init::<NdArray>(&dev);
        let a = Tensor::<NdArray, 4>::random([2, 3, 4, 5], Distribution::Normal(0.0, 1.0), &dev);
        let b = Tensor::<NdArray, 4>::random([2, 3, 4, 5], Distribution::Normal(0.0, 1.0), &dev);
        let out = f.forward(a.clone(), b.clone());
        assert_eq!(out.dims(), [2, 3, 4, 5]);
        // Both inputs reach the output.
        let moved = |x: Tensor<NdArray, 4>| -> f32 { (x - out.clone()).abs().max().into_scalar() };
        assert!(moved(f.forward(a.clone() + 1.0, b.clone())) > 1e-3);
        assert!(moved(f.forward(a, b + 1.0)) > 1e-3);
    }
}
