//! The OmniTrack++ network as a [`crate::pipeline::FrameModel`].

use std::path::Path;

use crate::error::InferError;
use crate::pipeline::FrameModel;

/// Loads a trained network from a checkpoint folder.
pub fn load(checkpoint: &Path) -> Result<Box<dyn FrameModel>, InferError> {
    Err(InferError::Network {
        path: checkpoint.to_path_buf(),
        message: "loading the network is not available in this build".into(),
    })
}
