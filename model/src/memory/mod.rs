//! ExpertTrack Memory (paper Sec. 3.4): a bounded per-tracklet bank of embeddings, split into a
//! Stable Identity Memory (confidence-selected keyframes) and a Dynamic Interaction Memory (the
//! most recent frames), filled by a Hierarchical Memory Controller, read by a top-K_r router, a
//! shared Mixture-of-Experts and a gated selector, whose fused output becomes the next frame's
//! FlexiTrack content.
//!
//! Equations (numbered in order of appearance in the paper's source, Sec. 3 starting at Eq. 1):
//! - Eq. 11, the bank `M_i = {f_i^(t_1), …, f_i^(t_n_m)}` — [`bank::MemoryBank`];
//! - Eq. 12, the shared MoE `f_sh = Σ_k α_k E_k(q)`, `α = softmax_k score(q, E_k)` —
//!   [`moe::SharedMoe::forward`];
//! - Eq. 13, `f_pl = GatedSelect(M_i, q_i)` — [`selector::GatedSelector::forward`];
//! - Eq. 14, `f̂ = λ f_sh + (1 − λ) f_pl` — [`expert_track::fuse`].
//!
//! Fig. 5's boxes without an equation:
//! - Hierarchical Memory Controller —
//!   [`hierarchical_controller::HierarchicalMemoryController::write`] (slots picked by
//!   [`hierarchical_controller::HierarchicalMemoryController::place`]);
//! - Router (top-K_r) — [`router::MemoryRouter::forward`].
//!
//! Per frame: [`ExpertTrackMemory::write`] stores each live tracklet's decoder embedding, then
//! [`ExpertTrackMemory::forward`] reads the banks with those embeddings as queries.

pub(crate) mod bank;
pub(crate) mod expert_track;
pub(crate) mod hierarchical_controller;
pub(crate) mod moe;
pub(crate) mod router;
pub(crate) mod selector;

pub(crate) use bank::{MemoryBank, MemoryError, TrackletId};
pub(crate) use expert_track::{ExpertTrackMemory, ExpertTrackMemoryConfig};

/// Score given to empty bank slots before a softmax: far below any real score, but finite so a
/// bank with no entry yields uniform weights over zero vectors instead of NaN.
pub(crate) const EMPTY_SLOT_SCORE: f32 = -1e9;
