//! Which frames make up clip number `k`: a sequence, a start, T frames with random one-frame
//! skips, maybe played backwards, plus the clip's augmentation draw.
//!
//! Clip `k` is a pure function of (seed, k), so the stream of clips is the same for any number
//! of worker threads, and resuming at clip `k` continues the stream exactly.

use super::transform::Augmentation;
use super::{AugmentConfig, ClipConfig};
use crate::error::{DataError, Result};
use crate::rng::Rng;

/// The frames of one clip.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ClipSpec {
    /// Position of this clip in the stream.
    pub index: u64,
    /// Index of the sequence in the loader's list.
    pub sequence: usize,
    /// Frame indices (0-based, into `Sequence::frames`) in the order they are played.
    pub frames: Vec<usize>,
    /// `true` when the clip is played backwards.
    pub reversed: bool,
    /// The augmentation applied to every frame of the clip.
    pub augmentation: Augmentation,
}

/// Draws clips from sequences of the given lengths.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ClipSampler {
    seed: u64,
    clip_len: usize,
    skip_prob: f64,
    reverse_prob: f64,
    /// Cumulative number of frames, to pick a sequence in proportion to its length.
    cumulative: Vec<usize>,
}

impl ClipSampler {
    /// A sampler over sequences of `lengths` frames; no sequences, or one with no frames, is
    /// an error.
    pub(crate) fn new(config: &ClipConfig, lengths: &[usize]) -> Result<Self> {
        if lengths.is_empty() || lengths.contains(&0) {
            return Err(DataError::invalid(
                "clip sampler",
                "no sequences, or a sequence with no frames",
            ));
        }
        let mut total = 0;
        let cumulative = lengths.iter().map(|&l| {
            total += l;
            total
        });
        Ok(Self {
            seed: config.seed,
            clip_len: config.clip_len.max(1),
            skip_prob: config.skip_prob,
            reverse_prob: config.reverse_prob,
            cumulative: cumulative.collect(),
        })
    }

    /// Clip number `index` of the stream, with augmentation drawn from `augment`.
    pub(crate) fn clip(&self, index: u64, augment: &AugmentConfig) -> ClipSpec {
        let mut rng = Rng::new(self.seed).fork(index);
        let total = self.cumulative.last().copied().unwrap_or(0);
        let pick = rng.below(total);
        let sequence = self.cumulative.partition_point(|&c| c <= pick);
        let len = self.cumulative[sequence]
            - if sequence == 0 {
                0
            } else {
                self.cumulative[sequence - 1]
            };
        let frames = self.frames(&mut rng, len);
        let reversed = rng.chance(self.reverse_prob);
        let frames = if reversed {
            frames.into_iter().rev().collect()
        } else {
            frames
        };
        let augmentation = Augmentation::sample(&mut rng, augment);
        ClipSpec {
            index,
            sequence,
            frames,
            reversed,
            augmentation,
        }
    }

    /// Up to `clip_len` increasing frame indices in `0..len`: consecutive, but each step skips
    /// one frame with probability `skip_prob` while the span still fits.
    fn frames(&self, rng: &mut Rng, len: usize) -> Vec<usize> {
        let t = self.clip_len.min(len);
        let steps: Vec<usize> = (1..t)
            .map(|_| if rng.chance(self.skip_prob) { 2 } else { 1 })
            .collect();
        let mut span: usize = steps.iter().sum();
        // Drop skips from the end until the clip fits the sequence.
        let mut steps = steps;
        for s in steps.iter_mut().rev() {
            if span < len {
                break;
            }
            if *s == 2 {
                *s = 1;
                span -= 1;
            }
        }
        let start = rng.below(len - span);
        let mut frames = Vec::with_capacity(t);
        let mut f = start;
        frames.push(f);
        for s in steps {
            f += s;
            frames.push(f);
        }
        frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sampler(clip_len: usize, lengths: &[usize]) -> ClipSampler {
        let config = ClipConfig {
            clip_len,
            ..ClipConfig::small()
        };
        ClipSampler::new(&config, lengths).unwrap()
    }

    #[test]
    fn clips_are_deterministic_and_vary() {
        let s = sampler(5, &[40, 10, 100]);
        let aug = AugmentConfig::default();
        assert_eq!(s.clip(3, &aug), s.clip(3, &aug));
        let clips: Vec<ClipSpec> = (0..400).map(|k| s.clip(k, &aug)).collect();
        assert!(clips.iter().any(|c| c.reversed) && clips.iter().any(|c| !c.reversed));
        let skipped = clips
            .iter()
            .any(|c| c.frames.windows(2).any(|w| w[0].abs_diff(w[1]) == 2));
        assert!(skipped);
        let per_seq = |i| clips.iter().filter(|c| c.sequence == i).count();
        assert!(
            per_seq(2) > per_seq(0) && per_seq(0) > per_seq(1),
            "picked in proportion to length"
        );
        let reversed = clips.iter().filter(|c| c.reversed).count();
        assert!((20..=70).contains(&reversed), "reverse rate {reversed}/400");
    }

    #[test]
    fn empty_input_is_an_error() {
        assert!(ClipSampler::new(&ClipConfig::small(), &[]).is_err());
        assert!(ClipSampler::new(&ClipConfig::small(), &[3, 0]).is_err());
    }

    #[test]
    fn short_sequences_give_short_clips() {
        let s = sampler(8, &[3]);
        let c = s.clip(0, &AugmentConfig::none());
        let mut frames = c.frames.clone();
        frames.sort_unstable();
        assert_eq!(frames, vec![0, 1, 2]);
    }

    proptest! {
        #[test]
        fn frames_fit_and_step_by_one_or_two(seed in 0u64..1000, t in 1usize..10, lens in proptest::collection::vec(1usize..30, 1..5), k in 0u64..50) {
            let config = ClipConfig { clip_len: t, seed, ..ClipConfig::small() };
            let s = ClipSampler::new(&config, &lens).unwrap();
            let c = s.clip(k, &AugmentConfig::default());
            let len = lens[c.sequence];
            prop_assert_eq!(c.frames.len(), t.min(len));
            let mut f = c.frames.clone();
            if c.reversed { f.reverse(); }
            prop_assert!(f.iter().all(|&i| i < len));
            prop_assert!(f.windows(2).all(|w| w[1] == w[0] + 1 || w[1] == w[0] + 2));
        }
    }
}
