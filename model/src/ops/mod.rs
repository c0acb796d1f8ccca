//! Custom Burn ops.
//!
//! Equations (numbered in order of appearance in the paper's source, Sec. 3 starting at Eq. 1):
//! - Eq. 7, the S6 transformation `F_S6` (Fig. 4's multi-directional S6) —
//!   [`selective_scan::selective_scan`];
//! - Eq. 6, the sampling of S4 inside the dynamic convolution `D_conv`, and the sampling of the
//!   encoder's and decoder's deformable attention (Fig. 3) — the
//!   [`bilinear_sampling::BilinearSamplingBackend`] op.
//!
//! Not from the paper: [`conv2d::Conv2dBackend`], Burn's convolution with the kernels a backend
//! picks for a shape steered, for speed.

#[cfg(feature = "cube")]
mod atomic;
pub mod bilinear_sampling;
pub mod conv2d;
mod host;
pub mod selective_scan;

use bilinear_sampling::BilinearSamplingBackend;
use conv2d::Conv2dBackend;
use selective_scan::SelectiveScanBackend;

/// A backend with every custom op the network needs; implemented for each backend that has
/// them all (NdArray, Flex, their `Autodiff`, and every `CubeBackend` — wgpu, CUDA — with the `wgpu` or `cuda`
/// feature).
pub trait TrackerBackend: SelectiveScanBackend + BilinearSamplingBackend + Conv2dBackend {}

impl<B: SelectiveScanBackend + BilinearSamplingBackend + Conv2dBackend> TrackerBackend for B {}
