//! The shared Mixture-of-Experts of the ExpertTrack Memory (paper Sec. 3.4, Eq. 12; after
//! DeepSeekMoE): n_e expert MLPs shared by all tracklets, mixed per query by attention-based
//! softmax routing.

use burn::module::{Initializer, Param};
use burn::prelude::*;
use burn::tensor::activation::{gelu, softmax};

/// Configuration of a [`SharedMoe`].
#[derive(Config, Debug)]
pub(crate) struct SharedMoeConfig {
    /// Embedding dimension d.
    pub d_model: usize,
    /// Number of experts n_e.
    pub n_experts: usize,
    /// Hidden width of each expert MLP.
    pub d_hidden: usize,
}

impl SharedMoeConfig {
    /// Builds the experts with PyTorch-`Linear`-style uniform initialisation and routing keys drawn
    /// from N(0, 1).
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> SharedMoe<B> {
        let (e, d, h) = (self.n_experts, self.d_model, self.d_hidden);
        let uniform = |shape: Vec<usize>, fan_in: usize| {
            let bound = 1.0 / (fan_in as f64).sqrt();
            Initializer::Uniform {
                min: -bound,
                max: bound,
            }
            .init(shape, device)
        };
        SharedMoe {
            keys: Initializer::Normal {
                mean: 0.0,
                std: 1.0,
            }
            .init([e, d], device),
            w1: uniform(vec![e, d, h], d),
            b1: uniform(vec![e, 1, h], d),
            w2: uniform(vec![e, h, d], h),
            b2: uniform(vec![e, 1, d], h),
        }
    }
}

/// n_e two-layer GELU MLPs `d → d_hidden → d`, stored stacked so all experts run as one batched
/// matrix product, and one learnable routing key per expert.
#[derive(Module, Debug)]
pub struct SharedMoe<B: Backend> {
    /// Routing key of each expert, `[n_e, d]`.
    pub(crate) keys: Param<Tensor<B, 2>>,
    pub(crate) w1: Param<Tensor<B, 3>>,
    pub(crate) b1: Param<Tensor<B, 3>>,
    pub(crate) w2: Param<Tensor<B, 3>>,
    pub(crate) b2: Param<Tensor<B, 3>>,
}

/// The MoE response and its routing weights.
#[derive(Debug, Clone)]
pub struct MoeOutput<B: Backend> {
    /// `f_sh`, `[n, d]`.
    pub output: Tensor<B, 2>,
    /// `α`, `[n, n_e]`; each row sums to 1.
    pub weights: Tensor<B, 2>,
}

impl<B: Backend> SharedMoe<B> {
    /// Number of experts n_e.
    pub(crate) fn n_experts(&self) -> usize {
        self.keys.dims()[0]
    }

    /// Eq. 12 of the paper:
    /// `f_sh = Σ_{k=1}^{n_e} α_k E_k(q)`, `α_k = exp(score(q, E_k)) / Σ_j exp(score(q, E_j))`,
    /// with the attention score `score(q, E_k) = q · key_k / √d`.
    ///
    /// # Shapes
    /// - `query`: `[n, d]`
    /// - returns `output`: `[n, d]`, `weights`: `[n, n_e]`
    pub fn forward(&self, query: Tensor<B, 2>) -> MoeOutput<B> {
        let [n, d] = query.dims();
        let weights = self.routing_weights(query.clone());
        let experts = self.experts(query);
        let output = (experts * weights.clone().unsqueeze_dim::<3>(2))
            .sum_dim(1)
            .reshape([n, d]);
        MoeOutput { output, weights }
    }

    /// `α`, `[n, n_e]`.
    pub(crate) fn routing_weights(&self, query: Tensor<B, 2>) -> Tensor<B, 2> {
        let d = query.dims()[1];
        let scores = query.matmul(self.keys.val().transpose()) / (d as f64).sqrt();
        softmax(scores, 1)
    }

    /// Every expert applied to every query, `E_k(q)`: `[n, d]` → `[n, n_e, d]`.
    pub(crate) fn experts(&self, query: Tensor<B, 2>) -> Tensor<B, 3> {
        let [n, d] = query.dims();
        let e = self.n_experts();
        let x = query.unsqueeze_dim::<3>(0).expand([e, n, d]);
        let h = gelu(x.matmul(self.w1.val()) + self.b1.val());
        (h.matmul(self.w2.val()) + self.b2.val()).swap_dims(0, 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    #[test]
    fn routing_weights_sum_to_one_and_output_is_the_mixture() {
        let device = Default::default();
        let (n, d, h, e) = (5, 6, 10, 4);
        let moe = SharedMoeConfig::new(d, e, h).init::<Nd>(&device);
        let q = Tensor::<Nd, 2>::random([n, d], Distribution::Normal(0.0, 2.0), &device);
        let out = moe.forward(q.clone());
        assert_eq!(out.output.dims(), [n, d]);
        assert_eq!(out.weights.dims(), [n, e]);
        let w = out.weights.clone().to_data().to_vec::<f32>().unwrap();
        assert!(w.iter().all(|&x| x > 0.0 && x < 1.0));
        out.weights
            .clone()
            .sum_dim(1)
            .into_data()
            .assert_approx_eq::<f32>(
                &TensorData::new(vec![1.0f32; n], [n, 1]),
                Tolerance::default(),
            );

        // Reference: each expert as its own MLP, mixed with the routing weights.
        let mut expected = Tensor::<Nd, 2>::zeros([n, d], &device);
        for k in 0..e {
            let w1 = moe.w1.val().slice(k..k + 1).reshape([d, h]);
            let b1 = moe.b1.val().slice(k..k + 1).reshape([1, h]);
            let w2 = moe.w2.val().slice(k..k + 1).reshape([h, d]);
            let b2 = moe.b2.val().slice(k..k + 1).reshape([1, d]);
            let y = gelu(q.clone().matmul(w1) + b1).matmul(w2) + b2;
            expected = expected + y * out.weights.clone().slice([0..n, k..k + 1]);
        }
        out.output
            .into_data()
            .assert_approx_eq::<f32>(&expected.into_data(), Tolerance::absolute(1e-5));
    }

    #[test]
    fn routing_prefers_the_expert_whose_key_matches() {
        let device = Default::default();
        let mut moe = SharedMoeConfig::new(2, 2, 3).init::<Nd>(&device);
        moe.keys = Param::from_tensor(Tensor::from_floats([[4.0, 0.0], [0.0, 4.0]], &device));
        let w = moe.routing_weights(Tensor::from_floats([[1.0, 0.0], [0.0, 1.0]], &device));
        let w = w.into_data().to_vec::<f32>().unwrap();
        assert!(w[0] > 0.9 && w[3] > 0.9, "{w:?}");
    }
}
