//! The per-tracklet memory banks; the Hierarchical Memory Controller that fills them is in
//! [`super::hierarchical_controller`].

use std::collections::HashMap;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::hierarchical_controller::Placement;

/// Identity of a tracklet, as the tracklet manager numbers them.
pub(crate) type TrackletId = u64;

/// Errors of the ExpertTrack Memory.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MemoryError {
    /// A configuration value is out of range.
    #[error("invalid ExpertTrack Memory configuration: {0}")]
    InvalidConfig(String),
    /// A tracklet is added twice (or twice in one call).
    #[error("tracklet {0} is already in the memory")]
    DuplicateTracklet(TrackletId),
    /// A tracklet id is not in the memory.
    #[error("tracklet {0} is not in the memory")]
    UnknownTracklet(TrackletId),
    /// A tensor or slice argument has the wrong size.
    #[error("{what}: expected {expected:?}, got {found:?}")]
    ShapeMismatch {
        /// Which argument.
        what: &'static str,
        /// The expected dimensions.
        expected: Vec<usize>,
        /// The given dimensions.
        found: Vec<usize>,
    },
    /// A read names no tracklet (Burn tensors cannot be empty).
    #[error("no tracklet to read")]
    NoTracklets,
    /// A confidence is NaN or infinite.
    #[error("confidence of tracklet {id} is not finite ({value})")]
    BadConfidence {
        /// The tracklet.
        id: TrackletId,
        /// The value given.
        value: f32,
    },
}

/// What an occupied bank slot holds besides its embedding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotEntry {
    /// Frame index at which the embedding was written.
    pub frame: u64,
    /// Detection confidence of the tracklet at that frame.
    pub confidence: f32,
}

/// The memory banks of all live tracklets (paper Eq. 11: `M_i = {f_i^(t_1), …, f_i^(t_n_m)}`).
///
/// Row `r` belongs to tracklet `ids()[r]`; slots `0 .. n_m/2` are its Stable Identity Memory and
/// slots `n_m/2 .. n_m` its Dynamic Interaction Memory. The embeddings live in one tensor
/// `[n_tracklets, n_m, d]` (zeros in empty slots) so that every read is batched; the slot
/// bookkeeping (frame, confidence) stays on the host. The bank is plain state: carry it from
/// frame to frame, and call [`MemoryBank::detach`] where gradients must stop.
#[derive(Debug, Clone)]
pub struct MemoryBank<B: Backend> {
    n_m: usize,
    dim: usize,
    device: B::Device,
    ids: Vec<TrackletId>,
    rows: HashMap<TrackletId, usize>,
    slots: Vec<Vec<Option<SlotEntry>>>,
    /// `[n_tracklets, n_m, d]`; `None` while there is no tracklet (Burn tensors cannot be empty).
    embeddings: Option<Tensor<B, 3>>,
}

impl<B: Backend> MemoryBank<B> {
    /// An empty bank of `n_m` slots (even, ≥ 2) of dimension `dim` per tracklet.
    pub fn new(n_m: usize, dim: usize, device: &B::Device) -> Result<Self, MemoryError> {
        check_bank_size(n_m)?;
        if dim == 0 {
            return Err(MemoryError::InvalidConfig(
                "embedding dimension is 0".into(),
            ));
        }
        Ok(Self {
            n_m,
            dim,
            device: device.clone(),
            ids: Vec::new(),
            rows: HashMap::new(),
            slots: Vec::new(),
            embeddings: None,
        })
    }

    /// Slots per tracklet, `n_m`.
    pub fn capacity(&self) -> usize {
        self.n_m
    }

    /// Slots of the Stable Identity Memory (the first half); the Dynamic Interaction Memory has
    /// as many.
    pub fn half(&self) -> usize {
        self.n_m / 2
    }

    /// Embedding dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of tracklets.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the bank holds no tracklet.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Tracklet ids in row order.
    pub fn ids(&self) -> &[TrackletId] {
        &self.ids
    }

    /// Whether the tracklet is in the bank.
    pub fn contains(&self, id: TrackletId) -> bool {
        self.rows.contains_key(&id)
    }

    /// The slots of a tracklet (`n_m` of them, `None` where empty).
    #[cfg(test)]
    pub(crate) fn slots(&self, id: TrackletId) -> Result<&[Option<SlotEntry>], MemoryError> {
        Ok(&self.slots[self.row(id)?])
    }

    /// All embeddings, `[n_tracklets, n_m, d]`; `None` while the bank is empty.
    pub fn embeddings(&self) -> Option<Tensor<B, 3>> {
        self.embeddings.clone()
    }

    /// Adds tracklets with empty banks.
    pub fn add(&mut self, ids: &[TrackletId]) -> Result<(), MemoryError> {
        for (k, &id) in ids.iter().enumerate() {
            if self.contains(id) || ids[..k].contains(&id) {
                return Err(MemoryError::DuplicateTracklet(id));
            }
        }
        if ids.is_empty() {
            return Ok(());
        }
        for &id in ids {
            self.rows.insert(id, self.ids.len());
            self.ids.push(id);
            self.slots.push(vec![None; self.n_m]);
        }
        let fresh = Tensor::zeros([ids.len(), self.n_m, self.dim], &self.device);
        self.embeddings = Some(match self.embeddings.take() {
            Some(old) => Tensor::cat(vec![old, fresh], 0),
            None => fresh,
        });
        Ok(())
    }

    /// Removes tracklets (and their banks); the other rows keep their order.
    pub fn remove(&mut self, ids: &[TrackletId]) -> Result<(), MemoryError> {
        for &id in ids {
            self.row(id)?;
        }
        let keep: Vec<usize> = (0..self.ids.len())
            .filter(|&r| !ids.contains(&self.ids[r]))
            .collect();
        self.embeddings = match self.embeddings.take() {
            Some(e) if !keep.is_empty() => Some(e.select(0, self.index_tensor(&keep))),
            _ => None,
        };
        self.ids = keep.iter().map(|&r| self.ids[r]).collect();
        self.slots = keep.iter().map(|&r| self.slots[r].clone()).collect();
        self.rows = self
            .ids
            .iter()
            .enumerate()
            .map(|(r, &id)| (id, r))
            .collect();
        Ok(())
    }

    /// Cuts the autodiff graph behind the stored embeddings (e.g. at clip boundaries).
    pub fn detach(mut self) -> Self {
        self.embeddings = self.embeddings.map(Tensor::detach);
        self
    }

    /// The banks of the given tracklets: embeddings `[n, n_m, d]` and occupancy `[n, n_m]`.
    pub fn read(
        &self,
        ids: &[TrackletId],
    ) -> Result<(Tensor<B, 3>, Tensor<B, 2, Bool>), MemoryError> {
        let rows = ids
            .iter()
            .map(|&id| self.row(id))
            .collect::<Result<Vec<_>, _>>()?;
        let embeddings = match (&self.embeddings, rows.is_empty()) {
            (Some(e), false) => e.clone().select(0, self.index_tensor(&rows)),
            _ => return Err(MemoryError::NoTracklets),
        };
        let occupied: Vec<bool> = rows
            .iter()
            .flat_map(|&r| self.slots[r].iter().map(Option::is_some))
            .collect();
        let occupied = Tensor::from_data(
            TensorData::new(occupied, [rows.len(), self.n_m]),
            &self.device,
        );
        Ok((embeddings, occupied))
    }

    /// Writes one embedding per listed tracklet into the slots that `place` picks for it from
    /// the tracklet's current slots (the policy of
    /// [`HierarchicalMemoryController::write`](super::HierarchicalMemoryController::write),
    /// which calls this).
    ///
    /// # Shapes
    /// - `embeddings`: `[ids.len(), d]`, row `k` for tracklet `ids[k]`; `confidences`: `ids.len()`
    pub(super) fn write_placed(
        &mut self,
        ids: &[TrackletId],
        embeddings: Tensor<B, 2>,
        confidences: &[f32],
        frame: u64,
        place: impl Fn(&[Option<SlotEntry>], SlotEntry) -> Placement,
    ) -> Result<(), MemoryError> {
        check_dims(
            "embeddings to write",
            &embeddings.dims(),
            &[ids.len(), self.dim],
        )?;
        check_dims("confidences", &[confidences.len()], &[ids.len()])?;
        let (n_t, n_m) = (self.len(), self.n_m);
        let mut source = vec![0i64; n_t];
        let mut written = vec![false; n_t * n_m];
        for (k, (&id, &confidence)) in ids.iter().zip(confidences).enumerate() {
            if !confidence.is_finite() {
                return Err(MemoryError::BadConfidence {
                    id,
                    value: confidence,
                });
            }
            let r = self.row(id)?;
            if written[r * n_m..(r + 1) * n_m].contains(&true) {
                return Err(MemoryError::DuplicateTracklet(id));
            }
            let entry = SlotEntry { frame, confidence };
            let placement = place(&self.slots[r], entry);
            for s in placement.stable.into_iter().chain([placement.dynamic]) {
                self.slots[r][s] = Some(entry);
                written[r * n_m + s] = true;
            }
            source[r] = k as i64;
        }
        if ids.is_empty() {
            return Ok(());
        }
        // Non-empty ids all resolved to rows, so the bank holds embeddings.
        let Some(old) = self.embeddings.take() else {
            return Ok(());
        };
        let d = self.dim;
        let device = &self.device;
        let source = Tensor::from_data(TensorData::new(source, [n_t]), device);
        let new = embeddings
            .select(0, source)
            .unsqueeze_dim::<3>(1)
            .expand([n_t, n_m, d]);
        let written = Tensor::<B, 2, Bool>::from_data(TensorData::new(written, [n_t, n_m]), device)
            .unsqueeze_dim::<3>(2)
            .expand([n_t, n_m, d]);
        self.embeddings = Some(old.mask_where(written, new));
        Ok(())
    }

    fn row(&self, id: TrackletId) -> Result<usize, MemoryError> {
        self.rows
            .get(&id)
            .copied()
            .ok_or(MemoryError::UnknownTracklet(id))
    }

    fn index_tensor(&self, rows: &[usize]) -> Tensor<B, 1, Int> {
        let rows: Vec<i64> = rows.iter().map(|&r| r as i64).collect();
        Tensor::from_data(TensorData::new(rows.clone(), [rows.len()]), &self.device)
    }
}

/// A bank needs an even number n_m ≥ 2 of slots: two equal halves.
pub(crate) fn check_bank_size(n_m: usize) -> Result<(), MemoryError> {
    if n_m < 2 || !n_m.is_multiple_of(2) {
        return Err(MemoryError::InvalidConfig(format!(
            "bank size n_m must be even and at least 2, got {n_m}"
        )));
    }
    Ok(())
}

pub(crate) fn check_dims(
    what: &'static str,
    found: &[usize],
    expected: &[usize],
) -> Result<(), MemoryError> {
    if found == expected {
        Ok(())
    } else {
        Err(MemoryError::ShapeMismatch {
            what,
            expected: expected.to_vec(),
            found: found.to_vec(),
        })
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::memory::hierarchical_controller::HierarchicalMemoryController;
    use crate::testing::TestAutodiff;
    use burn::backend::NdArray;

    pub(in crate::memory) type Nd = NdArray<f32>;
    pub(in crate::memory) const D: usize = 3;

    pub(in crate::memory) fn controller() -> HierarchicalMemoryController {
        HierarchicalMemoryController {
            stable_min_confidence: 0.3,
        }
    }

    /// An embedding that encodes (tracklet, frame) so slots can be checked by value.
    pub(in crate::memory) fn code(id: TrackletId, frame: u64) -> f32 {
        id as f32 * 1000.0 + frame as f32
    }

    pub(in crate::memory) fn write_frame(
        bank: &mut MemoryBank<Nd>,
        ids: &[TrackletId],
        conf: &[f32],
        frame: u64,
    ) {
        let values: Vec<f32> = ids.iter().flat_map(|&id| [code(id, frame); D]).collect();
        let e = Tensor::from_data(TensorData::new(values, [ids.len(), D]), &Default::default());
        controller().write(bank, ids, e, conf, frame).unwrap();
    }

    pub(in crate::memory) fn stored_codes(
        bank: &MemoryBank<Nd>,
        id: TrackletId,
    ) -> Vec<Option<f32>> {
        let (e, _) = bank.read(&[id]).unwrap();
        let values = e.into_data().to_vec::<f32>().unwrap();
        bank.slots(id)
            .unwrap()
            .iter()
            .enumerate()
            .map(|(s, entry)| {
                entry.map(|_| {
                    let v = &values[s * D..(s + 1) * D];
                    assert!(v.iter().all(|&x| x == v[0]));
                    v[0]
                })
            })
            .collect()
    }

    #[test]
    fn add_remove_keeps_other_rows() {
        let mut bank = MemoryBank::<Nd>::new(2, D, &Default::default()).unwrap();
        bank.add(&[1, 2, 3]).unwrap();
        write_frame(&mut bank, &[1, 2, 3], &[0.9, 0.9, 0.9], 7);
        bank.remove(&[2]).unwrap();
        assert_eq!(bank.ids(), &[1, 3]);
        assert_eq!(stored_codes(&bank, 3), [Some(code(3, 7)); 2]);
        bank.add(&[2]).unwrap();
        assert_eq!(stored_codes(&bank, 2), [None, None]);
        assert_eq!(stored_codes(&bank, 1), [Some(code(1, 7)); 2]);
        // Writing nothing leaves the bank as it was.
        controller()
            .write(
                &mut bank,
                &[],
                Tensor::zeros([0, D], &Default::default()),
                &[],
                8,
            )
            .unwrap();
        assert_eq!(stored_codes(&bank, 1), [Some(code(1, 7)); 2]);
        bank.remove(&[1, 2, 3]).unwrap();
        assert!(bank.is_empty() && bank.embeddings().is_none());
        bank.add(&[5]).unwrap();
        assert_eq!(bank.embeddings().unwrap().dims(), [1, 2, D]);
    }

    #[test]
    fn bad_calls_are_errors() {
        let device = Default::default();
        assert!(matches!(
            MemoryBank::<Nd>::new(3, D, &device),
            Err(MemoryError::InvalidConfig(_))
        ));
        let mut bank = MemoryBank::<Nd>::new(2, D, &device).unwrap();
        bank.add(&[1]).unwrap();
        assert_eq!(bank.add(&[1]), Err(MemoryError::DuplicateTracklet(1)));
        assert_eq!(bank.add(&[4, 4]), Err(MemoryError::DuplicateTracklet(4)));
        assert_eq!(bank.remove(&[9]), Err(MemoryError::UnknownTracklet(9)));
        let e = Tensor::<Nd, 2>::zeros([1, D], &device);
        let c = controller();
        assert_eq!(
            c.write(&mut bank, &[9], e.clone(), &[0.5], 0),
            Err(MemoryError::UnknownTracklet(9))
        );
        assert!(matches!(
            c.write(
                &mut bank,
                &[1],
                Tensor::zeros([1, D + 1], &device),
                &[0.5],
                0
            ),
            Err(MemoryError::ShapeMismatch { .. })
        ));
        assert!(matches!(
            c.write(&mut bank, &[1], e.clone(), &[0.5, 0.5], 0),
            Err(MemoryError::ShapeMismatch { .. })
        ));
        assert!(matches!(
            c.write(&mut bank, &[1], e, &[f32::NAN], 0),
            Err(MemoryError::BadConfidence { id: 1, .. })
        ));
        assert!(matches!(
            c.write(
                &mut bank,
                &[1, 1],
                Tensor::zeros([2, D], &device),
                &[0.5, 0.5],
                0
            ),
            Err(MemoryError::DuplicateTracklet(1))
        ));
        assert!(matches!(
            bank.read(&[2]),
            Err(MemoryError::UnknownTracklet(2))
        ));
    }

    #[test]
    fn gradients_flow_into_written_embeddings_until_detached() {
        let device = Default::default();
        let mut bank = MemoryBank::<TestAutodiff>::new(2, D, &device).unwrap();
        bank.add(&[1, 2]).unwrap();
        let e = Tensor::<TestAutodiff, 2>::ones([1, D], &device).require_grad();
        controller()
            .write(&mut bank, &[2], e.clone(), &[0.9], 0)
            .unwrap();
        let grads = bank.embeddings().unwrap().sum().backward();
        // Written to both halves of row 2: each element feeds two slots.
        e.grad(&grads)
            .unwrap()
            .into_data()
            .assert_eq(&TensorData::from([[2.0f32; D]]), false);
        let bank = bank.detach();
        assert!(!bank.embeddings().unwrap().is_require_grad());
    }
}
