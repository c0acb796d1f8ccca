//! A column index of boxes on the panorama: boxes bucketed by the horizontal bins they cover
//! (wrapping at the seam), so that the boxes that may overlap a query are found without testing
//! every pair. Two boxes that overlap horizontally on the circle share at least one bin, so a
//! query never misses an overlapping box; it may return boxes that do not overlap, which the
//! caller's exact test rejects.

use omnitrack_data::BBox;

/// Most bins of an index; beyond this, finer bins stop paying for themselves.
const MAX_BINS: usize = 1 << 14;

/// Boxes bucketed by horizontal bins of a panorama.
#[derive(Debug, Clone)]
pub(crate) struct ColumnIndex {
    width: f64,
    bin_width: f64,
    bins: Vec<Vec<usize>>,
}

impl ColumnIndex {
    /// An empty index for a panorama `width` wide, its bins sized for boxes like `typical`
    /// (their mean width), so that a box covers few bins.
    pub(crate) fn new<'a>(width: f64, typical: impl Iterator<Item = &'a BBox>) -> Self {
        let (sum, n) = typical.fold((0.0, 0usize), |(s, n), b| (s + b.w, n + 1));
        let mean = if n > 0 { sum / n as f64 } else { width };
        let count = ((width / mean.max(1.0)).ceil() as usize).clamp(1, MAX_BINS);
        Self {
            width,
            bin_width: width / count as f64,
            bins: vec![Vec::new(); count],
        }
    }

    /// Adds box `b` under the number `id`.
    pub(crate) fn insert(&mut self, id: usize, b: &BBox) {
        for bin in self.bins_of(b) {
            self.bins[bin].push(id);
        }
    }

    /// The numbers of the boxes that may overlap `b`, sorted, without repeats.
    pub(crate) fn query(&self, b: &BBox, out: &mut Vec<usize>) {
        out.clear();
        for bin in self.bins_of(b) {
            out.extend_from_slice(&self.bins[bin]);
        }
        out.sort_unstable();
        out.dedup();
    }

    /// The bins `[x, x + w]` covers, wrapping at the seam.
    fn bins_of(&self, b: &BBox) -> impl Iterator<Item = usize> + use<> {
        let count = self.bins.len();
        let x = b.x.rem_euclid(self.width);
        let first = (x / self.bin_width).floor();
        // In floating point: a huge box must cover every bin, not overflow an index.
        let covered = ((x + b.w.max(0.0)) / self.bin_width).floor() - first + 1.0;
        let span = covered.min(count as f64) as usize;
        let first = first as usize;
        (first..first + span).map(move |j| j % count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 100.0;

    #[test]
    fn finds_every_overlapping_box_across_the_seam() {
        let boxes: Vec<BBox> = (0..60)
            .map(|i| BBox::new((i as f64 * 17.3) % W, 0.0, 2.0 + (i % 7) as f64 * 3.0, 5.0))
            .collect();
        let mut index = ColumnIndex::new(W, boxes.iter());
        for (i, b) in boxes.iter().enumerate() {
            index.insert(i, b);
        }
        let mut found = Vec::new();
        for q in boxes.iter().chain(
            [
                BBox::new(98.0, 0.0, 5.0, 5.0),
                BBox::new(-3.0, 0.0, 150.0, 5.0),
            ]
            .iter(),
        ) {
            index.query(q, &mut found);
            for (i, b) in boxes.iter().enumerate() {
                if q.wrap_iou(b, W) > 0.0 {
                    assert!(found.binary_search(&i).is_ok(), "{q:?} misses {b:?}");
                }
            }
        }
    }

    #[test]
    fn empty_index_answers_nothing() {
        let index = ColumnIndex::new(W, std::iter::empty());
        let mut found = vec![3];
        index.query(&BBox::new(0.0, 0.0, 10.0, 10.0), &mut found);
        assert!(found.is_empty());
    }
}
