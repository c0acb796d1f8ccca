//! Shared vocabulary of OmniTrack++: boxes, frames, sequences and tracks, the data-set
//! readers and writers (MOTChallenge, JRDB), the synthetic panorama generator and the
//! training clip pipeline.
//!
//! Nothing here depends on Burn: the clip pipeline hands out plain `f32` buffers.

pub mod clip;
pub mod counting_alloc;
pub mod dataset;
pub mod draw;
pub mod durable;
pub mod error;
pub mod format;
pub mod geometry;
pub mod preview;
pub mod rng;
pub mod sequence;
pub mod synth;
pub mod text;

pub use error::{DataError, Result};
pub use geometry::BBox;
