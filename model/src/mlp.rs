//! A small multi-layer perceptron (ReLU between layers), used by the box and position heads.

use burn::module::Param;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of an [`Mlp`].
#[derive(Config, Debug)]
pub(crate) struct MlpConfig {
    /// Input width.
    pub d_input: usize,
    /// Width of the hidden layers.
    pub d_hidden: usize,
    /// Output width.
    pub d_output: usize,
    /// Number of linear layers (≥ 1).
    #[config(default = 3)]
    pub layers: usize,
    /// Initialise the last layer to zero, so a box-delta head starts by predicting no change.
    #[config(default = false)]
    pub zero_last: bool,
}

impl MlpConfig {
    /// Builds the MLP.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> Mlp<B> {
        let n = self.layers.max(1);
        let layers = (0..n)
            .map(|i| {
                let d_in = if i == 0 { self.d_input } else { self.d_hidden };
                let d_out = if i + 1 == n {
                    self.d_output
                } else {
                    self.d_hidden
                };
                let config = LinearConfig::new(d_in, d_out);
                if i + 1 == n && self.zero_last {
                    config.with_initializer(Initializer::Zeros).init(device)
                } else {
                    config.init(device)
                }
            })
            .collect();
        Mlp { layers }
    }
}

/// `Linear → ReLU → … → Linear`.
#[derive(Module, Debug)]
pub struct Mlp<B: Backend> {
    layers: Vec<Linear<B>>,
}

impl<B: Backend> Mlp<B> {
    /// Applies the MLP to the last dimension.
    ///
    /// # Shapes
    /// - `x`: `[..., d_input]` → `[..., d_output]`
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let last = self.layers.len() - 1;
        self.layers.iter().enumerate().fold(x, |x, (i, layer)| {
            let y = layer.forward(x);
            if i == last { y } else { relu(y) }
        })
    }
}

/// A classification layer whose bias starts every class at probability `prior` (focal-loss
/// initialisation, Lin et al. 2017), so the first steps are not dominated by background.
pub(crate) fn prior_linear<B: Backend>(
    d_input: usize,
    classes: usize,
    prior: f64,
    device: &B::Device,
) -> Linear<B> {
    let mut layer = LinearConfig::new(d_input, classes).init(device);
    let bias = -((1.0 - prior) / prior).ln();
    layer.bias = Some(Param::from_tensor(Tensor::full([classes], bias, device)));
    layer
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    #[test]
    fn shapes_and_zero_last_layer() {
        let device = Default::default();
        let mlp = MlpConfig::new(8, 16, 4)
            .with_zero_last(true)
            .init::<NdArray>(&device);
        let y = mlp.forward(Tensor::<NdArray, 3>::ones([2, 5, 8], &device));
        assert_eq!(y.dims(), [2, 5, 4]);
        assert_eq!(y.abs().sum().into_scalar(), 0.0);
    }

    #[test]
    fn prior_bias_gives_the_prior_probability() {
        let layer = prior_linear::<NdArray>(4, 2, 0.01, &Default::default());
        let p = burn::tensor::activation::sigmoid(
            layer.forward(Tensor::<NdArray, 2>::zeros([1, 4], &Default::default())),
        );
        p.into_data()
            .assert_approx_eq::<f32>(&TensorData::from([[0.01, 0.01]]), Default::default());
    }
}
