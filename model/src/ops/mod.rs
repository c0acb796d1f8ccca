//! Custom Burn ops.

pub mod bilinear_sampling;
mod host;
pub mod selective_scan;

use bilinear_sampling::BilinearSamplingBackend;
use selective_scan::SelectiveScanBackend;

/// A backend with every custom op the network needs; implemented for each backend that has
/// them all (NdArray, Flex, their `Autodiff`, and wgpu with the `wgpu` feature).
pub trait TrackerBackend: SelectiveScanBackend + BilinearSamplingBackend {}

impl<B: SelectiveScanBackend + BilinearSamplingBackend> TrackerBackend for B {}
