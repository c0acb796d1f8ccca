//! Custom Burn ops.

#[cfg(feature = "cube")]
mod atomic;
pub mod bilinear_sampling;
mod host;
pub mod selective_scan;

use bilinear_sampling::BilinearSamplingBackend;
use selective_scan::SelectiveScanBackend;

/// A backend with every custom op the network needs; implemented for each backend that has
/// them all (NdArray, Flex, their `Autodiff`, and every `CubeBackend` — wgpu, CUDA — with the `wgpu` or `cuda`
/// feature).
pub trait TrackerBackend: SelectiveScanBackend + BilinearSamplingBackend {}

impl<B: SelectiveScanBackend + BilinearSamplingBackend> TrackerBackend for B {}
