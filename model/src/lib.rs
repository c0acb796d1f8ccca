//! The OmniTrack++ network in Burn: the ResNet backbone, the DynamicSSM block with its fused
//! selective-scan op, the deformable encoder and decoder, the learnable, FlexiTrack and
//! denoising instances, and the ExpertTrack Memory with the shared Mixture-of-Experts.
//!
//! [`omnitrack::OmniTrack`] assembles them; [`preset::Preset`] names the configurations.

pub mod backbone;
pub mod boxes;
pub mod device;
pub mod dssm;
pub mod error;
pub mod feedback;
pub mod host;
pub mod instances;
pub mod memory;
pub mod mlp;
pub mod omnitrack;
pub mod ops;
pub mod preset;
pub mod record_hash;
pub mod record_layout;
pub mod summary;
pub mod transformer;

#[cfg(test)]
pub(crate) mod testing;
