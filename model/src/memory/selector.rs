//! The gated selector of the ExpertTrack Memory (paper Sec. 3.4, Eq. 13): retrieves the
//! personalised embedding `f_pl` of a tracklet from its whole bank, according to the query.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softmax};

use super::EMPTY_SLOT_SCORE;

/// Configuration of a [`GatedSelector`].
#[derive(Config, Debug)]
pub(crate) struct GatedSelectorConfig {
    /// Embedding dimension d.
    pub d_model: usize,
}

impl GatedSelectorConfig {
    /// Builds the selector.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> GatedSelector<B> {
        let d = self.d_model;
        GatedSelector {
            query: LinearConfig::new(d, d).init(device),
            // No key bias: it would add the same score to every slot of a query, which the
            // softmax cancels, so it could never learn.
            key: LinearConfig::new(d, d).with_bias(false).init(device),
            value: LinearConfig::new(d, d).init(device),
            gate: LinearConfig::new(2 * d, d).init(device),
        }
    }
}

/// Attention over the occupied slots of the bank, followed by a sigmoid gate conditioned on the
/// query and the retrieval.
#[derive(Module, Debug)]
pub struct GatedSelector<B: Backend> {
    query: Linear<B>,
    key: Linear<B>,
    value: Linear<B>,
    gate: Linear<B>,
}

/// The selector's output.
#[derive(Debug, Clone)]
pub struct Selected<B: Backend> {
    /// `f_pl`, `[n, d]`.
    pub output: Tensor<B, 2>,
    /// Attention over the slots, `[n, n_m]` (rows sum to 1; empty slots ≈ 0).
    pub attention: Tensor<B, 2>,
}

impl<B: Backend> GatedSelector<B> {
    /// Eq. 13 of the paper, `f_pl = GatedSelect(M_i, q_i)`, as
    /// `a = softmax_j((W_q q)·(W_k m_j)/√d)` over occupied slots, `r = Σ_j a_j W_v m_j`,
    /// `g = σ(W_g [q; r])`, `f_pl = g ⊙ r`.
    ///
    /// # Shapes
    /// - `query`: `[n, d]`, `bank`: `[n, n_m, d]`, `occupied`: `[n, n_m]`
    /// - returns `output`: `[n, d]`, `attention`: `[n, n_m]`
    pub fn forward(
        &self,
        query: Tensor<B, 2>,
        bank: Tensor<B, 3>,
        occupied: Tensor<B, 2, Bool>,
    ) -> Selected<B> {
        let [n, n_m, d] = bank.dims();
        let q = self.query.forward(query.clone()).unsqueeze_dim::<3>(1);
        let k = self.key.forward(bank.clone());
        let scores = q.matmul(k.swap_dims(1, 2)).reshape([n, n_m]) / (d as f64).sqrt();
        let attention = softmax(scores.mask_fill(occupied.bool_not(), EMPTY_SLOT_SCORE), 1);
        let retrieved = attention
            .clone()
            .unsqueeze_dim::<3>(1)
            .matmul(self.value.forward(bank))
            .reshape([n, d]);
        let gate = sigmoid(
            self.gate
                .forward(Tensor::cat(vec![query, retrieved.clone()], 1)),
        );
        Selected {
            output: gate * retrieved,
            attention,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    #[test]
    fn attends_only_to_occupied_slots() {
        let device = Default::default();
        let (n, n_m, d) = (2, 4, 3);
        let sel = GatedSelectorConfig::new(d).init::<Nd>(&device);
        let bank = Tensor::<Nd, 3>::random([n, n_m, d], Distribution::Normal(0.0, 1.0), &device);
        let query = Tensor::<Nd, 2>::random([n, d], Distribution::Normal(0.0, 1.0), &device);
        let occ = [true, false, true, false, false, false, false, true];
        let occupied = Tensor::from_data(TensorData::new(occ.to_vec(), [n, n_m]), &device);
        let out = sel.forward(query.clone(), bank.clone(), occupied.clone());
        assert_eq!(out.output.dims(), [n, d]);
        let a = out.attention.clone().to_data().to_vec::<f32>().unwrap();
        for (w, o) in a.iter().zip(occ) {
            assert!(o || *w < 1e-6);
        }
        // Row 1 has a single entry: it takes all the attention.
        assert!((a[7] - 1.0).abs() < 1e-6);
        // Changing an empty slot changes nothing.
        let altered = bank
            .clone()
            .slice_assign([0..1, 1..2, 0..d], Tensor::full([1, 1, d], 100.0, &device));
        let again = sel.forward(query, altered, occupied);
        again
            .output
            .into_data()
            .assert_approx_eq::<f32>(&out.output.into_data(), Tolerance::absolute(1e-6));
    }
}
