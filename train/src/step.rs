//! One training clip through the network (docs/architecture.md, "One frame"): frames in order,
//! frame t's matched outputs becoming frame t+1's FlexiTrack instances through the ExpertTrack
//! Memory.
//!
//! The loop across frames is [`FeedbackLoop`]'s, as in inference. Where the graph is cut:
//! anchors carried to the next frame are detached (a box prior, as in the reference); the
//! embeddings are not, so a frame's loss reaches the memory and the earlier frames of the clip
//! through the FlexiTrack contents; the memory bank stores detached copies. Only the banks
//! cross a clip boundary, when the clip continues the one before on a walk
//! (`omnitrack_data::clip::WalkConfig`): truncated back-propagation with a long-term memory, so
//! that the banks hold up to n_m real past observations when they are read, as at inference.

use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::{Clip, ClipFrame};
use omnitrack_data::rng::Rng;
use omnitrack_model::TrackQueries;
use omnitrack_model::host;
use omnitrack_model::ops::TrackerBackend;
use omnitrack_model::{Carried, FeedbackEntry, FeedbackLoop};
use omnitrack_model::{FrameInput, OmniTrack};

use crate::criterion::{CriterionConfig, FrameLoss, last_scores};
use crate::loss::LossValues;
use crate::targets::{FrameTargets, TrackKey};
use crate::{Result, TrainError};

/// Loss values of one clip, averaged over its frames, for the log.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClipStats {
    /// Total weighted loss.
    pub loss: f64,
    /// Learnable + FlexiTrack class term.
    pub class: f64,
    /// Learnable + FlexiTrack L1 term.
    pub bbox: f64,
    /// Learnable + FlexiTrack GIoU term.
    pub giou: f64,
    /// Denoising terms, summed.
    pub denoising: f64,
    /// Encoder proposal terms, summed.
    pub proposals: f64,
    /// FlexiTrack instances per frame.
    pub tracks: f64,
    /// Objects per frame.
    pub objects: f64,
}

/// The objects carried from one frame to the next: their identities and what the feedback
/// loop carries of them.
struct Carry<B: Backend> {
    keys: Vec<TrackKey>,
    carried: Carried<B>,
}

/// The mean loss over the frames of `clip` (with the graph for backward), its statistics, and
/// the feedback loop's state after it. `seed` fixes the clip's training noise (each frame draws
/// from its own sub-streams). `memory` is the state the clip before left, when this clip
/// continues it on a walk: the tracklets' memory banks then hold their earlier observations
/// (detached, as the bank stores them); `None` starts with empty banks.
pub fn clip_loss<B: AutodiffBackend + TrackerBackend>(
    model: &OmniTrack<B>,
    criterion: &CriterionConfig,
    clip: &Clip,
    device: &B::Device,
    seed: u64,
    memory: Option<FeedbackLoop<B>>,
) -> Result<(Tensor<B, 1>, ClipStats, FeedbackLoop<B>)> {
    let mut feedback = memory.unwrap_or_else(|| {
        let mut fresh = FeedbackLoop::<B>::default();
        fresh.start();
        fresh
    });
    let mut carry: Option<Carry<B>> = None;
    let mut total = Tensor::<B, 1>::zeros([1], device);
    let mut stats = ClipStats::default();
    for (t, frame) in clip.frames.iter().enumerate() {
        let targets = FrameTargets::from_frame(frame);
        // Two noise streams per frame: the FlexiTrack instances' and the denoising queries'.
        let noise = Rng::new(seed).fork(t as u64);
        let flexi_seed = noise.fork(0).next_u64();
        let dn_seed = noise.fork(1).next_u64();
        let (tracks, keys) = track_queries(model, &mut feedback, carry.take(), flexi_seed)?;
        let image = image_tensor::<B>(frame, clip.height, clip.width, device)?;
        let denoising =
            model.denoising_queries(boxes_tensor(&targets, device), &targets.labels, dn_seed);
        let output = model
            .forward(FrameInput {
                image,
                tracks,
                denoising,
            })
            .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
        let loss = criterion.frame_loss(&output, &targets, &keys)?;
        accumulate(&mut stats, &loss, keys.len(), targets.len());
        carry = next_carry(&output, &loss);
        total = total + loss.total;
        feedback.next_frame();
    }
    let frames = clip.frames.len().max(1) as f64;
    stats.scale(1.0 / frames);
    Ok((total / frames, stats, feedback))
}

/// The frame's FlexiTrack instances from the objects the frame before carried, and their
/// identities (none without instances).
fn track_queries<B: AutodiffBackend + TrackerBackend>(
    model: &OmniTrack<B>,
    feedback: &mut FeedbackLoop<B>,
    carry: Option<Carry<B>>,
    noise: u64,
) -> Result<(Option<TrackQueries<B>>, Vec<TrackKey>)> {
    let (keys, carried) = carry.map_or((vec![], None), |c| (c.keys, Some(c.carried)));
    let queries = feedback
        .track_queries(model, carried, Some(noise))
        .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    match queries {
        Some(queries) => Ok((Some(queries), keys)),
        None => Ok((None, vec![])),
    }
}

/// A memory-bank id for an identity key (clones get the high bit).
fn key_id(key: TrackKey) -> u64 {
    (key.id & !(1 << 63)) | (u64::from(key.clone) << 63)
}

fn next_carry<B: AutodiffBackend>(
    output: &omnitrack_model::FrameOutput<B>,
    loss: &FrameLoss<B>,
) -> Option<Carry<B>> {
    if loss.carried.is_empty() {
        return None;
    }
    let device = output.hidden.device();
    let queries: Vec<i64> = loss.carried.iter().map(|c| c.query as i64).collect();
    let index =
        Tensor::<B, 1, Int>::from_data(TensorData::new(queries, [loss.carried.len()]), &device);
    let hidden: Tensor<B, 2> = output.hidden.clone().squeeze_dim(0);
    let boxes: Tensor<B, 2> = output.last().boxes.clone().squeeze_dim(0);
    let scores = last_scores(output).detach().select(0, index.clone());
    let keys: Vec<TrackKey> = loss.carried.iter().map(|c| c.key).collect();
    // A diverged network gives NaN scores; its loss is NaN too and the step is skipped, so the
    // memory only needs a valid number here.
    let confidences = host::values(scores)
        .into_iter()
        .map(|c: f32| if c.is_finite() { c } else { 0.0 });
    let entries = keys
        .iter()
        .zip(confidences)
        .map(|(k, confidence)| FeedbackEntry {
            id: key_id(*k),
            observed: true,
            confidence,
        })
        .collect();
    Some(Carry {
        keys,
        carried: Carried {
            entries,
            embeddings: hidden.select(0, index.clone()),
            anchors: boxes.select(0, index),
        },
    })
}

/// `[1, 3, H, W]` from a prepared frame.
pub fn image_tensor<B: Backend>(
    frame: &ClipFrame,
    height: usize,
    width: usize,
    device: &B::Device,
) -> Result<Tensor<B, 4>> {
    host::image_tensor(frame.image.clone(), [height, width], device)
        .map_err(|e| TrainError::InvalidInput(format!("frame {}: {e}", frame.number)))
}

fn boxes_tensor<B: Backend>(targets: &FrameTargets, device: &B::Device) -> Tensor<B, 2> {
    let flat: Vec<f32> = targets.boxes.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [targets.len(), 4]), device)
}

fn accumulate<B: Backend>(
    stats: &mut ClipStats,
    loss: &FrameLoss<B>,
    tracks: usize,
    objects: usize,
) {
    let sum = |v: &LossValues| v.class + v.bbox + v.giou;
    stats.loss += loss.total.clone().into_scalar().elem::<f64>();
    stats.class += loss.matched.class;
    stats.bbox += loss.matched.bbox;
    stats.giou += loss.matched.giou;
    stats.denoising += sum(&loss.denoising);
    stats.proposals += sum(&loss.proposals);
    stats.tracks += tracks as f64;
    stats.objects += objects as f64;
}

impl ClipStats {
    fn fields(&mut self) -> [&mut f64; 8] {
        [
            &mut self.loss,
            &mut self.class,
            &mut self.bbox,
            &mut self.giou,
            &mut self.denoising,
            &mut self.proposals,
            &mut self.tracks,
            &mut self.objects,
        ]
    }

    /// Adds `other`, field by field.
    pub fn add(&mut self, other: &ClipStats) {
        let mut other = *other;
        for (v, o) in self.fields().into_iter().zip(other.fields()) {
            *v += *o;
        }
    }

    /// Multiplies every field by `f`.
    pub fn scale(&mut self, f: f64) {
        for v in self.fields() {
            *v *= f;
        }
    }
}
