//! The post-norm feed-forward sub-layer shared by the encoder and decoder layers.

use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of a [`FeedForward`] sub-layer.
#[derive(Config, Debug)]
pub(crate) struct FeedForwardConfig {
    /// Embedding width d.
    pub d_model: usize,
    /// Hidden width of the two-layer ReLU network.
    pub ffn_dim: usize,
}

impl FeedForwardConfig {
    /// Builds the sub-layer with PyTorch-style default Linear initialisation.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> FeedForward<B> {
        FeedForward {
            expand: LinearConfig::new(self.d_model, self.ffn_dim).init(device),
            contract: LinearConfig::new(self.ffn_dim, self.d_model).init(device),
            norm: LayerNormConfig::new(self.d_model).init(device),
        }
    }
}

/// The post-norm feed-forward sub-layer `LN(x + W₂·ReLU(W₁·x))` of a transformer layer.
#[derive(Module, Debug)]
pub struct FeedForward<B: Backend> {
    expand: Linear<B>,
    contract: Linear<B>,
    norm: LayerNorm<B>,
}

impl<B: Backend> FeedForward<B> {
    /// Applies the sub-layer.
    ///
    /// # Shapes
    /// - `x`: `[B, N, d]`
    /// - returns `[B, N, d]`
    pub fn forward(&self, x: Tensor<B, 3>) -> Tensor<B, 3> {
        let update = self.contract.forward(relu(self.expand.forward(x.clone())));
        self.norm.forward(x + update)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::Distribution;

    type Nd = NdArray<f32>;

    #[test]
    fn feed_forward_is_a_normalised_residual() {
        let device = Default::default();
        let ffn = FeedForwardConfig::new(4, 8).init::<Nd>(&device);
        let x = Tensor::<Nd, 3>::random([2, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let y = ffn.forward(x.clone());
        let manual = ffn
            .norm
            .forward(x.clone() + ffn.contract.forward(relu(ffn.expand.forward(x))));
        y.clone()
            .into_data()
            .assert_approx_eq::<f32>(&manual.into_data(), burn::tensor::Tolerance::absolute(1e-6));
        // Layer norm: every row has mean 0.
        let mean = y.mean_dim(2).abs().max().into_scalar();
        assert!(mean < 1e-5, "{mean}");
    }
}
