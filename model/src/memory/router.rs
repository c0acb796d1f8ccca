//! The router of the ExpertTrack Memory: picks the top-K_r entries of a tracklet's bank, across
//! both the Stable Identity and the Dynamic Interaction Memory, for the current query.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use super::EMPTY_SLOT_SCORE;

/// Configuration of a [`MemoryRouter`].
#[derive(Config, Debug)]
pub(crate) struct MemoryRouterConfig {
    /// Embedding dimension.
    pub d_model: usize,
    /// Entries routed per query, K_r.
    pub top_k: usize,
}

impl MemoryRouterConfig {
    /// Builds the router.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> MemoryRouter<B> {
        MemoryRouter {
            query: LinearConfig::new(self.d_model, self.d_model).init(device),
            // A key bias adds the same score to every entry of a query, which neither top-K nor
            // the softmax sees: it could never learn.
            key: LinearConfig::new(self.d_model, self.d_model)
                .with_bias(false)
                .init(device),
            top_k: self.top_k,
        }
    }
}

/// Scores each bank entry against the query with scaled dot-product attention and keeps the K_r
/// best occupied ones.
#[derive(Module, Debug)]
pub struct MemoryRouter<B: Backend> {
    pub(crate) query: Linear<B>,
    pub(crate) key: Linear<B>,
    top_k: usize,
}

/// What the router selected.
#[derive(Debug, Clone)]
pub struct Routed<B: Backend> {
    /// Bank slots chosen, best first, `[n, K_r]`.
    pub slots: Tensor<B, 2, Int>,
    /// Softmax of their scores, `[n, K_r]` (rows sum to 1; empty slots get ≈ 0).
    pub weights: Tensor<B, 2>,
    /// The chosen embeddings, `[n, K_r, d]`.
    pub entries: Tensor<B, 3>,
    /// Their weighted sum, `[n, d]`: the memory readout handed to the shared MoE.
    pub readout: Tensor<B, 2>,
}

impl<B: Backend> MemoryRouter<B> {
    /// Routes each query to its bank.
    ///
    /// # Shapes
    /// - `query`: `[n, d]`, `bank`: `[n, n_m, d]`, `occupied`: `[n, n_m]` with `K_r ≤ n_m`
    /// - returns [`Routed`] with `[n, K_r]` slots and weights, `[n, K_r, d]` entries, `[n, d]`
    ///   readout
    ///
    /// A tracklet with fewer than K_r entries gets empty slots at the end of its list, with weight
    /// ≈ 0; one with none gets a zero readout.
    pub fn forward(
        &self,
        query: Tensor<B, 2>,
        bank: Tensor<B, 3>,
        occupied: Tensor<B, 2, Bool>,
    ) -> Routed<B> {
        let [n, _, d] = bank.dims();
        let scores = self.scores(query, bank.clone(), occupied);
        let (top, slots) = scores.topk_with_indices(self.top_k, 1);
        let weights = softmax(top, 1);
        let entries = bank.gather(
            1,
            slots
                .clone()
                .unsqueeze_dim::<3>(2)
                .expand([n, self.top_k, d]),
        );
        let readout = (entries.clone() * weights.clone().unsqueeze_dim::<3>(2))
            .sum_dim(1)
            .reshape([n, d]);
        Routed {
            slots,
            weights,
            entries,
            readout,
        }
    }

    /// Routing scores `(W_q q) · (W_k m_j) / √d` per slot, `[n, n_m]`; empty slots score
    /// far below any occupied one.
    pub fn scores(
        &self,
        query: Tensor<B, 2>,
        bank: Tensor<B, 3>,
        occupied: Tensor<B, 2, Bool>,
    ) -> Tensor<B, 2> {
        let [n, n_m, d] = bank.dims();
        let q = self.query.forward(query).unsqueeze_dim::<3>(1);
        let k = self.key.forward(bank);
        let scores = q.matmul(k.swap_dims(1, 2)).reshape([n, n_m]) / (d as f64).sqrt();
        scores.mask_fill(occupied.bool_not(), EMPTY_SLOT_SCORE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::module::Param;
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;

    fn identity_linear(d: usize) -> Linear<Nd> {
        let device = Default::default();
        let mut l = LinearConfig::new(d, d).init(&device);
        l.weight = Param::from_tensor(Tensor::eye(d, &device));
        l.bias = Some(Param::from_tensor(Tensor::zeros([d], &device)));
        l
    }

    #[test]
    fn picks_the_top_k_occupied_entries() {
        let device = Default::default();
        let (n, n_m, d, k) = (3, 8, 4, 3);
        let mut router = MemoryRouterConfig::new(d, k).init::<Nd>(&device);
        router.query = identity_linear(d);
        router.key = identity_linear(d);
        let bank = Tensor::<Nd, 3>::random([n, n_m, d], Distribution::Normal(0.0, 1.0), &device);
        let query = Tensor::<Nd, 2>::random([n, d], Distribution::Normal(0.0, 1.0), &device);
        // Row 0 full, row 1 with slots 1, 4, 5, 6 empty, row 2 with only two entries.
        let occ: Vec<bool> = (0..n * n_m)
            .map(|i| match i / n_m {
                0 => true,
                1 => ![1, 4, 5, 6].contains(&(i % n_m)),
                _ => [2, 7].contains(&(i % n_m)),
            })
            .collect();
        let occupied = Tensor::from_data(TensorData::new(occ.clone(), [n, n_m]), &device);
        let routed = router.forward(query.clone(), bank.clone(), occupied);

        let b = bank.to_data().to_vec::<f32>().unwrap();
        let q = query.to_data().to_vec::<f32>().unwrap();
        let slots = routed.slots.to_data().to_vec::<i64>().unwrap();
        for r in 0..n {
            let mut scored: Vec<(f32, usize)> = (0..n_m)
                .filter(|&s| occ[r * n_m + s])
                .map(|s| {
                    let dot: f32 = (0..d)
                        .map(|j| q[r * d + j] * b[(r * n_m + s) * d + j])
                        .sum();
                    (dot, s)
                })
                .collect();
            scored.sort_by(|a, b| b.0.total_cmp(&a.0));
            let expected: Vec<i64> = scored.iter().take(k).map(|&(_, s)| s as i64).collect();
            assert_eq!(
                slots[r * k..r * k + expected.len()],
                expected[..],
                "row {r}"
            );
        }
        let w = routed.weights.clone().to_data().to_vec::<f32>().unwrap();
        // Row 2 has two entries: the third routed slot is empty and weighs nothing.
        assert!(w[2 * k + 2] < 1e-6);
        routed
            .weights
            .sum_dim(1)
            .into_data()
            .assert_approx_eq::<f32>(
                &TensorData::from([[1.0f32], [1.0], [1.0]]),
                Tolerance::default(),
            );
        assert_eq!(routed.entries.dims(), [n, k, d]);
        // The readout is the weighted sum of the routed entries.
        let e = routed.entries.to_data().to_vec::<f32>().unwrap();
        let readout = routed.readout.to_data().to_vec::<f32>().unwrap();
        for r in 0..n {
            for j in 0..d {
                let expected: f32 = (0..k).map(|i| w[r * k + i] * e[(r * k + i) * d + j]).sum();
                assert!((readout[r * d + j] - expected).abs() < 1e-5);
            }
        }
    }
}
