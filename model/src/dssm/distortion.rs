//! Stage (1) of the DynamicSSM block: the distortion field `D = D_est(S4)` and the scale prior
//! `S = σ(S_est(S4))`, each from a light head (depthwise 3×3, GELU, pointwise 1×1).

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, sigmoid};

/// Configuration of a [`DistortionEstimator`].
#[derive(Config, Debug)]
pub(crate) struct DistortionEstimatorConfig {
    /// Channels of the feature map (D and S have the same).
    pub channels: usize,
}

/// One light head: depthwise 3×3 then pointwise 1×1.
#[derive(Module, Debug)]
pub struct LightHead<B: Backend> {
    /// Depthwise 3×3 conv.
    pub depthwise: Conv2d<B>,
    /// Pointwise 1×1 conv.
    pub pointwise: Conv2d<B>,
}

impl<B: Backend> LightHead<B> {
    fn new(channels: usize, device: &B::Device) -> Self {
        LightHead {
            depthwise: Conv2dConfig::new([channels, channels], [3, 3])
                .with_groups(channels)
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            pointwise: Conv2dConfig::new([channels, channels], [1, 1]).init(device),
        }
    }

    /// # Shapes
    /// - input and output: `[batch, channels, height, width]`
    pub fn forward(&self, x: Tensor<B, 4>) -> Tensor<B, 4> {
        self.pointwise.forward(gelu(self.depthwise.forward(x)))
    }
}

/// Predicts the distortion field and the scale prior from S4 (Eq. 5).
#[derive(Module, Debug)]
pub struct DistortionEstimator<B: Backend> {
    /// `D_est`.
    pub distortion: LightHead<B>,
    /// `S_est` (before the sigmoid).
    pub scale: LightHead<B>,
}

impl DistortionEstimatorConfig {
    /// Initialises both heads with Burn's default conv initialisation.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> DistortionEstimator<B> {
        DistortionEstimator {
            distortion: LightHead::new(self.channels, device),
            scale: LightHead::new(self.channels, device),
        }
    }
}

impl<B: Backend> DistortionEstimator<B> {
    /// Returns `(D, S)`, `S` in (0, 1).
    ///
    /// # Shapes
    /// - input: `[batch, channels, height, width]`
    /// - outputs: `[batch, channels, height, width]` each
    pub fn forward(&self, s4: Tensor<B, 4>) -> (Tensor<B, 4>, Tensor<B, 4>) {
        let d = self.distortion.forward(s4.clone());
        let s = sigmoid(self.scale.forward(s4));
        (d, s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;

    #[test]
    fn field_and_prior_have_the_map_shape_and_the_prior_is_a_gate() {
        let dev = Default::default();
        let est = DistortionEstimatorConfig::new(5).init::<NdArray>(&dev);
        let x = Tensor::<NdArray, 4>::random([2, 5, 3, 7], Distribution::Normal(0.0, 3.0), &dev);
        let (d, s) = est.forward(x);
        assert_eq!(d.dims(), [2, 5, 3, 7]);
        assert_eq!(s.dims(), [2, 5, 3, 7]);
        let s: Vec<f32> = s.into_data().to_vec().unwrap();
        assert!(s.iter().all(|&v| v > 0.0 && v < 1.0));
    }
}
