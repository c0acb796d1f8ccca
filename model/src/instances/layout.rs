//! Where each kind of instance sits in the decoder's query sequence, and the self-attention mask
//! that keeps denoising instances from leaking ground truth.

use std::ops::Range;

use burn::prelude::*;

/// The decoder's query order: `[FlexiTrack | learnable | denoising]`.
///
/// The denoising part is `groups` blocks of `2·group_size` queries each (`group_size` positive,
/// then `group_size` negative copies of the frame's ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QueryLayout {
    /// FlexiTrack instances, one per live tracklet.
    pub flexi: usize,
    /// Learnable instances (from the encoder's query selection, or purely learned).
    pub learnable: usize,
    /// Denoising groups (0 outside training).
    pub dn_groups: usize,
    /// Ground-truth objects per denoising group.
    pub dn_group_size: usize,
}

impl QueryLayout {
    /// Total number of queries.
    pub fn len(&self) -> usize {
        self.flexi + self.learnable + self.denoising_len()
    }

    /// Whether there is no query at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of denoising queries, `2 · groups · group_size`.
    pub(crate) fn denoising_len(&self) -> usize {
        2 * self.dn_groups * self.dn_group_size
    }

    /// Query indices of the FlexiTrack instances.
    pub fn flexi_range(&self) -> Range<usize> {
        0..self.flexi
    }

    /// Query indices of the learnable instances.
    pub fn learnable_range(&self) -> Range<usize> {
        self.flexi..self.flexi + self.learnable
    }

    /// Query indices of the denoising instances.
    pub fn denoising_range(&self) -> Range<usize> {
        let start = self.flexi + self.learnable;
        start..start + self.denoising_len()
    }

    /// Query index of the positive denoising copy of ground-truth object `gt` in group `group`.
    pub fn dn_positive(&self, group: usize, gt: usize) -> usize {
        self.denoising_range().start + 2 * group * self.dn_group_size + gt
    }

    /// Query index of the negative denoising copy of ground-truth object `gt` in group `group`.
    #[cfg(test)]
    pub(crate) fn dn_negative(&self, group: usize, gt: usize) -> usize {
        self.dn_positive(group, gt) + self.dn_group_size
    }

    /// Whether query `row` may not attend to query `col`: denoising groups see only themselves
    /// (and the non-denoising queries); FlexiTrack and learnable instances see each other — so
    /// a learnable instance can learn not to duplicate a tracked object — but no denoising query.
    pub fn blocks(&self, row: usize, col: usize) -> bool {
        match (self.dn_group_of(row), self.dn_group_of(col)) {
            (_, None) => false,
            (None, Some(_)) => true,
            (Some(a), Some(b)) => a != b,
        }
    }

    /// The self-attention mask, `true` = blocked; `None` when nothing is blocked (no denoising).
    ///
    /// # Shapes
    /// - returns `[len, len]`
    pub(crate) fn attention_mask<B: Backend>(
        &self,
        device: &B::Device,
    ) -> Option<Tensor<B, 2, Bool>> {
        if self.dn_groups == 0 {
            return None;
        }
        let n = self.len();
        let cells: Vec<bool> = (0..n * n).map(|k| self.blocks(k / n, k % n)).collect();
        Some(Tensor::from_data(TensorData::new(cells, [n, n]), device))
    }

    fn dn_group_of(&self, query: usize) -> Option<usize> {
        let range = self.denoising_range();
        range
            .contains(&query)
            .then(|| (query - range.start) / (2 * self.dn_group_size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    const LAYOUT: QueryLayout = QueryLayout {
        flexi: 2,
        learnable: 3,
        dn_groups: 2,
        dn_group_size: 2,
    };

    #[test]
    fn ranges_partition_the_queries() {
        assert_eq!(LAYOUT.len(), 2 + 3 + 8);
        assert_eq!(LAYOUT.flexi_range(), 0..2);
        assert_eq!(LAYOUT.learnable_range(), 2..5);
        assert_eq!(LAYOUT.denoising_range(), 5..13);
        assert_eq!(LAYOUT.dn_positive(1, 1), 5 + 4 + 1);
        assert_eq!(LAYOUT.dn_negative(1, 1), 5 + 4 + 2 + 1);
    }

    #[test]
    fn mask_isolates_denoising_groups() {
        let mask = LAYOUT
            .attention_mask::<NdArray>(&Default::default())
            .unwrap();
        let cells = mask.into_data().to_vec::<bool>().unwrap();
        let at = |r: usize, c: usize| cells[r * LAYOUT.len() + c];
        for r in 0..5 {
            // Matching queries see each other and no denoising query.
            assert!((0..5).all(|c| !at(r, c)));
            assert!((5..13).all(|c| at(r, c)));
        }
        for r in 5..9 {
            assert!(
                (0..9).all(|c| !at(r, c)),
                "group 0 sees matching queries and itself"
            );
            assert!((9..13).all(|c| at(r, c)), "group 0 does not see group 1");
        }
        for r in 9..13 {
            assert!((5..9).all(|c| at(r, c)));
            assert!((9..13).all(|c| !at(r, c)));
        }
        // Every query sees at least itself, so no softmax row is empty.
        assert!((0..LAYOUT.len()).all(|q| !at(q, q)));
    }

    #[test]
    fn no_denoising_means_no_mask() {
        let layout = QueryLayout {
            dn_groups: 0,
            ..LAYOUT
        };
        assert!(
            layout
                .attention_mask::<NdArray>(&Default::default())
                .is_none()
        );
        assert_eq!(layout.denoising_range(), 5..5);
    }
}
