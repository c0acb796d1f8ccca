//! Data-set readers: a sequence folder (MOTChallenge layout, as QuadTrack and BipTrack are read,
//! or JRDB 2D stitched) into the in-memory [`Sequence`], and a
//! data-set root with several sequences and a train/validation split.
//!
//! Bad input is an error naming the file (and line). With
//! [`ReadOptions::skip_bad_frames`] a bad frame, image or ground-truth line is left out instead
//! and counted in [`Warnings`], which the caller reports — nothing is dropped silently.

pub mod jrdb;
pub mod mot;
pub mod split;

use std::fmt;
use std::str::FromStr;

use crate::error::{DataError, Result};
use crate::sequence::Sequence;

/// How many skipped-item messages [`Warnings`] keeps (the count is always exact).
const KEPT_MESSAGES: usize = 8;

/// The on-disk format of a data set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// MOTChallenge sequence folders (`img1/`, `gt/gt.txt`, `seqinfo.ini`): MOT17/20,
    /// DanceTrack, QuadTrack, BipTrack, and the synthetic data set.
    Mot,
    /// JRDB 2D stitched panoramas (`images/image_stitched/`, `labels/labels_2d_stitched/`).
    Jrdb,
}

impl FromStr for Format {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "mot" => Ok(Self::Mot),
            "jrdb" => Ok(Self::Jrdb),
            _ => Err(format!(
                "unknown data-set format `{s}` (expected mot or jrdb)"
            )),
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Mot => "mot",
            Self::Jrdb => "jrdb",
        })
    }
}

/// Options shared by the readers.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOptions {
    /// Leave out bad frames, images and ground-truth lines (counted in [`Warnings`]) instead of
    /// failing.
    pub skip_bad_frames: bool,
    /// Fail when a sequence has no ground truth (off for test data without labels).
    pub require_labels: bool,
    /// MOTChallenge: keep boxes whose flag (column 7) is 0, which evaluation ignores.
    pub keep_ignored: bool,
    /// MOTChallenge: keep only boxes of these classes (column 8; MOT17/20 pedestrians are 1,
    /// files without a class column read as −1). `None` keeps every class.
    pub classes: Option<Vec<i32>>,
    /// JRDB: keep only `Fully_visible` and `Mostly_visible` boxes, as the reference training
    /// data does.
    pub visible_only: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            skip_bad_frames: false,
            require_labels: true,
            keep_ignored: false,
            classes: None,
            visible_only: true,
        }
    }
}

/// What a reader left out under [`ReadOptions::skip_bad_frames`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Warnings {
    /// Number of items left out.
    pub skipped: usize,
    /// The first few reasons, each naming the file (and line).
    pub messages: Vec<String>,
}

impl Warnings {
    /// Records one left-out item.
    pub fn note(&mut self, err: &DataError) {
        self.note_run(err, 1);
    }

    /// Records `count` left-out items of one kind (a run of missing images), `err` describing
    /// them all.
    pub(crate) fn note_run(&mut self, err: &DataError, count: u64) {
        self.skipped += usize::try_from(count).unwrap_or(usize::MAX);
        if self.messages.len() < KEPT_MESSAGES {
            self.messages.push(err.to_string());
        }
    }

    /// Adds another reader's warnings.
    pub fn merge(&mut self, other: Warnings) {
        self.skipped += other.skipped;
        let room = KEPT_MESSAGES.saturating_sub(self.messages.len());
        self.messages.extend(other.messages.into_iter().take(room));
    }

    /// `true` when nothing was left out.
    pub fn is_empty(&self) -> bool {
        self.skipped == 0
    }
}

impl fmt::Display for Warnings {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "left out {} bad item(s)", self.skipped)?;
        if let Some(first) = self.messages.first() {
            write!(f, "; first: {first}")?;
        }
        Ok(())
    }
}

/// A sequence and what was left out reading it.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The sequence.
    pub sequence: Sequence,
    /// Items left out under [`ReadOptions::skip_bad_frames`].
    pub warnings: Warnings,
}

/// Either fails on a bad item or, when skipping, counts it.
pub(crate) struct Guard<'a> {
    skip: bool,
    warnings: &'a mut Warnings,
}

impl<'a> Guard<'a> {
    pub(crate) fn new(options: &ReadOptions, warnings: &'a mut Warnings) -> Self {
        Self {
            skip: options.skip_bad_frames,
            warnings,
        }
    }

    /// `Err(err)` when not skipping; otherwise counts `err` and returns `Ok`.
    pub(crate) fn bad(&mut self, err: DataError) -> Result<()> {
        self.bad_run(err, 1)
    }

    /// As [`Guard::bad`] for `count` bad items that `err` describes together.
    pub(crate) fn bad_run(&mut self, err: DataError, count: u64) -> Result<()> {
        if self.skip {
            self.warnings.note_run(&err, count);
            Ok(())
        } else {
            Err(err)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_parses_and_prints() {
        assert_eq!("MOT".parse::<Format>().unwrap(), Format::Mot);
        assert_eq!("jrdb".parse::<Format>().unwrap().to_string(), "jrdb");
        assert!("kitti".parse::<Format>().unwrap_err().contains("kitti"));
    }

    #[test]
    fn guard_fails_or_counts() {
        let mut w = Warnings::default();
        let strict = ReadOptions::default();
        assert!(
            Guard::new(&strict, &mut w)
                .bad(DataError::invalid("f", "bad"))
                .is_err()
        );
        assert!(w.is_empty());
        let lenient = ReadOptions {
            skip_bad_frames: true,
            ..strict
        };
        let mut g = Guard::new(&lenient, &mut w);
        for _ in 0..20 {
            g.bad(DataError::parse("gt.txt", 3, "oops")).unwrap();
        }
        assert_eq!(w.skipped, 20);
        assert_eq!(w.messages.len(), KEPT_MESSAGES);
        assert!(
            w.to_string().contains("left out 20") && w.to_string().contains("gt.txt:3"),
            "{w}"
        );
    }
}
