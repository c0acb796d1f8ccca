//! Errors of the network as a whole.

use crate::backbone::ResNetError;
use crate::memory::MemoryError;
use crate::transformer::TransformerError;

/// Why a network could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The backbone configuration is invalid.
    #[error(transparent)]
    Backbone(#[from] ResNetError),
    /// The encoder or decoder rejected its configuration or inputs.
    #[error(transparent)]
    Transformer(#[from] TransformerError),
    /// The ExpertTrack Memory rejected its configuration or inputs.
    #[error(transparent)]
    Memory(#[from] MemoryError),
    /// A configuration value that cannot work.
    #[error("invalid network configuration: {0}")]
    InvalidConfig(String),
    /// An input of the wrong shape.
    #[error("invalid network input: {0}")]
    InvalidInput(String),
    /// A DynamicSSM stage name that does not exist.
    #[error("unknown DynamicSSM stage `{0}`: expected s3, s4 or s5")]
    UnknownStage(String),
    /// A preset name that does not exist.
    #[error("unknown preset `{0}`: expected tiny, small or paper")]
    UnknownPreset(String),
}
