//! The ExpertTrack Memory module: controller, router, shared MoE, gated selector and the learnable
//! fusion that gives the next frame's FlexiTrack content.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::bank::{MemoryBank, MemoryError, TrackletId, check_bank_size, check_dims};
use super::hierarchical_controller::HierarchicalMemoryController;
use super::moe::{SharedMoe, SharedMoeConfig};
use super::router::{MemoryRouter, MemoryRouterConfig, Routed};
use super::selector::{GatedSelector, GatedSelectorConfig};

/// Configuration of an [`ExpertTrackMemory`]. The paper gives no values for n_m, K_r or n_e; the
/// defaults are small choices of this implementation.
#[derive(Config, Debug)]
pub struct ExpertTrackMemoryConfig {
    /// Embedding dimension d (the decoder's d_model).
    pub d_model: usize,
    /// Slots per tracklet n_m (even): `n_m/2` stable, `n_m/2` dynamic.
    #[config(default = 8)]
    pub bank_size: usize,
    /// Entries routed to the shared MoE, K_r (`1 ≤ K_r ≤ n_m`).
    #[config(default = 4)]
    pub top_k: usize,
    /// Number of experts n_e.
    #[config(default = 4)]
    pub n_experts: usize,
    /// Hidden width of each expert MLP; `None` means `2 · d_model`.
    #[config(default = "None")]
    pub expert_hidden: Option<usize>,
    /// Minimum confidence for a keyframe of the Stable Identity Memory.
    #[config(default = 0.5)]
    pub stable_min_confidence: f32,
}

impl ExpertTrackMemoryConfig {
    /// Builds the module after checking the configuration.
    pub fn init<B: Backend>(
        &self,
        device: &B::Device,
    ) -> Result<ExpertTrackMemory<B>, MemoryError> {
        self.validate()?;
        let d = self.d_model;
        Ok(ExpertTrackMemory {
            router: MemoryRouterConfig::new(d, self.top_k).init(device),
            moe: SharedMoeConfig::new(d, self.n_experts, self.expert_hidden.unwrap_or(2 * d))
                .init(device),
            selector: GatedSelectorConfig::new(d).init(device),
            balance: LinearConfig::new(d, 1).init(device),
            controller: HierarchicalMemoryController {
                stable_min_confidence: self.stable_min_confidence,
            },
            bank_size: self.bank_size,
            d_model: d,
        })
    }

    fn validate(&self) -> Result<(), MemoryError> {
        let bad = |m: String| Err(MemoryError::InvalidConfig(m));
        if self.d_model == 0 {
            return bad("d_model is 0".into());
        }
        check_bank_size(self.bank_size)?;
        if self.top_k == 0 || self.top_k > self.bank_size {
            return bad(format!(
                "top_k must be in 1..={}, got {}",
                self.bank_size, self.top_k
            ));
        }
        if self.n_experts == 0 || self.expert_hidden == Some(0) {
            return bad("the MoE needs at least one expert of width ≥ 1".into());
        }
        if !self.stable_min_confidence.is_finite() {
            return bad("stable_min_confidence is not finite".into());
        }
        Ok(())
    }
}

/// ExpertTrack Memory (paper Sec. 3.4).
#[derive(Module, Debug)]
pub struct ExpertTrackMemory<B: Backend> {
    router: MemoryRouter<B>,
    moe: SharedMoe<B>,
    selector: GatedSelector<B>,
    /// λ_i = σ(w · q_i + b): a learnable balance, per tracklet through its query.
    balance: Linear<B>,
    #[module(skip)]
    controller: HierarchicalMemoryController,
    #[module(skip)]
    bank_size: usize,
    #[module(skip)]
    d_model: usize,
}

/// Everything one read of the memory produces, for `n` tracklets.
#[derive(Debug, Clone)]
pub struct MemoryOutput<B: Backend> {
    /// `f̂`, the next FlexiTrack content, `[n, d]`.
    pub content: Tensor<B, 2>,
    /// `f_sh`, the shared-expert response, `[n, d]`.
    pub shared: Tensor<B, 2>,
    /// `f_pl`, the personalised retrieval, `[n, d]`.
    pub personalized: Tensor<B, 2>,
    /// `λ`, `[n, 1]`, in (0, 1).
    pub balance: Tensor<B, 2>,
    /// MoE routing weights `α`, `[n, n_e]`.
    pub expert_weights: Tensor<B, 2>,
    /// The router's top-K_r selection.
    pub routed: Routed<B>,
    /// The selector's attention over the bank, `[n, n_m]`.
    pub selector_attention: Tensor<B, 2>,
}

impl<B: Backend> ExpertTrackMemory<B> {
    /// An empty bank sized for this module.
    pub(crate) fn new_bank(&self, device: &B::Device) -> Result<MemoryBank<B>, MemoryError> {
        MemoryBank::new(self.bank_size, self.d_model, device)
    }

    /// The Hierarchical Memory Controller in use.
    pub fn controller(&self) -> &HierarchicalMemoryController {
        &self.controller
    }

    /// Stores this frame's embeddings of the listed tracklets (see
    /// [`HierarchicalMemoryController::write`]).
    ///
    /// # Shapes
    /// - `embeddings`: `[ids.len(), d]`; `confidences`: `ids.len()`
    pub fn write(
        &self,
        bank: &mut MemoryBank<B>,
        ids: &[TrackletId],
        embeddings: Tensor<B, 2>,
        confidences: &[f32],
        frame: u64,
    ) -> Result<(), MemoryError> {
        self.check_bank(bank)?;
        self.controller
            .write(bank, ids, embeddings, confidences, frame)
    }

    /// Reads the banks of the listed tracklets with their queries (normally the embeddings just
    /// written) and returns the next FlexiTrack contents.
    ///
    /// The router's readout is added to the query before the shared MoE, so the experts see the
    /// routed memory; the gated selector reads the whole bank with the query itself.
    ///
    /// # Shapes
    /// - `queries`: `[ids.len(), d]`
    /// - returns [`MemoryOutput`] with `content` `[ids.len(), d]`
    pub fn forward(
        &self,
        bank: &MemoryBank<B>,
        ids: &[TrackletId],
        queries: Tensor<B, 2>,
    ) -> Result<MemoryOutput<B>, MemoryError> {
        self.check_bank(bank)?;
        check_dims("queries", &queries.dims(), &[ids.len(), self.d_model])?;
        let (entries, occupied) = bank.read(ids)?;
        let routed = self
            .router
            .forward(queries.clone(), entries.clone(), occupied.clone());
        let moe = self.moe.forward(queries.clone() + routed.readout.clone());
        let selected = self.selector.forward(queries.clone(), entries, occupied);
        let balance = sigmoid(self.balance.forward(queries));
        Ok(MemoryOutput {
            content: fuse(balance.clone(), moe.output.clone(), selected.output.clone()),
            shared: moe.output,
            personalized: selected.output,
            balance,
            expert_weights: moe.weights,
            routed,
            selector_attention: selected.attention,
        })
    }

    fn check_bank(&self, bank: &MemoryBank<B>) -> Result<(), MemoryError> {
        check_dims(
            "bank [n_m, d]",
            &[bank.capacity(), bank.dim()],
            &[self.bank_size, self.d_model],
        )
    }
}

/// Eq. 14 of the paper: `f̂_i = λ_i f_sh_i + (1 − λ_i) f_pl_i`.
///
/// # Shapes
/// - `balance`: `[n, 1]`, `shared`, `personalized`: `[n, d]` → `[n, d]`
pub(crate) fn fuse<B: Backend>(
    balance: Tensor<B, 2>,
    shared: Tensor<B, 2>,
    personalized: Tensor<B, 2>,
) -> Tensor<B, 2> {
    shared * balance.clone() + personalized * (balance.neg() + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{TestAutodiff, assert_every_param_has_grad, copy_weights};
    use burn::backend::{Flex, NdArray};
    use burn::tensor::{Distribution, Tolerance};

    type Nd = NdArray<f32>;
    const D: usize = 8;

    fn config() -> ExpertTrackMemoryConfig {
        ExpertTrackMemoryConfig::new(D)
            .with_bank_size(6)
            .with_top_k(3)
            .with_n_experts(3)
            .with_expert_hidden(Some(12))
    }

    /// Writes `frames` frames of embeddings (seeded by `embeddings`) for tracklets 10, 11, 12 and
    /// reads the memory after the last; returns the output and the written embeddings.
    fn run<B: Backend>(
        memory: &ExpertTrackMemory<B>,
        embeddings: &[TensorData],
        device: &B::Device,
    ) -> (MemoryOutput<B>, Vec<Tensor<B, 2>>) {
        let ids = [10, 11, 12];
        let mut bank = memory.new_bank(device).unwrap();
        bank.add(&ids).unwrap();
        let mut written = Vec::new();
        for (frame, data) in embeddings.iter().enumerate() {
            let e = Tensor::<B, 2>::from_data(data.clone(), device).require_grad();
            // Tracklet 12 is missed on odd frames; confidences vary with the frame.
            let (seen, rows): (Vec<u64>, Vec<usize>) = if frame % 2 == 1 {
                (vec![10, 11], vec![0, 1])
            } else {
                (ids.to_vec(), vec![0, 1, 2])
            };
            let conf: Vec<f32> = seen
                .iter()
                .map(|&id| ((id as usize + frame) % 5) as f32 / 4.0)
                .collect();
            let rows = Tensor::from_data(
                TensorData::new(
                    rows.iter().map(|&r| r as i64).collect::<Vec<_>>(),
                    [rows.len()],
                ),
                device,
            );
            memory
                .write(
                    &mut bank,
                    &seen,
                    e.clone().select(0, rows),
                    &conf,
                    frame as u64,
                )
                .unwrap();
            written.push(e);
        }
        let last = written.last().unwrap().clone();
        (memory.forward(&bank, &ids, last).unwrap(), written)
    }

    fn frames(n: usize) -> Vec<TensorData> {
        (0..n)
            .map(|_| {
                Tensor::<Nd, 2>::random([3, D], Distribution::Normal(0.0, 1.0), &Default::default())
                    .into_data()
            })
            .collect()
    }

    #[test]
    fn shapes_and_fusion() {
        let device = Default::default();
        let memory = config().init::<Nd>(&device).unwrap();
        let (out, _) = run(&memory, &frames(9), &device);
        assert_eq!(out.content.dims(), [3, D]);
        assert_eq!(out.expert_weights.dims(), [3, 3]);
        assert_eq!(out.routed.slots.dims(), [3, 3]);
        assert_eq!(out.selector_attention.dims(), [3, 6]);
        let lambda = out.balance.clone().into_data().to_vec::<f32>().unwrap();
        assert!(lambda.iter().all(|&l| l > 0.0 && l < 1.0));
        // Eq. 14, checked element by element.
        let (sh, pl, content) = (
            out.shared.into_data().to_vec::<f32>().unwrap(),
            out.personalized.into_data().to_vec::<f32>().unwrap(),
            out.content.into_data().to_vec::<f32>().unwrap(),
        );
        for i in 0..3 * D {
            let l = lambda[i / D];
            assert!((content[i] - (l * sh[i] + (1.0 - l) * pl[i])).abs() < 1e-5);
        }
    }

    #[test]
    fn gradients_reach_every_parameter_and_the_written_embeddings() {
        let device = Default::default();
        let memory = config().init::<TestAutodiff>(&device).unwrap();
        let (out, written) = run(&memory, &frames(5), &device);
        let loss = out.content.powi_scalar(2).sum();
        let grads = loss.backward();
        // Router (W_q, b_q, W_k), MoE keys + 4, selector (W_q, b_q, W_k, W_v, b_v, W_g, b_g),
        // balance (W, b): the key projections have no bias.
        assert_eq!(assert_every_param_has_grad(&memory, &grads), 3 + 5 + 7 + 2);
        // Every frame's embedding is still in some bank slot, so every one gets a gradient.
        for (frame, e) in written.iter().enumerate() {
            let g = e.grad(&grads).map(|g| g.abs().sum().into_scalar());
            assert!(g.is_some_and(|g| g > 0.0), "frame {frame}: {g:?}");
        }
    }

    #[test]
    fn flex_matches_ndarray() {
        let nd = config().init::<Nd>(&Default::default()).unwrap();
        let flex_device = Default::default();
        let mut flex = config().init::<Flex>(&flex_device).unwrap();
        copy_weights(&nd, &mut flex);
        let data = frames(7);
        let (a, _) = run(&nd, &data, &Default::default());
        let (b, _) = run(&flex, &data, &flex_device);
        a.content
            .into_data()
            .assert_approx_eq::<f32>(&b.content.into_data(), Tolerance::absolute(1e-4));
        a.routed
            .slots
            .into_data()
            .assert_eq(&b.routed.slots.into_data(), false);
    }

    #[test]
    fn bad_configs_and_calls_are_errors() {
        let device = Default::default();
        for cfg in [
            config().with_bank_size(5),
            config().with_top_k(7),
            config().with_top_k(0),
            config().with_n_experts(0),
            config().with_stable_min_confidence(f32::NAN),
        ] {
            assert!(matches!(
                cfg.init::<Nd>(&device),
                Err(MemoryError::InvalidConfig(_))
            ));
        }
        let memory = config().init::<Nd>(&device).unwrap();
        let mut bank = memory.new_bank(&device).unwrap();
        bank.add(&[1]).unwrap();
        assert!(matches!(
            memory.forward(&bank, &[1], Tensor::zeros([2, D], &device)),
            Err(MemoryError::ShapeMismatch { .. })
        ));
        assert!(matches!(
            memory.forward(&bank, &[3], Tensor::zeros([1, D], &device)),
            Err(MemoryError::UnknownTracklet(3))
        ));
        let mut other = MemoryBank::<Nd>::new(4, D, &device).unwrap();
        other.add(&[1]).unwrap();
        assert!(matches!(
            memory.forward(&other, &[1], Tensor::zeros([1, D], &device)),
            Err(MemoryError::ShapeMismatch { .. })
        ));
        // A tracklet that was never written still reads without NaN.
        let out = memory
            .forward(&bank, &[1], Tensor::ones([1, D], &device))
            .unwrap();
        assert!(out.content.is_finite().all().into_scalar());
    }
}
