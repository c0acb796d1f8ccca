//! The OmniTrack++ network in Burn: the ResNet backbone, the DynamicSSM block with its fused
//! selective-scan op, and the ExpertTrack Memory with the shared Mixture-of-Experts.

pub mod backbone;
pub mod dssm;
pub mod memory;
pub mod ops;

#[cfg(test)]
pub(crate) mod testing;
