//! The DynamicSSM block (paper Sec. 3.2) and its parts.
//!
//! Equations (numbered in order of appearance in the paper's source, Sec. 3 starting at Eq. 1):
//! - Eq. 5, `D, S = D_est(S4), σ(S_est(S4))` — [`distortion::DistortionEstimator::forward`];
//! - Eq. 6, `Z = D_conv(D ⊙ S, S4)` — [`refinement::DistortionAwareRefinement::forward`];
//! - Eq. 7, `Z* = 1/L Σ_d F_S6(S_d(Z))` — [`s6::DirectionalS6::forward`]: `S_d` is
//!   `s6::to_sequences` (L = 4 scan orders), the mean `s6::from_sequences`, and `F_S6` the op
//!   [`crate::ops::selective_scan::selective_scan`];
//! - Eq. 8, `F = Fuse(C(S4) ⊕ Z*)` — [`fusion::FeatureFusion::forward`] (`C` is
//!   [`fusion::ConvBnAct`]).
//!
//! Fig. 4, the block, stage by stage — [`dynamic_ssm::DynamicSsm::forward`]; its place among the
//! encoder's input levels (the S3/S4/S5 ablation of Sec. 5.3) — `placement::apply_placed`.

pub(crate) mod distortion;
pub(crate) mod dynamic_ssm;
pub(crate) mod fusion;
pub(crate) mod placement;
pub(crate) mod refinement;
pub(crate) mod s6;

pub(crate) use dynamic_ssm::{DynamicSsm, DynamicSsmConfig};
pub use placement::DssmLevels;
pub(crate) use placement::DynamicSsmPlacementConfig;
pub(crate) use placement::apply_placed;
