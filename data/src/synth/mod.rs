//! Synthetic equirectangular panoramas seen from a legged robot: the embedded default data set.
//!
//! Each sequence is drawn from one seed: people walk straight paths (with sway and pauses)
//! through a ring of distances around the camera, so they enter and leave, pass in front of
//! each other and cross the 0/360° seam; their image height varies about
//! `max_distance / min_distance` = 5× with the default knobs. The camera turns (yaw, which
//! also rotates the textured backdrop), pitches, rolls and bobs as a quadruped (QuadTrack) or a
//! wheel-legged robot (BipTrack) does. Rendering is a pure function of (seed, frame index), so
//! frames can be made in any order, in memory for training or written in the MOTChallenge
//! layout.
//!
//! # Knobs ([`SynthConfig`]; defaults in parentheses)
//! - `width`×`height` (512×128): the full 360° at 0.70°/px, 90° vertical field of view. This
//!   is the `small` preset's input size, so its clips need no down-scaling beyond the 360°
//!   extension; pass 1024×256 or 3760×480 for sharper or JRDB-sized frames.
//! - `frames` (150) at `frame_rate` (15 fps, as JRDB): 10 s per sequence.
//! - `crowd` (6): mean number of people present at once.
//! - `min_distance`..`max_distance` (1.5..7.5 m): the ring people walk through.
//! - `camera_height` (0.7 m), `motion_scale` (1; 0 gives a still camera).
//!
//! # Splits
//! Training and test sequences come from disjoint seeds: sequence `i` of a split uses
//! [`sequence_seed`]`(base, split, i)`, an injective function of `(split, i)` for one `base`
//! ([`DEFAULT_SEED`]). The default split is [`DEFAULT_TRAIN_SEQUENCES`] training and
//! [`DEFAULT_TEST_SEQUENCES`] test sequences, named `synth-train-0000`…, `synth-test-0000`….

mod backdrop;
mod body;
mod config;
mod noise;
mod render;
mod scene;
mod sequence;
mod style;
mod write;

pub use config::{
    DEFAULT_SEED, DEFAULT_TEST_SEQUENCES, DEFAULT_TRAIN_SEQUENCES, SynthConfig, SynthSplit,
    sequence_seed,
};
pub use sequence::{SynthSequence, synth_split};
pub use style::{Body, Scenery, StyleChoice};
