//! The training clip pipeline: clips of T consecutive frames (random one-frame skips, sometimes
//! backwards), one augmentation per clip, the 360° horizontal extension with seam clones of the
//! ground truth, resizing to the model's input size, ImageNet normalisation, and background
//! decoding with a bounded queue ([`ClipLoader`]); and, for validation and inference, the same
//! preparation without augmentation for one frame ([`prepare_frame`]) or a whole sequence in
//! order ([`FrameStream`]).
//!
//! # Augmentation
//! [`AugmentConfig`] has three presets, named by [`AugmentLevel`]: none; light, the default
//! (360° roll, mirror, brightness, contrast and saturation); and full, which adds what a
//! synthetic generator does not vary, each in some of the clips: a vertical zoom that keeps the
//! 360° whole (boxes follow it; those it moves out of view are dropped), Gaussian and horizontal
//! motion blur, sensor noise, JPEG re-encoding and cut-out rectangles (boxes unchanged: the
//! person behind one is still there). An [`Augmentation`] is drawn once per clip and applied to
//! every frame alike, so tracking through the clip stays consistent; only the noise changes from
//! frame to frame, drawn from the clip's draw and the frame's number. The order of the steps is
//! in `transform.rs`.
//!
//! The output is plain `f32` CHW buffers and targets, so this crate does not depend on Burn.
//!
//! # Extension and targets
//! A panorama `W` wide is extended to `W' = W + round(W · extend_fraction)` columns by repeating
//! its leftmost columns on the right (JRDB: 3760 → 4160, the reference code's input), then
//! resampled to `input_height × input_width`. Every box yields its piece in `[0, W')` and, where
//! they are at least `min_piece_width` source pixels wide, its copies shifted by −W (the part
//! of a seam-crossing box seen at the left edge) and +W (a box near the left edge repeated in
//! the extension), all under the box's own identity and marked [`Target::is_clone`]. Boxes are
//! `[cx, cy, w, h]` normalised by `W'` and the height.

mod augment_config;
mod augmentation;
mod blur;
mod cutout;
mod level;
mod loader;
mod noise;
mod sampler;
mod stream;
mod taps;
mod transform;

pub use augment_config::AugmentConfig;
pub use augmentation::{Augmentation, MAX_CUTOUTS};
pub(crate) use blur::Blur;
pub use cutout::Cutout;
pub use level::AugmentLevel;
pub use loader::{ClipLoader, LoaderStats};
pub use sampler::WalkPlace;
pub(crate) use sampler::{ClipSampler, ClipSpec};
pub use stream::FrameStream;
pub use transform::{ClipFrame, Plan, Target, extended_width};

use image::RgbImage;

use crate::error::{DataError, Result};
use crate::sequence::{Annotation, Frame, Sequence};

/// JRDB's extension: 400 extra columns on a 3760-wide panorama (the reference code's 4160).
pub const JRDB_EXTEND_FRACTION: f64 = 400.0 / 3760.0;

/// Settings of the clip pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipConfig {
    /// Frames per clip, T (a shorter sequence gives a shorter clip).
    pub clip_len: usize,
    /// Probability that a step of the clip skips one frame (reference: 0.5).
    pub skip_prob: f64,
    /// Probability that a clip is played backwards (reference: 0.1).
    pub reverse_prob: f64,
    /// Network input height.
    pub input_height: usize,
    /// Network input width (of the extended panorama).
    pub input_width: usize,
    /// Columns added by the 360° extension, as a fraction of the panorama width.
    pub extend_fraction: f64,
    /// Boxes less visible than this are not targets.
    pub min_visibility: f32,
    /// Seam pieces narrower than this (source pixels) are not targets.
    pub min_piece_width: f64,
    /// Per-clip augmentation.
    pub augment: AugmentConfig,
    /// Seed of the clip stream.
    pub seed: u64,
    /// Decoding threads.
    pub workers: usize,
    /// Clips decoded ahead of the consumer at most (the bounded queue's capacity).
    pub queue: usize,
    /// Leave out clips whose images cannot be decoded (counted in [`LoaderStats`]) instead of
    /// failing.
    pub skip_bad_frames: bool,
    /// Clips that follow each other through a sequence, so that a tracker's memory can carry
    /// from one clip to the next ([`WalkConfig`]); `None`: every clip is drawn on its own.
    pub walks: Option<WalkConfig>,
}

/// Walks: clip `k` of the stream is part `k / walks` of walk `k % walks`. A walk plays
/// episodes one after the other; an episode is `clips` consecutive clips, without gaps or
/// skips, through one sequence, from a random start, forwards or backwards and with one
/// augmentation throughout. With `walks` equal to the clips of an optimizer step, the clip at
/// place i of a step continues the clip at place i of the step before; with m times as many,
/// the walks are taken in turn and the clip continues the one at place i, m steps before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WalkConfig {
    /// Walks side by side.
    pub walks: usize,
    /// Clips per episode.
    pub clips: usize,
}

impl ClipConfig {
    /// The `small` preset's input: 128×512 after extension and resize.
    pub fn small() -> Self {
        Self {
            clip_len: 4,
            skip_prob: 0.5,
            reverse_prob: 0.1,
            input_height: 128,
            input_width: 512,
            extend_fraction: JRDB_EXTEND_FRACTION,
            min_visibility: 0.1,
            min_piece_width: 2.0,
            augment: AugmentConfig::default(),
            seed: 0,
            workers: 2,
            queue: 4,
            skip_bad_frames: false,
            walks: None,
        }
    }

    /// The `paper` preset's input: JRDB's 480×3760 extended to 480×4160, not resized.
    pub fn paper() -> Self {
        Self {
            clip_len: 5,
            input_height: 480,
            input_width: 4160,
            ..Self::small()
        }
    }

    /// Checks the settings; the message names the wrong one.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let checks = [
            (self.clip_len >= 1, "clip length must be at least 1"),
            (
                (0.0..=1.0).contains(&self.skip_prob),
                "skip probability must be in [0, 1]",
            ),
            (
                (0.0..=1.0).contains(&self.reverse_prob),
                "reverse probability must be in [0, 1]",
            ),
            (
                self.input_height >= 1 && self.input_width >= 1,
                "input size must be positive",
            ),
            (
                (0.0..=1.0).contains(&self.extend_fraction),
                "extend fraction must be in [0, 1]",
            ),
            (
                self.min_piece_width.is_finite(),
                "minimum piece width must be finite",
            ),
            (
                self.workers >= 1 && self.queue >= 1,
                "workers and queue must be at least 1",
            ),
        ];
        checks
            .iter()
            .find(|(ok, _)| !ok)
            .map_or(Ok(()), |(_, m)| Err((*m).to_string()))?;
        self.augment.validate()
    }
}

/// A decoded clip, ready for the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// Position in the clip stream.
    pub index: u64,
    /// Index of the sequence in the loader's list, and its name.
    pub sequence: usize,
    /// The sequence's name.
    pub sequence_name: String,
    /// Whether the frames play backwards.
    pub reversed: bool,
    /// Where the clip lies on its walk ([`WalkConfig`]); `None` for a clip drawn on its own.
    pub walk: Option<WalkPlace>,
    /// The frames, in playing order.
    pub frames: Vec<ClipFrame>,
    /// Input height and width of every frame.
    pub height: usize,
    /// See `height`.
    pub width: usize,
}

/// Builds the clip `spec` from `sequences`: loads, augments, extends, resizes and normalises
/// each frame. A frame that cannot be loaded is an error naming its file.
pub(crate) fn build_clip(
    sequences: &[Sequence],
    spec: &ClipSpec,
    config: &ClipConfig,
) -> Result<Clip> {
    let sequence = sequences.get(spec.sequence).ok_or_else(|| {
        DataError::invalid("clip", format!("no sequence number {}", spec.sequence))
    })?;
    let plan = Plan::new(config, sequence.width, sequence.height, spec.augmentation)?;
    let frames = spec
        .frames
        .iter()
        .map(|&i| {
            let frame = sequence.frames.get(i).ok_or_else(|| {
                DataError::invalid(
                    &sequence.name,
                    format!("frame index {i} outside its {} frames", sequence.len()),
                )
            })?;
            prepare(&plan, sequence, frame, config)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Clip {
        index: spec.index,
        sequence: spec.sequence,
        sequence_name: sequence.name.clone(),
        reversed: spec.reversed,
        walk: spec.walk,
        frames,
        height: config.input_height,
        width: config.input_width,
    })
}

/// One frame without augmentation, for validation and inference: the same extension, resize
/// and normalisation as training (`number` and `timestamp` are left 0 for the caller).
pub fn prepare_frame(
    image: &RgbImage,
    annotations: &[Annotation],
    config: &ClipConfig,
) -> Result<ClipFrame> {
    let plan = Plan::new(
        config,
        image.width(),
        image.height(),
        Augmentation::IDENTITY,
    )?;
    Ok(ClipFrame {
        image: plan.image(image)?,
        targets: plan.targets(annotations, config),
        number: 0,
        timestamp: 0.0,
    })
}

/// Loads `frame` of `sequence` and prepares it with `plan`. An image that cannot be loaded, or
/// whose size is not the sequence's, is an error naming it.
pub(crate) fn prepare(
    plan: &Plan,
    sequence: &Sequence,
    frame: &Frame,
    config: &ClipConfig,
) -> Result<ClipFrame> {
    let image = sequence.load_frame(frame)?;
    Ok(ClipFrame {
        image: plan.frame_image(&image, u64::from(frame.number))?,
        targets: plan.targets(&frame.annotations, config),
        number: frame.number,
        timestamp: frame.timestamp,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{SynthConfig, SynthSequence};

    #[test]
    fn presets_are_valid() {
        ClipConfig::small().validate().unwrap();
        ClipConfig::paper().validate().unwrap();
        ClipConfig {
            augment: AugmentConfig::full(),
            ..ClipConfig::small()
        }
        .validate()
        .unwrap();
        assert_eq!(extended_width(&ClipConfig::paper(), 3760), 4160);
        let bad = ClipConfig {
            skip_prob: 2.0,
            ..ClipConfig::small()
        };
        assert!(bad.validate().unwrap_err().contains("skip"));
    }

    #[test]
    fn builds_a_clip_from_synthetic_frames() {
        let synth = SynthConfig {
            width: 256,
            height: 64,
            frames: 20,
            ..SynthConfig::default()
        };
        let seq = SynthSequence::new(&synth, 1, "s")
            .unwrap()
            .into_sequence()
            .unwrap();
        let config = ClipConfig {
            input_height: 64,
            input_width: 288,
            clip_len: 3,
            ..ClipConfig::small()
        };
        let sampler = ClipSampler::new(&config, &[seq.len()]).unwrap();
        let spec = sampler.clip(0, &config.augment);
        let clip = build_clip(std::slice::from_ref(&seq), &spec, &config).unwrap();
        assert_eq!(clip.frames.len(), 3);
        for f in &clip.frames {
            assert_eq!(f.image.len(), 3 * 64 * 288);
            assert!(f.image.iter().all(|v| v.is_finite() && v.abs() < 3.0));
            for t in &f.targets {
                assert!(t.cxcywh.iter().all(|v| (0.0..=1.0).contains(v)), "{t:?}");
            }
        }
        let total: usize = clip.frames.iter().map(|f| f.targets.len()).sum();
        assert!(total > 0);
    }

    #[test]
    fn a_clip_with_every_augmentation_is_the_same_when_built_again() {
        let synth = SynthConfig {
            width: 128,
            height: 32,
            frames: 10,
            ..SynthConfig::default()
        };
        let seq = SynthSequence::new(&synth, 2, "s")
            .unwrap()
            .into_sequence()
            .unwrap();
        let config = ClipConfig {
            input_height: 32,
            input_width: 144,
            clip_len: 3,
            augment: AugmentConfig::every_effect(),
            ..ClipConfig::small()
        };
        config.validate().unwrap();
        let sampler = ClipSampler::new(&config, &[seq.len()]).unwrap();
        let spec = sampler.clip(5, &config.augment);
        assert!(spec.augmentation.jpeg_quality.is_some() && spec.augmentation.zoom != 1.0);
        let sequences = std::slice::from_ref(&seq);
        let clip = build_clip(sequences, &spec, &config).unwrap();
        assert_eq!(clip, build_clip(sequences, &spec, &config).unwrap());
        for f in &clip.frames {
            assert!(f.image.iter().all(|v| v.is_finite() && v.abs() < 3.0));
            for t in &f.targets {
                assert!(t.cxcywh.iter().all(|v| (0.0..=1.0).contains(v)), "{t:?}");
            }
        }
    }

    #[test]
    fn wrong_image_size_names_the_frame() {
        let synth = SynthConfig {
            width: 64,
            height: 16,
            frames: 2,
            ..SynthConfig::default()
        };
        let mut seq = SynthSequence::new(&synth, 1, "s")
            .unwrap()
            .into_sequence()
            .unwrap();
        seq.width = 65;
        let config = ClipConfig {
            clip_len: 1,
            ..ClipConfig::small()
        };
        let spec = ClipSampler::new(&config, &[2])
            .unwrap()
            .clip(0, &config.augment);
        let err = build_clip(&[seq], &spec, &config).unwrap_err().to_string();
        assert!(err.contains("64x16") && err.contains("65x16"), "{err}");
    }
}
