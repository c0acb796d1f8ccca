//! Association: the hybrid distance between a tracklet and a decoder output, gated optimal
//! assignment through `lsap`, and greedy duplicate suppression.
//!
//! **Hybrid distance** (after HybridSORT, Yang et al., AAAI 2024, on the OC-SORT base): the
//! cost of pairing tracklet `t` with output `d` is the negated association gain
//!
//! ```text
//! gain = HMIoU_wrap(prior_t, d)                                  appearance-free overlap
//!      + inertia · (π/2 − |Δθ|)/π · score_d                      OC-SORT momentum (motion)
//!      − score_weight · |score_d − predicted_score_t|            HybridSORT TCM (score)
//! ```
//!
//! with `HMIoU = IoU_y · IoU` (height-modulated IoU, HybridSORT) computed wrap-aware (best over
//! horizontal shifts −W, 0, +W; the height overlap does not depend on the shift), `Δθ` the angle
//! between the tracklet's direction over its last `delta_t` observations and the direction from
//! its last observation to `d` (seam-unwrapped), and the predicted score the linear
//! extrapolation of its last two scores. Defaults are OmniTrack's JRDB HybridSORT settings:
//! inertia 0.05, score weight 1.0, Δt 3. The momentum term uses box centres (OC-SORT) rather
//! than HybridSORT's four corners.
//!
//! **Gating and assignment**: a pair is admissible when its HMIoU reaches the stage's gate.
//! Admissible pairs form a bipartite graph; each connected component is solved on its own with
//! `lsap::solve` (SciPy's algorithm), non-admissible cells set to a cost larger than any
//! difference of admissible totals, and non-admissible pairs dropped from the solution. That
//! is the SORT/OC-SORT rule (solve, then discard gated pairs): it maximises the number of
//! admissible matches and, among those, minimises the total cost. Splitting into components
//! gives the same solution and keeps large, sparse frames fast.

use omnitrack_data::BBox;
use serde::{Deserialize, Serialize};

use crate::error::{InferError, Result, check_range};
use crate::frame_outputs::Detection;
use crate::kalman::unwrap_near;
use crate::spatial::ColumnIndex;
use crate::tracklet::{Tracklet, unit};

/// Weights of the hybrid distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HybridWeights {
    /// Weight of the velocity-direction consistency (OmniTrack's JRDB setting: 0.05).
    pub inertia: f64,
    /// Weight of the score difference (HybridSORT TCM: 1.0).
    pub score_weight: f64,
    /// Observations back over which the tracklet's direction is measured (3).
    pub delta_t: usize,
}

impl Default for HybridWeights {
    fn default() -> Self {
        Self {
            inertia: 0.05,
            score_weight: 1.0,
            delta_t: 3,
        }
    }
}

impl HybridWeights {
    /// Checks that both weights lie in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        check_range("weights.inertia", self.inertia, 0.0, 1.0)?;
        check_range("weights.score_weight", self.score_weight, 0.0, 1.0)
    }

    /// The same weights without the motion term (ByteTrack's second stage uses overlap and
    /// score only, as HybridSORT's BYTE step does).
    pub(crate) fn without_motion(self) -> Self {
        Self {
            inertia: 0.0,
            ..self
        }
    }
}

/// What the hybrid distance needs of a tracklet, computed once per frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TrackCue {
    /// Predicted box, wrapped into `[0, W)`.
    pub prior: BBox,
    /// Predicted score.
    pub predicted_score: f64,
    /// Centre of the last observation (unwrapped) and the unit direction of motion.
    pub motion: Option<((f64, f64), (f64, f64))>,
}

impl TrackCue {
    /// The cue of `t` on a panorama of width `width`.
    pub(crate) fn of(t: &Tracklet, weights: &HybridWeights, width: f64) -> Self {
        let last = t.last_observation().map(|o| o.bbox.center());
        let motion = last.zip(t.motion_direction(weights.delta_t));
        Self {
            prior: t.prior_box(width),
            predicted_score: t.predicted_score(),
            motion,
        }
    }

    /// The same cue with the prior and the last observation moved sideways by `dx` pixels.
    pub(crate) fn shifted(self, dx: f64, width: f64) -> Self {
        if dx == 0.0 {
            return self;
        }
        Self {
            prior: self.prior.shifted(dx).wrapped(width),
            motion: self.motion.map(|((x, y), dir)| ((x + dx, y), dir)),
            ..self
        }
    }
}

/// Overlap of the vertical extents over their union (HybridSORT's height modulation).
pub(crate) fn height_iou(a: &BBox, b: &BBox) -> f64 {
    let inter = (a.bottom().min(b.bottom()) - a.y.max(b.y)).max(0.0);
    let union = a.h + b.h - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Wrap-aware IoU ([`BBox::wrap_iou`]) with a cheap exit for boxes that are apart: two boxes
/// overlap on the circle only when their centres are closer (the shorter way round) than half
/// their summed widths. Every association loop is quadratic, so this early exit is what keeps
/// frames with hundreds of boxes fast.
pub fn wrap_iou(a: &BBox, b: &BBox, width: f64) -> f64 {
    let mut dx = (a.center().0 - b.center().0).abs();
    if dx >= width {
        // Only for boxes not wrapped into [0, W); the division is too slow for the hot path.
        dx %= width;
    }
    if dx.min(width - dx) >= 0.5 * (a.w + b.w) {
        return 0.0;
    }
    a.wrap_iou(b, width)
}

/// Height-modulated, wrap-aware IoU.
pub(crate) fn hm_wrap_iou(a: &BBox, b: &BBox, width: f64) -> f64 {
    let hy = height_iou(a, b);
    if hy > 0.0 {
        hy * wrap_iou(a, b, width)
    } else {
        0.0
    }
}

/// Cosine similarity of two embeddings; `None` when either is empty, zero or they differ in
/// length.
pub(crate) fn cosine_similarity(a: &[f32], b: &[f32]) -> Option<f64> {
    if a.is_empty() || a.len() != b.len() {
        return None;
    }
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (f64::from(x), f64::from(y));
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    let norm = (aa * bb).sqrt();
    (norm > 0.0).then(|| ab / norm)
}

/// The hybrid cost of pairing a tracklet (by its cue) with `det`, or `None` when the pair's
/// HMIoU is below `gate`.
pub(crate) fn hybrid_cost(
    cue: &TrackCue,
    det: &Detection,
    weights: &HybridWeights,
    gate: f64,
    width: f64,
) -> Option<f64> {
    let overlap = hm_wrap_iou(&cue.prior, &det.bbox, width);
    if overlap < gate || overlap <= 0.0 {
        return None;
    }
    let momentum = match cue.motion {
        Some((from, dir)) if weights.inertia > 0.0 => {
            direction_consistency(from, dir, &det.bbox, width)
        }
        _ => 0.0,
    };
    let score_gap = (det.score - cue.predicted_score).abs();
    Some(-(overlap + weights.inertia * momentum * det.score - weights.score_weight * score_gap))
}

/// `(π/2 − |Δθ|)/π ∈ [−1/2, 1/2]`: how well the step from `from` to `det` continues `dir`.
fn direction_consistency(from: (f64, f64), dir: (f64, f64), det: &BBox, width: f64) -> f64 {
    let (cx, cy) = det.center();
    let step = unit(unwrap_near(cx, from.0, width) - from.0, cy - from.1);
    step.map_or(0.0, |(sx, sy)| {
        let angle = (sx * dir.0 + sy * dir.1).clamp(-1.0, 1.0).acos();
        (std::f64::consts::FRAC_PI_2 - angle) / std::f64::consts::PI
    })
}

/// Optimal assignment of `rows` to `cols` minimising the total cost, where `cost(r, c)` is
/// `None` for a pair that may not be matched. Returns the matched `(row, col)` pairs sorted
/// by row.
#[cfg(test)]
pub(crate) fn assign(
    rows: usize,
    cols: usize,
    mut cost: impl FnMut(usize, usize) -> Option<f64>,
) -> Result<Vec<(usize, usize)>> {
    let mut edges = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            push_edge(&mut edges, r, c, cost(r, c))?;
        }
    }
    solve_edges(rows, cols, edges)
}

/// [`assign`] for boxes: `cost(r, c)` is only asked for pairs whose boxes overlap horizontally
/// on the panorama (found through a column index), so it must be `None` for every other pair,
/// as any overlap-gated cost is.
pub(crate) fn assign_boxes(
    rows: &[BBox],
    cols: &[BBox],
    width: f64,
    mut cost: impl FnMut(usize, usize) -> Option<f64>,
) -> Result<Vec<(usize, usize)>> {
    let mut index = ColumnIndex::new(width, cols.iter());
    for (c, b) in cols.iter().enumerate() {
        index.insert(c, b);
    }
    let (mut edges, mut near) = (Vec::new(), Vec::new());
    for (r, b) in rows.iter().enumerate() {
        index.query(b, &mut near);
        for &c in &near {
            push_edge(&mut edges, r, c, cost(r, c))?;
        }
    }
    solve_edges(rows.len(), cols.len(), edges)
}

fn push_edge(
    edges: &mut Vec<(usize, usize, f64)>,
    r: usize,
    c: usize,
    cost: Option<f64>,
) -> Result<()> {
    match cost {
        Some(v) if !v.is_finite() => Err(InferError::Assignment(format!(
            "non-finite cost {v} at ({r}, {c})"
        ))),
        Some(v) => {
            edges.push((r, c, v));
            Ok(())
        }
        None => Ok(()),
    }
}

/// Splits the admissible `edges` into connected components and solves each.
fn solve_edges(
    rows: usize,
    cols: usize,
    edges: Vec<(usize, usize, f64)>,
) -> Result<Vec<(usize, usize)>> {
    let mut sets = DisjointSets::new(rows + cols);
    for &(r, c, _) in &edges {
        sets.union(r, rows + c);
    }
    let mut components: Vec<Vec<(usize, usize, f64)>> = Vec::new();
    let mut slot = vec![usize::MAX; rows + cols];
    for e in edges {
        let root = sets.find(e.0);
        if slot[root] == usize::MAX {
            slot[root] = components.len();
            components.push(Vec::new());
        }
        components[slot[root]].push(e);
    }
    let mut matches = Vec::new();
    for component in &components {
        matches.extend(solve_component(component)?);
    }
    matches.sort_unstable();
    Ok(matches)
}

/// Solves one connected component given by its admissible edges.
fn solve_component(edges: &[(usize, usize, f64)]) -> Result<Vec<(usize, usize)>> {
    if let [(r, c, _)] = edges {
        return Ok(vec![(*r, *c)]);
    }
    let rows = sorted_unique(edges.iter().map(|e| e.0));
    let cols = sorted_unique(edges.iter().map(|e| e.1));
    let (lo, hi) = edges
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), e| {
            (lo.min(e.2), hi.max(e.2))
        });
    // Larger than the spread of any two totals of admissible costs, so that one more
    // admissible match always wins.
    let blocked = lo + (hi - lo) * rows.len().min(cols.len()) as f64 + 1.0;
    let mut matrix = vec![blocked; rows.len() * cols.len()];
    let mut admissible = vec![false; matrix.len()];
    for &(r, c, v) in edges {
        let cell = local(&rows, r) * cols.len() + local(&cols, c);
        matrix[cell] = v;
        admissible[cell] = true;
    }
    let (rs, cs) = lsap::solve(rows.len(), cols.len(), &matrix, false)
        .map_err(|e| InferError::Assignment(e.to_string()))?;
    Ok(rs
        .into_iter()
        .zip(cs)
        .filter(|&(r, c)| admissible[r * cols.len() + c])
        .map(|(r, c)| (rows[r], cols[c]))
        .collect())
}

fn sorted_unique(it: impl Iterator<Item = usize>) -> Vec<usize> {
    let mut v: Vec<usize> = it.collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Position of `x` in the sorted list `v` (which holds it).
fn local(v: &[usize], x: usize) -> usize {
    v.partition_point(|&y| y < x)
}

/// Union-find over `0..n` with path halving.
struct DisjointSets {
    parent: Vec<usize>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.parent[ra] = rb;
        }
    }
}

/// Greedy duplicate suppression: items are visited by decreasing priority (ties in input
/// order); one is kept when its wrap-aware IoU with every box in `existing` and every kept item
/// stays below `iou`. Returns the keep flags in input order.
pub(crate) fn suppress_duplicates(
    items: &[(BBox, f64)],
    existing: &[BBox],
    iou: f64,
    width: f64,
) -> Vec<bool> {
    let mut order: Vec<usize> = (0..items.len()).collect();
    order.sort_by(|&a, &b| items[b].1.total_cmp(&items[a].1));
    let mut kept: Vec<BBox> = existing.to_vec();
    let mut index = ColumnIndex::new(width, items.iter().map(|i| &i.0).chain(existing));
    for (k, b) in kept.iter().enumerate() {
        index.insert(k, b);
    }
    let (mut keep, mut near) = (vec![false; items.len()], Vec::new());
    for i in order {
        let b = items[i].0;
        index.query(&b, &mut near);
        if near.iter().all(|&k| wrap_iou(&kept[k], &b, width) < iou) {
            keep[i] = true;
            index.insert(kept.len(), &b);
            kept.push(b);
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 100.0;

    #[test]
    fn height_modulated_iou_across_the_seam() {
        let a = BBox::new(95.0, 0.0, 10.0, 10.0);
        let b = BBox::new(0.0, 5.0, 10.0, 10.0);
        // Horizontal overlap 5 px after the shift, vertical 5 of 15 px.
        let iou = 25.0 / 175.0;
        assert!((hm_wrap_iou(&a, &b, W) - iou / 3.0).abs() < 1e-12);
        assert_eq!(hm_wrap_iou(&a, &BBox::new(0.0, 20.0, 10.0, 10.0), W), 0.0);
    }

    #[test]
    fn early_exit_agrees_with_the_full_wrap_iou() {
        let mut boxes = Vec::new();
        for i in 0..40 {
            let f = i as f64;
            boxes.push(BBox::new(
                (f * 37.0) % W,
                (f * 7.0) % 20.0,
                3.0 + (f * 13.0) % 30.0,
                10.0 + f % 5.0,
            ));
            boxes.push(BBox::new(f * 61.0 - 900.0, 0.0, 5.0 + f, 12.0));
        }
        for a in &boxes {
            for b in &boxes {
                assert_eq!(wrap_iou(a, b, W), a.wrap_iou(b, W), "{a:?} {b:?}");
            }
        }
    }

    #[test]
    fn cosine_handles_degenerate_embeddings() {
        assert!(
            (cosine_similarity(&[1.0, 0.0], &[1.0, 1.0]).unwrap() - 0.5f64.sqrt()).abs() < 1e-6
        );
        assert_eq!(cosine_similarity(&[], &[]), None);
        assert_eq!(cosine_similarity(&[0.0], &[1.0]), None);
        assert_eq!(cosine_similarity(&[1.0], &[1.0, 2.0]), None);
    }

    #[test]
    fn assignment_is_optimal_and_respects_the_gate() {
        // Greedy on row 0 would take column 0 (cost 1) and leave row 1 with 10.
        let cost = [[1.0, 2.0], [1.5, 10.0]];
        let m = assign(2, 2, |r, c| Some(cost[r][c])).unwrap();
        assert_eq!(m, vec![(0, 1), (1, 0)]);
        // Gated pairs are never matched, even when that leaves a row unmatched.
        let m = assign(2, 2, |r, c| (r == c && r == 0).then_some(5.0)).unwrap();
        assert_eq!(m, vec![(0, 0)]);
        assert!(assign(3, 0, |_, _| Some(1.0)).unwrap().is_empty());
        assert!(assign(1, 1, |_, _| Some(f64::NAN)).is_err());
    }

    #[test]
    fn assignment_prefers_more_admissible_matches() {
        // Row 0 could take column 0 cheaply, but then row 1 (only admissible with column 0)
        // stays unmatched; two matches beat one.
        let cost = [[Some(-1.0), Some(0.9)], [Some(0.8), None]];
        let m = assign(2, 2, |r, c| cost[r][c]).unwrap();
        assert_eq!(m, vec![(0, 1), (1, 0)]);
    }

    #[test]
    fn box_assignment_equals_the_full_one() {
        let boxes: Vec<BBox> = (0..30)
            .map(|i| BBox::new((i as f64 * 23.0) % W, 0.0, 8.0 + (i % 4) as f64, 10.0))
            .collect();
        let (rows, cols) = boxes.split_at(12);
        let cost = |r: usize, c: usize| {
            let iou = rows[r].wrap_iou(&cols[c], W);
            (iou > 0.0).then_some(1.0 - iou)
        };
        let full = assign(rows.len(), cols.len(), cost).unwrap();
        assert!(!full.is_empty());
        assert_eq!(assign_boxes(rows, cols, W, cost).unwrap(), full);
    }

    #[test]
    fn components_are_solved_independently() {
        // Two separate blocks, each with its own optimum.
        let m = assign(4, 4, |r, c| match (r / 2 == c / 2, r % 2 == c % 2) {
            (true, same) => Some(if same { 3.0 } else { 1.0 }),
            (false, _) => None,
        })
        .unwrap();
        assert_eq!(m, vec![(0, 1), (1, 0), (2, 3), (3, 2)]);
    }

    #[test]
    fn momentum_rewards_continuing_the_motion() {
        let cue = TrackCue {
            prior: BBox::new(96.0, 0.0, 10.0, 10.0),
            predicted_score: 0.9,
            motion: Some(((101.0, 5.0), (1.0, 0.0))),
        };
        let w = HybridWeights::default();
        let ahead = Detection::new(BBox::new(1.0, 0.0, 10.0, 10.0), 0.9, vec![]);
        let behind = Detection::new(BBox::new(91.0, 0.0, 10.0, 10.0), 0.9, vec![]);
        let (a, b) = (
            hybrid_cost(&cue, &ahead, &w, 0.0, W).unwrap(),
            hybrid_cost(&cue, &behind, &w, 0.0, W).unwrap(),
        );
        // Same overlap (5 px either way), but only `ahead` continues the motion across the seam.
        assert!(a < b, "{a} vs {b}");
        assert!(hybrid_cost(&cue, &ahead, &w, 0.9, W).is_none());
    }

    #[test]
    fn suppression_keeps_the_best_of_each_cluster() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        let items = [(a, 0.5), (a.shifted(1.0), 0.9), (a.shifted(50.0), 0.1)];
        assert_eq!(
            suppress_duplicates(&items, &[], 0.5, W),
            vec![false, true, true]
        );
        assert_eq!(
            suppress_duplicates(&items, &[a.shifted(99.0)], 0.5, W),
            vec![false, false, true]
        );
    }
}
