//! The feedback loop between frames (paper Fig. 3): the decoder embeddings of frame t's
//! tracklets are written to the ExpertTrack Memory, whose read-out becomes the content of
//! frame t+1's FlexiTrack instances. One type serves training and inference.

use burn::prelude::*;

use crate::error::ModelError;
use crate::memory::{ExpertTrackMemory, MemoryBank, TrackletId};

/// The per-sequence state of the feedback loop: the memory banks of the live tracklets.
#[derive(Debug, Clone)]
pub struct TrackFeedback<B: Backend> {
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
    pub fn reset(&mut self) {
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
    pub fn next_contents(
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
