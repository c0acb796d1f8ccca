//! Shared vocabulary of OmniTrack++: boxes, frames, sequences and tracks, the data-set
//! readers and writers (MOTChallenge, JRDB), the synthetic panorama generator and the
//! training clip pipeline.
//!
//! Nothing here depends on Burn: the clip pipeline hands out plain `f32` buffers.

#![warn(unreachable_pub)]

pub mod clip;
mod counting_alloc;
pub mod dataset;
pub mod draw;
pub mod durable;
mod error;
pub mod format;
mod geometry;
mod jpeg;
mod preview;
pub mod rng;
pub mod sequence;
pub mod synth;
mod text;

// Boxes and errors, used by every crate.
pub use error::{DataError, Result};
pub use geometry::BBox;
// Text files read with the file's name in every error.
pub use text::read_text;
// `data preview`'s contact sheets.
pub use preview::write_preview;
// Heap measurement for tests and benchmarks (installed as their global allocator).
pub use counting_alloc::CountingAlloc;
