//! The OmniTrack++ network in Burn: the ResNet backbone, the DynamicSSM block with its fused
//! selective-scan op, the deformable encoder and decoder, the learnable, FlexiTrack and
//! denoising instances, and the ExpertTrack Memory with the shared Mixture-of-Experts.
//!
//! [`OmniTrack`] assembles them; [`Preset`] names the configurations. Per frame the network
//! takes a [`FrameInput`] (the image and the FlexiTrack queries of the live tracklets, built
//! by [`TrackFeedback`] from the memory) and gives a [`FrameOutput`]. A checkpoint's network
//! record is checked against its configuration before loading ([`decode_fitting_record`]) and
//! against its recorded hash ([`RecordHashes`]). Everything runs on any [`TrackerBackend`], a
//! backend with the custom ops of [`ops`].
//!
//! The transformer, the ExpertTrack Memory and the small layers they share are internal: they
//! are reached through [`OmniTrackConfig`]'s fields and [`OmniTrack`]'s methods.

pub mod backbone;
pub(crate) mod boxes;
pub mod device;
pub mod dssm;
pub mod error;
pub mod feedback;
pub mod host;
pub mod instances;
pub(crate) mod memory;
pub(crate) mod mlp;
pub mod omnitrack;
pub mod ops;
pub mod preset;
pub mod record_hash;
pub mod record_layout;
pub mod summary;
pub(crate) mod transformer;

#[cfg(test)]
pub(crate) mod testing;

pub use backbone::{BatchNormMode, ResNet, TorchvisionLoad, WeightsError};
pub use dssm::DssmLevels;
pub use error::ModelError;
pub use feedback::{FeedbackEntry, TrackFeedback};
pub use instances::{QueryLayout, TrackQueries};
pub use omnitrack::{FrameInput, FrameOutput, OmniTrack, OmniTrackConfig};
pub use ops::TrackerBackend;
pub use preset::Preset;
pub use record_hash::{RecordFileError, RecordHashes};
pub use record_layout::{RecordLayoutError, check_record_fits, decode_fitting_record};
