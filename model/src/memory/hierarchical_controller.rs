//! The Hierarchical Memory Controller (paper Sec. 3.4, Fig. 5): which slots of a tracklet's
//! bank a new embedding goes to.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::bank::{MemoryBank, MemoryError, SlotEntry, TrackletId};

/// The Hierarchical Memory Controller: decides which slots a new embedding goes to.
///
/// Every observation enters the Dynamic Interaction Memory (an empty slot, else the oldest one:
/// FIFO, so it holds the `n_m/2` most recent frames). An observation whose confidence reaches
/// `stable_min_confidence` also enters the Stable Identity Memory: an empty slot, else the
/// lowest-confidence keyframe if the new one is strictly more confident (the oldest among equals),
/// so the stable half keeps the `n_m/2` most confident keyframes seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HierarchicalMemoryController {
    /// Minimum confidence for a keyframe of the Stable Identity Memory.
    pub stable_min_confidence: f32,
}

/// The slots one observation is written to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// Slot in the Stable Identity Memory, if the observation qualifies.
    pub stable: Option<usize>,
    /// Slot in the Dynamic Interaction Memory.
    pub dynamic: usize,
}

impl HierarchicalMemoryController {
    /// Where `entry` goes in a bank whose slots are `slots` (`n_m` of them).
    pub fn place(&self, slots: &[Option<SlotEntry>], entry: SlotEntry) -> Placement {
        let half = slots.len() / 2;
        let dynamic = half + lowest(&slots[half..], |e| (0.0, e.frame));
        let stable = (entry.confidence >= self.stable_min_confidence)
            .then(|| lowest(&slots[..half], |e| (e.confidence, e.frame)))
            .filter(|&s| slots[s].is_none_or(|old| entry.confidence > old.confidence));
        Placement { stable, dynamic }
    }

    /// Writes one embedding per listed tracklet into `bank`.
    ///
    /// # Shapes
    /// - `embeddings`: `[ids.len(), d]`, row `k` for tracklet `ids[k]`; `confidences`: `ids.len()`
    ///
    /// Gradients flow from the stored slots back into `embeddings` until the bank is detached.
    pub fn write<B: Backend>(
        &self,
        bank: &mut MemoryBank<B>,
        ids: &[TrackletId],
        embeddings: Tensor<B, 2>,
        confidences: &[f32],
        frame: u64,
    ) -> Result<(), MemoryError> {
        bank.write_placed(ids, embeddings, confidences, frame, |slots, entry| {
            self.place(slots, entry)
        })
    }
}

/// Index of the empty slot, else of the slot with the smallest key.
fn lowest<K: PartialOrd>(slots: &[Option<SlotEntry>], key: impl Fn(&SlotEntry) -> K) -> usize {
    if let Some(empty) = slots.iter().position(Option::is_none) {
        return empty;
    }
    let mut best = 0;
    for (s, e) in slots.iter().enumerate().skip(1) {
        if let (Some(e), Some(b)) = (e, &slots[best])
            && key(e) < key(b)
        {
            best = s;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::bank::tests::{D, Nd, code, controller, stored_codes, write_frame};

    /// Deterministic pseudo-random confidences in [0, 1).
    fn confidence(id: TrackletId, frame: u64) -> f32 {
        let x = (id * 7919 + frame * 104_729) % 1000;
        x as f32 / 1000.0
    }

    #[test]
    fn bank_bounds_and_policies() {
        let n_m = 6;
        let mut bank = MemoryBank::<Nd>::new(n_m, D, &Default::default()).unwrap();
        let ids = [3, 8, 42];
        bank.add(&ids).unwrap();
        for frame in 0..40u64 {
            // Tracklet 42 is unseen on every third frame.
            let seen: Vec<TrackletId> = ids
                .iter()
                .copied()
                .filter(|&id| id != 42 || frame % 3 != 0)
                .collect();
            let conf: Vec<f32> = seen.iter().map(|&id| confidence(id, frame)).collect();
            write_frame(&mut bank, &seen, &conf, frame);
            assert_eq!(bank.embeddings().unwrap().dims(), [3, n_m, D]);
            for &id in &ids {
                let frames: Vec<u64> = (0..=frame).filter(|&f| id != 42 || f % 3 != 0).collect();
                check_policies(&bank, id, &frames, n_m / 2);
            }
        }
    }

    /// The stable half holds the most confident qualifying keyframes, the dynamic half the most
    /// recent frames, each slot with the embedding written at its frame.
    fn check_policies(bank: &MemoryBank<Nd>, id: TrackletId, frames: &[u64], half: usize) {
        let slots = bank.slots(id).unwrap();
        assert_eq!(slots.len(), 2 * half);
        let codes = stored_codes(bank, id);
        for (entry, code_) in slots.iter().zip(&codes) {
            if let Some(e) = entry {
                assert_eq!(*code_, Some(code(id, e.frame)));
            }
        }
        let mut recent: Vec<u64> = frames.iter().rev().take(half).copied().collect();
        recent.sort();
        let mut dynamic: Vec<u64> = slots[half..].iter().flatten().map(|e| e.frame).collect();
        dynamic.sort();
        assert_eq!(dynamic, recent);

        let mut qualifying: Vec<f32> = frames
            .iter()
            .map(|&f| confidence(id, f))
            .filter(|&c| c >= controller().stable_min_confidence)
            .collect();
        qualifying.sort_by(|a, b| b.total_cmp(a));
        qualifying.truncate(half);
        let mut stable: Vec<f32> = slots[..half]
            .iter()
            .flatten()
            .map(|e| e.confidence)
            .collect();
        stable.sort_by(|a, b| b.total_cmp(a));
        assert_eq!(stable, qualifying);
    }

    #[test]
    fn low_confidence_never_enters_the_stable_half() {
        let mut bank = MemoryBank::<Nd>::new(4, D, &Default::default()).unwrap();
        bank.add(&[1]).unwrap();
        for frame in 0..5 {
            write_frame(&mut bank, &[1], &[0.1], frame);
        }
        let slots = bank.slots(1).unwrap();
        assert!(slots[..2].iter().all(Option::is_none));
        assert_eq!(stored_codes(&bank, 1)[..2], [None, None]);
    }
}
