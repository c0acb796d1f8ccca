//! The decoder outputs of one frame, as the Tracklet Management consumes them: D^F (one output
//! per live tracklet, identity carried by position) and D^L (new-object candidates).

use std::fmt;

use omnitrack_data::BBox;

use crate::error::{InferError, Result};

/// Largest coordinate magnitude accepted, in pixels: far beyond any image, small enough that
/// squared noise terms of the motion filter stay finite.
const MAX_COORDINATE: f64 = 1e9;

/// What the decoder gives for one query, as the Tracklet Management reads it: a box in panorama
/// pixels, a confidence and an embedding. An entry of D^F or D^L.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection {
    /// Box in pixels; its left edge may lie anywhere (it is wrapped into `[0, W)` on entry).
    pub bbox: BBox,
    /// Confidence in `[0, 1]` (sigmoid of the class logit).
    pub score: f64,
    /// Instance embedding (the decoder's output content), possibly empty.
    pub embedding: Vec<f32>,
}

impl Detection {
    /// An output from its parts.
    pub fn new(bbox: BBox, score: f64, embedding: Vec<f32>) -> Self {
        Self {
            bbox,
            score,
            embedding,
        }
    }
}

/// The decoder outputs of one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOutputs {
    /// D^F: the FlexiTrack outputs, one per live tracklet, in the order of
    /// [`TrackletManager::live_tracklets`](crate::TrackletManager::live_tracklets).
    pub track_outputs: Vec<Detection>,
    /// D^L: the learnable-instance outputs (new-object candidates).
    pub candidates: Vec<Detection>,
}

/// Which of the two output lists an output belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputSource {
    /// D^F, a FlexiTrack output.
    Track,
    /// D^L, a learnable-instance output.
    Candidate,
}

impl fmt::Display for OutputSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Track => "track (D^F)",
            Self::Candidate => "candidate (D^L)",
        })
    }
}

/// A reference to one output of a [`FrameOutputs`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct OutputRef {
    /// The list.
    pub source: OutputSource,
    /// The position in that list.
    pub index: usize,
}

impl OutputRef {
    /// The `index`-th FlexiTrack output.
    pub const fn track(index: usize) -> Self {
        Self {
            source: OutputSource::Track,
            index,
        }
    }

    /// The `index`-th candidate.
    pub const fn candidate(index: usize) -> Self {
        Self {
            source: OutputSource::Candidate,
            index,
        }
    }
}

impl FrameOutputs {
    /// Outputs from the two lists.
    pub fn new(track_outputs: Vec<Detection>, candidates: Vec<Detection>) -> Self {
        Self {
            track_outputs,
            candidates,
        }
    }

    /// The output `r` refers to, if it exists.
    pub fn get(&self, r: OutputRef) -> Option<&Detection> {
        match r.source {
            OutputSource::Track => self.track_outputs.get(r.index),
            OutputSource::Candidate => self.candidates.get(r.index),
        }
    }

    /// References to every output, D^F first.
    pub(crate) fn refs(&self) -> impl Iterator<Item = OutputRef> + use<> {
        let tracks = (0..self.track_outputs.len()).map(OutputRef::track);
        tracks.chain((0..self.candidates.len()).map(OutputRef::candidate))
    }

    /// The output `r` refers to. Branches only build references from the outputs they were
    /// given, so a reference out of range is a bug of this crate, not bad input.
    pub(crate) fn output(&self, r: OutputRef) -> &Detection {
        match r.source {
            OutputSource::Track => &self.track_outputs[r.index],
            OutputSource::Candidate => &self.candidates[r.index],
        }
    }

    /// Checks the counts and values of the outputs of frame `frame` on a panorama `width` wide.
    pub(crate) fn validate(
        &self,
        frame: u64,
        live_tracklets: usize,
        embedding_dim: usize,
        width: f64,
    ) -> Result<()> {
        if self.track_outputs.len() != live_tracklets {
            return Err(InferError::TrackOutputCount {
                frame,
                expected: live_tracklets,
                got: self.track_outputs.len(),
            });
        }
        for r in self.refs() {
            check_output(self.output(r), embedding_dim, width).map_err(|reason| {
                InferError::InvalidOutput {
                    frame,
                    kind: r.source,
                    index: r.index,
                    reason,
                }
            })?;
        }
        Ok(())
    }

    /// Moves every box so that its left edge lies in `[0, width)`.
    pub(crate) fn wrap_boxes(&mut self, width: f64) {
        for o in self
            .track_outputs
            .iter_mut()
            .chain(self.candidates.iter_mut())
        {
            o.bbox = o.bbox.wrapped(width);
        }
    }
}

fn check_output(
    o: &Detection,
    embedding_dim: usize,
    width: f64,
) -> std::result::Result<(), String> {
    let b = &o.bbox;
    if ![b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite()) {
        return Err(format!("non-finite box {b:?}"));
    }
    if b.w <= 0.0 || b.h <= 0.0 {
        return Err(format!("box of non-positive size {}×{}", b.w, b.h));
    }
    if b.w > width {
        return Err(format!("box {} px wide on a panorama {width} px wide", b.w));
    }
    if [b.x, b.y, b.h].iter().any(|v| v.abs() > MAX_COORDINATE) {
        return Err(format!("box {b:?} beyond ±{MAX_COORDINATE} px"));
    }
    if !(o.score.is_finite() && (0.0..=1.0).contains(&o.score)) {
        return Err(format!("score {} outside [0, 1]", o.score));
    }
    if o.embedding.len() != embedding_dim {
        return Err(format!(
            "embedding of length {}, expected {embedding_dim}",
            o.embedding.len()
        ));
    }
    if o.embedding.iter().any(|v| !v.is_finite()) {
        return Err("non-finite embedding value".to_string());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out(x: f64, score: f64) -> Detection {
        Detection::new(BBox::new(x, 0.0, 10.0, 20.0), score, vec![1.0, 0.0])
    }

    #[test]
    fn validation_names_the_bad_output() {
        let ok = FrameOutputs::new(vec![out(0.0, 0.9)], vec![out(5.0, 0.2)]);
        assert!(ok.validate(3, 1, 2, 100.0).is_ok());
        assert!(matches!(
            ok.validate(3, 2, 2, 100.0),
            Err(InferError::TrackOutputCount {
                frame: 3,
                expected: 2,
                got: 1
            })
        ));
        let bad = FrameOutputs::new(vec![], vec![out(0.0, 0.5), out(f64::NAN, 0.5)]);
        let err = bad.validate(7, 0, 2, 100.0).unwrap_err();
        assert_eq!(err.to_string().split(':').next(), Some("frame 7"));
        assert!(matches!(
            err,
            InferError::InvalidOutput {
                index: 1,
                kind: OutputSource::Candidate,
                ..
            }
        ));
        let score = FrameOutputs::new(vec![out(0.0, 1.5)], vec![]);
        assert!(score.validate(0, 1, 2, 100.0).is_err());
        let dim = FrameOutputs::new(vec![out(0.0, 0.5)], vec![]);
        assert!(dim.validate(0, 1, 3, 100.0).is_err());
        // Wider than the panorama, or absurdly far away.
        assert!(dim.validate(0, 1, 2, 5.0).is_err());
        let far = FrameOutputs::new(vec![out(1e12, 0.5)], vec![]);
        assert!(far.validate(0, 1, 2, 100.0).is_err());
    }

    #[test]
    fn boxes_are_wrapped_and_refs_cover_both_lists() {
        let mut o = FrameOutputs::new(vec![out(-5.0, 0.9)], vec![out(105.0, 0.2)]);
        o.wrap_boxes(100.0);
        assert!((o.track_outputs[0].bbox.x - 95.0).abs() < 1e-12);
        assert!((o.candidates[0].bbox.x - 5.0).abs() < 1e-12);
        let refs: Vec<_> = o.refs().collect();
        assert_eq!(refs, vec![OutputRef::track(0), OutputRef::candidate(0)]);
        assert!(o.get(OutputRef::candidate(1)).is_none());
    }
}
