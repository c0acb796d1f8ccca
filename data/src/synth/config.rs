//! The generator's knobs, and the splits and seeds of the synthetic data set.

use std::fmt;

use super::style::StyleChoice;
use crate::rng::mix64;

/// Base seed of the default synthetic data set.
pub const DEFAULT_SEED: u64 = 2025;
/// Number of sequences of the default training split.
pub const DEFAULT_TRAIN_SEQUENCES: u32 = 8;
/// Number of sequences of the default test split.
pub const DEFAULT_TEST_SEQUENCES: u32 = 4;
/// The knobs of the generator (see the module documentation for what each does).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Image width in pixels (the full 360°).
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Frames per sequence.
    pub frames: usize,
    /// Frames per second.
    pub frame_rate: f64,
    /// Mean number of people present at once.
    pub crowd: f64,
    /// Closest approach of a path to the camera (metres).
    pub min_distance: f64,
    /// Radius of the ring where people enter and leave (metres).
    pub max_distance: f64,
    /// Camera height above the ground (metres).
    pub camera_height: f64,
    /// Scale of the camera's yaw, pitch, roll and bobbing (0 = still camera).
    pub motion_scale: f64,
    /// The world family of each sequence (random per sequence by default).
    pub style: StyleChoice,
    /// Under `random`, the share of training sequences drawn as the classic world (0 by
    /// default), so that a fine-tune on the varied worlds keeps seeing the classic one.
    pub classic_share: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            width: 512,
            height: 128,
            frames: 150,
            frame_rate: 15.0,
            crowd: 6.0,
            min_distance: 1.5,
            max_distance: 7.5,
            camera_height: 0.7,
            motion_scale: 1.0,
            style: StyleChoice::Random,
            classic_share: 0.0,
        }
    }
}

impl SynthConfig {
    /// Checks the knobs; the message says which one is wrong.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let finite = [
            self.frame_rate,
            self.crowd,
            self.min_distance,
            self.max_distance,
            self.camera_height,
            self.motion_scale,
            self.classic_share,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err("every knob must be a finite number".into());
        }
        let checks = [
            (
                self.width >= 16 && self.width <= 16_384,
                "width must be in 16..=16384",
            ),
            (
                self.height >= 8 && self.height <= self.width,
                "height must be in 8..=width",
            ),
            (
                self.frames >= 1 && self.frames <= 1_000_000,
                "frames must be in 1..=1000000",
            ),
            (self.frame_rate > 0.0, "frame rate must be positive"),
            (
                self.crowd >= 0.0 && self.crowd <= 200.0,
                "crowd must be in 0..=200",
            ),
            (
                self.min_distance >= 0.5,
                "min distance must be at least 0.5 m",
            ),
            (
                self.max_distance > self.min_distance,
                "max distance must exceed min distance",
            ),
            (
                self.camera_height > 0.0 && self.camera_height < 1.4,
                "camera height must be in (0, 1.4) m",
            ),
            (
                self.motion_scale >= 0.0 && self.motion_scale <= 5.0,
                "motion scale must be in 0..=5",
            ),
            (
                (0.0..=1.0).contains(&self.classic_share),
                "classic share must be in 0..=1",
            ),
            (
                self.classic_share == 0.0 || self.style == StyleChoice::Random,
                "a classic share needs style random",
            ),
        ];
        checks
            .iter()
            .find(|(ok, _)| !ok)
            .map_or(Ok(()), |(_, m)| Err((*m).to_string()))
    }
}

/// Which split a synthetic sequence belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SynthSplit {
    /// Training sequences.
    Train,
    /// Test sequences: new seeds, the training sequences' families.
    Test,
    /// Sequences of families (surroundings and body models) that no training or test sequence
    /// uses.
    Heldout,
}

impl fmt::Display for SynthSplit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Train => "train",
            Self::Test => "test",
            Self::Heldout => "heldout",
        })
    }
}

/// The seed of sequence `index` of `split`. For one `base`, distinct `(split, index)` give
/// distinct seeds: the inner value differs in bits 62–63 between splits and in the low 32 bits
/// within one, and [`mix64`] is a bijection.
pub fn sequence_seed(base: u64, split: SynthSplit, index: u32) -> u64 {
    let split_bits = match split {
        SynthSplit::Train => 0,
        SynthSplit::Test => 1 << 63,
        SynthSplit::Heldout => 1 << 62,
    };
    mix64(mix64(base) ^ split_bits ^ u64::from(index))
}

/// The folder name of sequence `index` of `split`.
pub(crate) fn sequence_name(split: SynthSplit, index: u32) -> String {
    format!("synth-{split}-{index:04}")
}

/// A small, quick configuration (256×64, 40 frames) for the generator's tests.
#[cfg(test)]
pub(crate) fn small_test_config() -> SynthConfig {
    SynthConfig {
        width: 256,
        height: 64,
        frames: 40,
        ..SynthConfig::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn seeds_are_disjoint_across_splits() {
        let mut seen = HashSet::new();
        for split in [SynthSplit::Train, SynthSplit::Test, SynthSplit::Heldout] {
            for i in 0..1000 {
                assert!(seen.insert(sequence_seed(DEFAULT_SEED, split, i)));
            }
        }
        assert_eq!(sequence_name(SynthSplit::Test, 3), "synth-test-0003");
    }
}
