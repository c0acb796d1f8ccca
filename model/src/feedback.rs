//! The feedback loop between frames (paper Fig. 2 and 3): the decoder embeddings of frame t's
//! tracklets are written to the ExpertTrack Memory, whose read-out becomes the content of
//! frame t+1's FlexiTrack instances, anchored at the tracklets' boxes.
//!
//! [`FeedbackLoop`] owns the loop's state across the frames of a training clip or an inference
//! sequence: [`FeedbackLoop::start`] at its first frame, [`FeedbackLoop::track_queries`] for each
//! frame's FlexiTrack instances from what the frame before carried ([`Carried`]), and
//! [`FeedbackLoop::next_frame`] after each frame, seen or not. Training (`train/src/step.rs`)
//! carries the matched outputs of the clip's frames, inference (`infer/src/network.rs`) the live
//! tracklets of the Tracklet Management. [`TrackFeedback`] is its memory part.

use burn::prelude::*;

use crate::error::ModelError;
use crate::instances::TrackQueries;
use crate::memory::{ExpertTrackMemory, MemoryBank, TrackletId};
use crate::omnitrack::OmniTrack;

/// What frame t carries to frame t+1: one row per tracklet.
#[derive(Debug, Clone)]
pub struct Carried<B: Backend> {
    /// The tracklets, in row order, and what the memory stores of them.
    pub entries: Vec<FeedbackEntry>,
    /// Their decoder embeddings.
    pub embeddings: Tensor<B, 2>,
    /// Their boxes, the anchors of the next frame's FlexiTrack instances.
    pub anchors: Tensor<B, 2>,
}

/// The state of the feedback loop across the frames of one clip or sequence: the memory banks
/// of the tracklets and the frame number the memory dates its entries by.
#[derive(Debug, Clone)]
pub struct FeedbackLoop<B: Backend> {
    feedback: TrackFeedback<B>,
    frame: u64,
}

impl<B: Backend> Default for FeedbackLoop<B> {
    fn default() -> Self {
        Self {
            feedback: TrackFeedback::default(),
            frame: 0,
        }
    }
}

impl<B: Backend> FeedbackLoop<B> {
    /// Starts a clip or sequence: no tracklet is remembered, the next frame is frame 0. Nothing
    /// crosses from one clip or sequence to the next.
    pub fn start(&mut self) {
        self.feedback.reset();
        self.frame = 0;
    }

    /// The FlexiTrack instances of the current frame from what the frame before carried:
    /// contents through the ExpertTrack Memory (`TrackFeedback::next_contents`), anchors at
    /// the carried boxes. `None` when nothing is carried or the network has no FlexiTrack
    /// instances (the ablation); the memory then keeps its banks until a frame carries again.
    ///
    /// The anchors are detached (a box prior; on a backend without autodiff this changes
    /// nothing); the contents keep the embeddings' graph, so in training a frame's loss reaches
    /// the memory and the earlier frames of the clip.
    ///
    /// # Shapes
    /// - `carried.embeddings`: `[N, d]`; `carried.anchors`: `[N, 4]` normalised cxcywh, with
    ///   `N = carried.entries.len()`
    pub fn track_queries(
        &mut self,
        model: &OmniTrack<B>,
        carried: Option<Carried<B>>,
        noise: Option<u64>,
    ) -> Result<Option<TrackQueries<B>>, ModelError> {
        let Some(carried) = carried.filter(|c| model.uses_flexitrack() && !c.entries.is_empty())
        else {
            return Ok(None);
        };
        let content = self.feedback.next_contents(
            model.memory.as_ref(),
            &carried.entries,
            carried.embeddings,
            self.frame,
        )?;
        Ok(Some(model.track_queries(
            content,
            carried.anchors.detach(),
            noise,
        )))
    }

    /// Moves on to the next frame, also past one the network did not see (the memory dates
    /// what it stores by frame).
    pub fn next_frame(&mut self) {
        self.frame += 1;
    }
}

/// The per-sequence state of the feedback loop: the memory banks of the live tracklets.
#[derive(Debug, Clone)]
pub(crate) struct TrackFeedback<B: Backend> {
    bank: Option<MemoryBank<B>>,
}

impl<B: Backend> Default for TrackFeedback<B> {
    fn default() -> Self {
        Self { bank: None }
    }
}

/// What one tracklet brings to the next frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedbackEntry {
    /// Tracklet identity.
    pub id: TrackletId,
    /// Whether the embedding is a new observation to store (false for a lost tracklet whose
    /// embedding is the stored one).
    pub observed: bool,
    /// Confidence of the observation (the Stable Identity Memory keeps the most confident).
    pub confidence: f32,
}

impl<B: Backend> TrackFeedback<B> {
    /// Forgets every tracklet (a new sequence or clip).
    pub(crate) fn reset(&mut self) {
        self.bank = None;
    }

    /// The next FlexiTrack contents of `entries`: their banks are kept in step with the list
    /// (tracklets not listed are dropped, new ones added), observed embeddings are written at
    /// `frame`, and the memory is read with the embeddings as queries. Without a memory the
    /// contents are the embeddings themselves (the ablation).
    ///
    /// Stored embeddings are detached (the bank holds history, not a graph); the read-out
    /// keeps the graph of `embeddings`, so in training the next frame's loss reaches the memory
    /// and the frame that produced them.
    ///
    /// # Shapes
    /// - `embeddings`: `[N, d]` with `N = entries.len()` → `[N, d]`
    pub(crate) fn next_contents(
        &mut self,
        memory: Option<&ExpertTrackMemory<B>>,
        entries: &[FeedbackEntry],
        embeddings: Tensor<B, 2>,
        frame: u64,
    ) -> Result<Tensor<B, 2>, ModelError> {
        let Some(memory) = memory else {
            return Ok(embeddings);
        };
        let ids: Vec<TrackletId> = entries.iter().map(|e| e.id).collect();
        let bank = self.synced_bank(memory, &ids, &embeddings.device())?;
        let observed: Vec<usize> = (0..entries.len())
            .filter(|&i| entries[i].observed)
            .collect();
        if !observed.is_empty() {
            let rows = Tensor::from_data(
                TensorData::new(
                    observed.iter().map(|&i| i as i64).collect(),
                    [observed.len()],
                ),
                &embeddings.device(),
            );
            let written: Vec<TrackletId> = observed.iter().map(|&i| ids[i]).collect();
            let confidences: Vec<f32> = observed.iter().map(|&i| entries[i].confidence).collect();
            let stored = embeddings.clone().detach().select(0, rows);
            memory.write(bank, &written, stored, &confidences, frame)?;
        }
        if ids.is_empty() {
            return Ok(embeddings);
        }
        Ok(memory.forward(bank, &ids, embeddings)?.content)
    }

    fn synced_bank(
        &mut self,
        memory: &ExpertTrackMemory<B>,
        ids: &[TrackletId],
        device: &B::Device,
    ) -> Result<&mut MemoryBank<B>, ModelError> {
        let bank = match &mut self.bank {
            Some(bank) => bank,
            empty => empty.insert(memory.new_bank(device)?),
        };
        let gone: Vec<TrackletId> = bank
            .ids()
            .iter()
            .copied()
            .filter(|id| !ids.contains(id))
            .collect();
        bank.remove(&gone)?;
        let new: Vec<TrackletId> = ids
            .iter()
            .copied()
            .filter(|&id| !bank.contains(id))
            .collect();
        bank.add(&new)?;
        Ok(bank)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::ExpertTrackMemoryConfig;
    use burn::backend::NdArray;

    fn entry(id: u64) -> FeedbackEntry {
        FeedbackEntry {
            id,
            observed: true,
            confidence: 0.9,
        }
    }

    #[test]
    fn banks_follow_the_live_tracklets() {
        let device = Default::default();
        let memory = ExpertTrackMemoryConfig::new(8)
            .init::<NdArray>(&device)
            .unwrap();
        let mut feedback = TrackFeedback::default();
        let e = Tensor::<NdArray, 2>::ones([2, 8], &device);
        let out = feedback
            .next_contents(Some(&memory), &[entry(1), entry(2)], e.clone(), 0)
            .unwrap();
        assert_eq!(out.dims(), [2, 8]);
        feedback
            .next_contents(Some(&memory), &[entry(2), entry(3)], e, 1)
            .unwrap();
        let bank = feedback.bank.as_ref().unwrap();
        assert_eq!(bank.ids(), &[2, 3]);
        // An observation goes to both halves while the stable half has room, so tracklet 2
        // (seen twice) holds 4 entries and tracklet 3 (seen once) 2.
        assert_eq!(bank.slots(2).unwrap().iter().flatten().count(), 4);
        assert_eq!(bank.slots(3).unwrap().iter().flatten().count(), 2);
    }

    #[test]
    fn without_memory_contents_are_the_embeddings() {
        let device = Default::default();
        let mut feedback = TrackFeedback::<NdArray>::default();
        let e = Tensor::<NdArray, 2>::random([3, 4], burn::tensor::Distribution::Default, &device);
        let out = feedback
            .next_contents(None, &[entry(1), entry(2), entry(3)], e.clone(), 0)
            .unwrap();
        out.into_data().assert_eq(&e.into_data(), true);
    }
}
