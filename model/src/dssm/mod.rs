//! The DynamicSSM block (paper Sec. 3.2) and its parts.

pub mod distortion;
pub mod dynamic_ssm;
pub mod fusion;
pub mod placement;
pub mod refinement;
pub mod s6;

pub use dynamic_ssm::{DynamicSsm, DynamicSsmConfig};
pub use placement::{DssmLevels, DynamicSsmPlacementConfig, apply_placed};
