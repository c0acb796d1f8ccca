//! Per id-pair statistics that several metrics need, gathered in one pass over the frames.
//! Only pairs that overlap (IoU > 0) in some frame are stored: every other pair contributes
//! nothing to HOTA's association prior, to Identity's matches or to OSPA's similarity.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::identity;
use crate::sequence_data::{EPS, SeqData};

/// What is accumulated for one (ground-truth id, tracker id) pair.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct PairStats {
    /// HOTA pass 1: Σ over frames of `S / (colsum + rowsum − S)` (TrackEval's
    /// `potential_matches_count`).
    pub soft_matches: f64,
    /// Σ IoU over the frames where both are present (OSPA).
    pub iou_sum: f64,
    /// Number of frames with IoU ≥ 0.5 (Identity).
    pub id_matches: u32,
}

/// Multiplicative hashing for the packed pair keys (SipHash is needlessly slow here).
#[derive(Default)]
pub(crate) struct PairHasher(u64);

impl Hasher for PairHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0 ^ x ^ (x >> 31)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

/// Pair statistics keyed by [`key`].
pub(crate) type PairMap = HashMap<u64, PairStats, BuildHasherDefault<PairHasher>>;

/// The map key of ground-truth id `g` and tracker id `k`.
pub(crate) fn key(g: u32, k: u32) -> u64 {
    (u64::from(g) << 32) | u64::from(k)
}

/// The ids of a key.
pub(crate) fn ids(key: u64) -> (u32, u32) {
    ((key >> 32) as u32, key as u32)
}

/// Gathers the statistics of every overlapping pair of `data`.
pub(crate) fn gather(data: &SeqData) -> PairMap {
    let mut map = PairMap::default();
    let (mut row, mut col) = (Vec::new(), Vec::new());
    for fr in data.frames() {
        let (ng, nt) = (fr.gt.len(), fr.trk.len());
        if ng == 0 || nt == 0 {
            continue;
        }
        row.clear();
        row.extend(fr.sim.chunks_exact(nt).map(|r| r.iter().sum::<f64>()));
        col.clear();
        col.resize(nt, 0.0);
        for r in fr.sim.chunks_exact(nt) {
            col.iter_mut().zip(r).for_each(|(c, s)| *c += s);
        }
        for (i, &row_sum) in row.iter().enumerate() {
            for (j, &col_sum) in col.iter().enumerate() {
                let s = fr.s(i, j);
                if s <= 0.0 {
                    continue;
                }
                let p = map.entry(key(fr.gt[i], fr.trk[j])).or_default();
                let denom = col_sum + row_sum - s;
                if denom > EPS {
                    p.soft_matches += s / denom;
                }
                p.iou_sum += s;
                p.id_matches += u32::from(s >= identity::THRESHOLD);
            }
        }
    }
    map
}
