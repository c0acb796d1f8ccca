//! The OmniTrack++ network in Burn: the ResNet backbone, the DynamicSSM block with its fused
//! selective-scan op, the deformable encoder and decoder, the learnable, FlexiTrack and
//! denoising instances, and the ExpertTrack Memory with the shared Mixture-of-Experts.
//!
//! [`OmniTrack`] assembles them; [`Preset`] names the configurations. Per frame the network
//! takes a [`FrameInput`] (the image and the FlexiTrack queries of the live tracklets, built
//! by [`FeedbackLoop`] from the memory) and gives a [`FrameOutput`]. A checkpoint's network
//! record is checked against its configuration before loading ([`decode_fitting_record`]) and
//! against its recorded hash ([`RecordHashes`]). Everything runs on any [`TrackerBackend`], a
//! backend with the custom ops of [`ops`].
//!
//! The transformer, the ExpertTrack Memory and the small layers they share are internal: they
//! are reached through [`OmniTrackConfig`]'s fields and [`OmniTrack`]'s methods.

#![cfg_attr(not(feature = "cube"), warn(unreachable_pub))]

mod backbone;
pub(crate) mod boxes;
pub mod device;
mod dssm;
mod error;
mod feedback;
pub mod host;
mod instances;
pub(crate) mod memory;
pub(crate) mod mlp;
mod omnitrack;
pub mod ops;
mod preset;
mod record_hash;
mod record_layout;
mod summary;
pub(crate) mod transformer;

#[cfg(test)]
pub(crate) mod testing;

// The network, its configuration and presets, and one frame's input and output.
pub use omnitrack::{FrameInput, FrameOutput, OmniTrack, OmniTrackConfig, check_input_size};
pub use preset::Preset;
pub use summary::ParameterSummary;
// Switches of the backbone and the DynamicSSM block, and BatchNorm statistics.
pub use backbone::precise_stats::recalibrate;
pub use backbone::{BatchNormMode, ResNet, TorchvisionLoad, WeightsError};
pub use dssm::DssmLevels;
// The queries and the trajectory feedback between frames.
pub use feedback::{Carried, FeedbackEntry, FeedbackLoop};
pub use instances::{QueryLayout, TrackQueries};
// The backend the network runs on.
pub use ops::TrackerBackend;
// Checkpoint records: layout checks, content hashes, decoding on a deep stack.
pub use record_hash::{RecordFileError, RecordHashes, check_record_file, read_record_file};
pub use record_layout::{
    check_record_fits, decode_fitting_record, load_error_message, on_record_stack,
};
// Errors.
pub use error::ModelError;
