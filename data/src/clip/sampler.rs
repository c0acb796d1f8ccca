//! Which frames make up clip number `k`: a sequence, a start, T frames with random one-frame
//! skips, maybe played backwards, plus the clip's augmentation draw; or, with walks
//! ([`WalkConfig`]), the next T frames of an episode through a sequence.
//!
//! Clip `k` is a pure function of (seed, k), so the stream of clips is the same for any number
//! of worker threads, and resuming at clip `k` continues the stream exactly.

use super::Augmentation;
use super::{AugmentConfig, ClipConfig, WalkConfig};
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
    /// Where the clip lies on its walk; `None` for a clip drawn on its own.
    pub walk: Option<WalkPlace>,
}

/// A clip's place on a walk ([`WalkConfig`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WalkPlace {
    /// The walk, `k % walks`.
    pub walk: usize,
    /// The episode of the walk.
    pub episode: u64,
    /// The clip's place in its episode, from 0.
    pub part: usize,
}

impl WalkPlace {
    /// Whether this clip comes right after `previous` on the same walk, its frames continuing
    /// without a gap.
    pub fn follows(&self, previous: &WalkPlace) -> bool {
        self.walk == previous.walk
            && self.episode == previous.episode
            && self.part == previous.part + 1
    }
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
    walks: Option<WalkConfig>,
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
            walks: config.walks.filter(|w| w.walks > 0 && w.clips > 0),
        })
    }

    /// Clip number `index` of the stream, with augmentation drawn from `augment`.
    pub(crate) fn clip(&self, index: u64, augment: &AugmentConfig) -> ClipSpec {
        match self.walks {
            Some(walks) => self.walk_clip(index, walks, augment),
            None => self.free_clip(index, augment),
        }
    }

    /// A sequence picked in proportion to its length, and its length.
    fn pick_sequence(&self, rng: &mut Rng) -> (usize, usize) {
        let total = self.cumulative.last().copied().unwrap_or(0);
        let pick = rng.below(total);
        let sequence = self.cumulative.partition_point(|&c| c <= pick);
        let before = if sequence == 0 {
            0
        } else {
            self.cumulative[sequence - 1]
        };
        (sequence, self.cumulative[sequence] - before)
    }

    /// Part `index / walks` of walk `index % walks`: every draw of the episode comes from the
    /// episode's own generator, so each of its clips agrees on the sequence, start, direction
    /// and augmentation.
    fn walk_clip(&self, index: u64, walks: WalkConfig, augment: &AugmentConfig) -> ClipSpec {
        let walk = (index % walks.walks as u64) as usize;
        let position = index / walks.walks as u64;
        let episode = position / walks.clips as u64;
        let mut rng = Rng::new(self.seed)
            .fork(walk as u64)
            .fork(episode.wrapping_add(1 << 32));
        let (sequence, len) = self.pick_sequence(&mut rng);
        let t = self.clip_len.min(len);
        // A sequence too short for a whole episode plays as many clips as it holds, then the
        // episode starts over (the part after a restart does not follow the one before).
        let fits = (len / t).clamp(1, walks.clips);
        let part_in_episode = (position % walks.clips as u64) as usize;
        let start = rng.below(len - fits * t + 1);
        let reversed = rng.chance(self.reverse_prob);
        let augmentation = Augmentation::sample(&mut rng, augment);
        let first = start + (part_in_episode % fits) * t;
        let frames: Vec<usize> = (first..first + t)
            .map(|f| if reversed { len - 1 - f } else { f })
            .collect();
        ClipSpec {
            index,
            sequence,
            frames,
            reversed,
            augmentation,
            walk: Some(WalkPlace {
                walk,
                // A restart of a short sequence's episode counts as a new episode.
                episode: episode * walks.clips as u64 + (part_in_episode / fits) as u64,
                part: part_in_episode % fits,
            }),
        }
    }

    fn free_clip(&self, index: u64, augment: &AugmentConfig) -> ClipSpec {
        let mut rng = Rng::new(self.seed).fork(index);
        let (sequence, len) = self.pick_sequence(&mut rng);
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
            walk: None,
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

    fn walking(clip_len: usize, lengths: &[usize], walks: usize, clips: usize) -> ClipSampler {
        let config = ClipConfig {
            clip_len,
            walks: Some(WalkConfig { walks, clips }),
            ..ClipConfig::small()
        };
        ClipSampler::new(&config, lengths).unwrap()
    }

    #[test]
    fn a_walk_continues_its_clips_without_gaps_through_one_sequence() {
        let s = walking(3, &[60, 90], 2, 4);
        let aug = AugmentConfig::default();
        let clips: Vec<ClipSpec> = (0..64).map(|k| s.clip(k, &aug)).collect();
        let mut continued = 0;
        for (k, c) in clips.iter().enumerate().skip(2) {
            let before = &clips[k - 2];
            let (place, previous) = (c.walk.unwrap(), before.walk.unwrap());
            assert_eq!(place.walk, k % 2);
            if place.follows(&previous) {
                continued += 1;
                assert_eq!(c.sequence, before.sequence);
                assert_eq!(c.augmentation, before.augmentation);
                assert_eq!(c.reversed, before.reversed);
                let step: isize = if c.reversed { -1 } else { 1 };
                let all: Vec<usize> = before.frames.iter().chain(&c.frames).copied().collect();
                assert!(
                    all.windows(2)
                        .all(|w| w[1] as isize - w[0] as isize == step),
                    "{all:?}"
                );
            } else {
                assert_eq!(place.part, 0, "a new episode starts at part 0");
            }
        }
        // Positions 1..=31 of each walk continue the one before, except the 7 that start an
        // episode (4, 8, …, 28).
        assert_eq!(continued, 2 * (31 - 7));
        assert_eq!(s.clip(5, &aug), s.clip(5, &aug));
    }

    #[test]
    fn a_sequence_shorter_than_an_episode_restarts_it() {
        let s = walking(2, &[5], 1, 8);
        let clips: Vec<ClipSpec> = (0..8).map(|k| s.clip(k, &AugmentConfig::none())).collect();
        for c in &clips {
            assert!(c.frames.iter().all(|&f| f < 5));
            assert_eq!(c.frames.len(), 2);
        }
        let parts: Vec<usize> = clips.iter().map(|c| c.walk.unwrap().part).collect();
        assert_eq!(parts, [0, 1, 0, 1, 0, 1, 0, 1]);
        assert!(!clips[2].walk.unwrap().follows(&clips[1].walk.unwrap()));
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
