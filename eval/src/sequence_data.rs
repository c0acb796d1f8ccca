//! One sequence ready for the metrics: per frame the ground-truth and tracker ids (relabelled
//! to `0..G` and `0..T`) and their IoU matrix, after TrackEval's `MotChallenge2DBox`
//! preprocessing.
//!
//! Everything lives in flat buffers, so the metrics allocate nothing per frame. Only frames
//! with at least one box are stored: a frame without any adds nothing to any metric (every
//! TrackEval metric skips it or adds zeros), so memory follows the boxes read, not `seqLength`.

use std::path::PathBuf;

use omnitrack_data::{BBox, DataError};

use crate::assign::Assigner;
use crate::error::Result;

/// Machine epsilon, TrackEval's `np.finfo(float).eps`.
pub(crate) const EPS: f64 = f64::EPSILON;

/// Ground-truth preprocessing, as TrackEval's `MotChallenge2DBox`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preproc {
    /// `BENCHMARK=MOT15` or `DO_PREPROC=False`: only ground truth with flag 0 is dropped.
    None,
    /// MOT17: tracker boxes matched (IoU ≥ 0.5) to a distractor (classes 2, 7, 8, 12) are
    /// removed, then only pedestrian (class 1) ground truth with a non-zero flag is kept.
    Mot17,
    /// As MOT17, with class 6 (non-MOT vehicle) also a distractor.
    Mot20,
}

impl Preproc {
    fn is_distractor(self, class: i32) -> bool {
        matches!(class, 2 | 7 | 8 | 12) || (self == Preproc::Mot20 && class == 6)
    }

    fn keeps_gt(self, flag: i32, class: i32) -> bool {
        flag != 0 && (self == Preproc::None || class == 1)
    }
}

/// A ground-truth box as read from a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GtBox {
    /// 0-based frame index.
    pub frame: u32,
    /// Identity as written in the file.
    pub id: i64,
    /// The box.
    pub bbox: BBox,
    /// 0 = ignore.
    pub flag: i32,
    /// MOTChallenge class (1 = pedestrian).
    pub class: i32,
    /// Index of the box in its file (the non-blank line, or the label), for error messages.
    pub row: u32,
}

/// A tracker box as read from a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TrkBox {
    /// 0-based frame index.
    pub frame: u32,
    /// Identity as written in the file.
    pub id: i64,
    /// The box.
    pub bbox: BBox,
    /// Index of the box in its file (the non-blank line), for error messages.
    pub row: u32,
}

/// Where a list of boxes came from, so errors can name the file, the line and the frame.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Source {
    /// The file.
    pub path: PathBuf,
    /// The number the file gives frame index 0 (1 for MOTChallenge, 0 for JRDB).
    pub frame_base: u32,
    /// Whether box `k` is the `k`-th non-blank line of a text file (false for JSON labels).
    pub text_rows: bool,
}

impl Source {
    /// An error about the box with file index `row` in frame index `frame`.
    pub(crate) fn error(&self, row: u32, frame: u32, message: &str) -> DataError {
        let frame = u64::from(frame) + u64::from(self.frame_base);
        match self.text_rows.then(|| self.line_of_row(row)).flatten() {
            Some(line) => DataError::parse(&self.path, line, format!("frame {frame}: {message}")),
            None => DataError::invalid(&self.path, format!("frame {frame}: {message}")),
        }
    }

    /// The 1-based line of the `row`-th non-blank line (read again: only on the error path).
    fn line_of_row(&self, row: u32) -> Option<usize> {
        let text = omnitrack_data::read_text(&self.path).ok()?;
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .nth(row as usize)
            .map(|(i, _)| i + 1)
    }
}

/// The raw boxes of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SeqInput {
    /// Number of frames (`seqLength`).
    pub num_frames: u32,
    /// Ground-truth boxes, in file order.
    pub gt: Vec<GtBox>,
    /// Where the ground truth came from.
    pub gt_source: Source,
    /// Tracker boxes, in file order (empty when the tracker wrote nothing).
    pub trk: Vec<TrkBox>,
    /// Where the tracker boxes came from.
    pub trk_source: Source,
}

/// The boxes of one frame after preprocessing.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame<'a> {
    /// Ground-truth ids in `0..G`.
    pub gt: &'a [u32],
    /// Tracker ids in `0..T`.
    pub trk: &'a [u32],
    /// Row-major `gt.len() × trk.len()` IoU matrix.
    pub sim: &'a [f64],
}

impl Frame<'_> {
    /// IoU of ground-truth box `i` and tracker box `j` of this frame.
    pub(crate) fn s(&self, i: usize, j: usize) -> f64 {
        self.sim[i * self.trk.len() + j]
    }
}

/// One preprocessed sequence.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct SeqData {
    /// Number of frames (`seqLength`), with or without boxes.
    pub num_frames: usize,
    /// Number of distinct ground-truth ids `G`.
    pub num_gt_ids: usize,
    /// Number of distinct tracker ids `T`.
    pub num_trk_ids: usize,
    /// The frame index of each stored frame, increasing.
    frame_index: Vec<u32>,
    gt_start: Vec<usize>,
    gt_ids: Vec<u32>,
    trk_start: Vec<usize>,
    trk_ids: Vec<u32>,
    sim_start: Vec<usize>,
    sim: Vec<f64>,
}

impl SeqData {
    /// Preprocesses `input` as TrackEval does: checks frames and duplicate ids, computes IoUs,
    /// removes tracker boxes on distractors and ignored ground truth (per `preproc`), and
    /// relabels the ids.
    pub(crate) fn build(input: &SeqInput, preproc: Preproc) -> Result<Self> {
        let f = input.num_frames;
        let gt_order = group_by_frame(&input.gt, |b| (b.frame, b.row), f, &input.gt_source)?;
        let trk_order = group_by_frame(&input.trk, |b| (b.frame, b.row), f, &input.trk_source)?;
        let mut frames: Vec<u32> = gt_order
            .frames
            .iter()
            .chain(&trk_order.frames)
            .copied()
            .collect();
        frames.sort_unstable();
        frames.dedup();
        let mut b = Builder::new(frames.len(), input.gt.len(), input.trk.len());
        let mut ids = Vec::new();
        for &t in &frames {
            let (g, k) = (gt_order.rows_of(t), trk_order.rows_of(t));
            ids.clear();
            ids.extend(g.iter().map(|&r| (input.gt[r].id, input.gt[r].row)));
            check_unique(&mut ids, &input.gt_source, t, "ground truth")?;
            ids.clear();
            ids.extend(k.iter().map(|&r| (input.trk[r].id, input.trk[r].row)));
            check_unique(&mut ids, &input.trk_source, t, "tracker")?;
            b.push_frame(input, preproc, t, g, k)?;
        }
        Ok(b.finish(f as usize, frames))
    }

    /// The boxes of frame index `t` (none when it has none).
    #[cfg(test)]
    pub(crate) fn frame(&self, t: u32) -> Frame<'_> {
        match self.frame_index.binary_search(&t) {
            Ok(i) => self.stored(i),
            Err(_) => Frame {
                gt: &[],
                trk: &[],
                sim: &[],
            },
        }
    }

    /// The frames with at least one box before preprocessing, in order; the others add
    /// nothing to any metric.
    pub(crate) fn frames(&self) -> impl Iterator<Item = Frame<'_>> {
        (0..self.frame_index.len()).map(|i| self.stored(i))
    }

    /// The `i`-th stored frame.
    fn stored(&self, i: usize) -> Frame<'_> {
        Frame {
            gt: &self.gt_ids[self.gt_start[i]..self.gt_start[i + 1]],
            trk: &self.trk_ids[self.trk_start[i]..self.trk_start[i + 1]],
            sim: &self.sim[self.sim_start[i]..self.sim_start[i + 1]],
        }
    }

    /// Number of ground-truth boxes over the sequence.
    pub(crate) fn num_gt_dets(&self) -> usize {
        self.gt_ids.len()
    }

    /// Number of tracker boxes over the sequence.
    pub(crate) fn num_trk_dets(&self) -> usize {
        self.trk_ids.len()
    }

    /// Per ground-truth id, the number of frames it appears in.
    pub(crate) fn gt_counts(&self) -> Vec<f64> {
        counts(&self.gt_ids, self.num_gt_ids)
    }

    /// Per tracker id, the number of frames it appears in.
    pub(crate) fn trk_counts(&self) -> Vec<f64> {
        counts(&self.trk_ids, self.num_trk_ids)
    }
}

fn counts(ids: &[u32], n: usize) -> Vec<f64> {
    let mut c = vec![0.0; n];
    for &i in ids {
        c[i as usize] += 1.0;
    }
    c
}

/// Row indices grouped by frame (file order kept within a frame), for the frames with a box:
/// the rows of `frames[i]` are `rows[start[i]..start[i + 1]]`.
struct Grouped {
    frames: Vec<u32>,
    start: Vec<usize>,
    rows: Vec<usize>,
}

impl Grouped {
    /// The rows of frame index `t` (none when it has no box).
    fn rows_of(&self, t: u32) -> &[usize] {
        match self.frames.binary_search(&t) {
            Ok(i) => &self.rows[self.start[i]..self.start[i + 1]],
            Err(_) => &[],
        }
    }
}

/// `key` gives a box's frame index and file row; every frame index must be below `f`.
fn group_by_frame<T>(
    boxes: &[T],
    key: impl Fn(&T) -> (u32, u32),
    f: u32,
    src: &Source,
) -> Result<Grouped> {
    if let Some((t, row)) = boxes.iter().map(&key).find(|&(t, _)| t >= f) {
        let msg = format!(
            "frame outside the sequence ({f} frames, numbered from {})",
            src.frame_base
        );
        return Err(src.error(row, t, &msg).into());
    }
    let mut rows: Vec<usize> = (0..boxes.len()).collect();
    // Stable: file order within a frame.
    rows.sort_by_key(|&r| key(&boxes[r]).0);
    let (mut frames, mut start) = (Vec::new(), Vec::new());
    for (i, &r) in rows.iter().enumerate() {
        let t = key(&boxes[r]).0;
        if frames.last() != Some(&t) {
            frames.push(t);
            start.push(i);
        }
    }
    start.push(rows.len());
    Ok(Grouped {
        frames,
        start,
        rows,
    })
}

/// TrackEval rejects an id that appears twice in one frame.
/// `ids` holds the `(id, file row)` of the boxes of one frame.
fn check_unique(ids: &mut [(i64, u32)], src: &Source, t: u32, what: &str) -> Result<()> {
    ids.sort_unstable();
    match ids.windows(2).find(|w| w[0].0 == w[1].0) {
        Some(w) => {
            let msg = format!("{what} id {} appears twice in this frame", w[1].0);
            Err(src.error(w[1].1, t, &msg).into())
        }
        None => Ok(()),
    }
}

/// Box corners `(x0, y0, x1, y1)` as TrackEval forms them from `xywh`.
fn corners(b: &BBox) -> [f64; 4] {
    [b.x, b.y, b.x + b.w, b.y + b.h]
}

/// IoU exactly as TrackEval's `_calculate_box_ious`: areas from the corners, and 0 when either
/// area or the union is at most `eps`.
pub(crate) fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area_a = (a[2] - a[0]) * (a[3] - a[1]);
    let area_b = (b[2] - b[0]) * (b[3] - b[1]);
    let union = area_a + area_b - inter;
    if area_a <= EPS || area_b <= EPS || union <= EPS {
        0.0
    } else {
        inter / union
    }
}

/// Accumulates the kept boxes frame by frame, with scratch buffers reused across frames.
struct Builder {
    data: SeqData,
    raw_gt: Vec<i64>,
    raw_trk: Vec<i64>,
    raw_sim: Vec<f64>,
    keep_trk: Vec<bool>,
    keep_gt: Vec<bool>,
    assigner: Assigner,
}

impl Builder {
    /// Room for `f` stored frames.
    fn new(f: usize, n_gt: usize, n_trk: usize) -> Self {
        let mut data = SeqData::default();
        for v in [&mut data.gt_start, &mut data.trk_start, &mut data.sim_start] {
            v.reserve(f + 1);
            v.push(0);
        }
        Self {
            data,
            raw_gt: Vec::with_capacity(n_gt),
            raw_trk: Vec::with_capacity(n_trk),
            raw_sim: Vec::new(),
            keep_trk: Vec::new(),
            keep_gt: Vec::new(),
            assigner: Assigner::default(),
        }
    }

    fn push_frame(
        &mut self,
        input: &SeqInput,
        preproc: Preproc,
        t: u32,
        g: &[usize],
        k: &[usize],
    ) -> Result<()> {
        let (ng, nt) = (g.len(), k.len());
        self.raw_sim.clear();
        for &gi in g {
            let a = corners(&input.gt[gi].bbox);
            self.raw_sim
                .extend(k.iter().map(|&kj| iou(&a, &corners(&input.trk[kj].bbox))));
        }
        self.keep_trk.clear();
        self.keep_trk.resize(nt, true);
        if preproc != Preproc::None && ng > 0 && nt > 0 {
            self.remove_distractor_matches(input, preproc, t, g)?;
        }
        self.keep_gt.clear();
        self.keep_gt.extend(
            g.iter()
                .map(|&r| preproc.keeps_gt(input.gt[r].flag, input.gt[r].class)),
        );
        for (i, &gi) in g.iter().enumerate().filter(|(i, _)| self.keep_gt[*i]) {
            self.raw_gt.push(input.gt[gi].id);
            let row = &self.raw_sim[i * nt..(i + 1) * nt];
            self.data.sim.extend(
                row.iter()
                    .zip(&self.keep_trk)
                    .filter(|(_, keep)| **keep)
                    .map(|(s, _)| *s),
            );
        }
        self.raw_trk.extend(
            k.iter()
                .zip(&self.keep_trk)
                .filter(|(_, keep)| **keep)
                .map(|(&kj, _)| input.trk[kj].id),
        );
        self.data.gt_start.push(self.raw_gt.len());
        self.data.trk_start.push(self.raw_trk.len());
        self.data.sim_start.push(self.data.sim.len());
        Ok(())
    }

    /// MOT17 step: match tracker boxes to all ground truth of the frame (IoU ≥ 0.5 − eps,
    /// Hungarian) and drop those matched to a distractor.
    fn remove_distractor_matches(
        &mut self,
        input: &SeqInput,
        preproc: Preproc,
        t: u32,
        g: &[usize],
    ) -> Result<()> {
        if let Some(&r) = g.iter().find(|&&r| !(1..=13).contains(&input.gt[r].class)) {
            let msg = format!(
                "class {} is not a MOTChallenge class (1-13); MOT15-style ground truth must be evaluated without MOT17 preprocessing",
                input.gt[r].class
            );
            return Err(input.gt_source.error(input.gt[r].row, t, &msg).into());
        }
        let nt = self.keep_trk.len();
        let sim = &self.raw_sim;
        let score = |i: usize, j: usize| {
            let s = sim[i * nt + j];
            if s < 0.5 - EPS { 0.0 } else { s }
        };
        let keep = &mut self.keep_trk;
        self.assigner.maximise(g.len(), nt, score, |i, j, s| {
            if s > EPS && preproc.is_distractor(input.gt[g[i]].class) {
                keep[j] = false;
            }
        })
    }

    fn finish(mut self, f: usize, frame_index: Vec<u32>) -> SeqData {
        let (gt_ids, ng) = relabel(&self.raw_gt);
        let (trk_ids, nt) = relabel(&self.raw_trk);
        self.data.num_frames = f;
        self.data.frame_index = frame_index;
        self.data.gt_ids = gt_ids;
        self.data.trk_ids = trk_ids;
        self.data.num_gt_ids = ng;
        self.data.num_trk_ids = nt;
        self.data
    }
}

/// Maps ids to their rank among the distinct ids (TrackEval's `np.unique` relabelling).
fn relabel(raw: &[i64]) -> (Vec<u32>, usize) {
    let mut uniq = raw.to_vec();
    uniq.sort_unstable();
    uniq.dedup();
    let ids = raw
        .iter()
        .map(|id| uniq.partition_point(|u| u < id) as u32)
        .collect();
    (ids, uniq.len())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn src(name: &str) -> Source {
        Source {
            path: PathBuf::from(name),
            frame_base: 1,
            text_rows: false,
        }
    }

    /// A ground-truth box in frame index `frame` (flag 1, class 1).
    pub(crate) fn g(frame: u32, id: i64, b: [f64; 4]) -> GtBox {
        GtBox {
            frame,
            id,
            bbox: BBox::new(b[0], b[1], b[2], b[3]),
            flag: 1,
            class: 1,
            row: 0,
        }
    }

    /// A tracker box in frame index `frame`.
    pub(crate) fn k(frame: u32, id: i64, b: [f64; 4]) -> TrkBox {
        TrkBox {
            frame,
            id,
            bbox: BBox::new(b[0], b[1], b[2], b[3]),
            row: 0,
        }
    }

    pub(crate) fn input(num_frames: u32, gt: Vec<GtBox>, trk: Vec<TrkBox>) -> SeqInput {
        SeqInput {
            num_frames,
            gt,
            gt_source: src("gt.txt"),
            trk,
            trk_source: src("trk.txt"),
        }
    }

    /// Random small sequences: `(frame, id, x, y)` of 4×4 boxes on a grid (so IoUs of 0, 0.5 and
    /// many values between occur), at most one box per id and frame.
    pub(crate) fn random_seq() -> impl proptest::strategy::Strategy<Value = SeqData> {
        use proptest::prelude::*;
        let boxes = || proptest::collection::vec((0u32..6, 0i64..5, 0u8..6, 0u8..4), 0..24);
        (boxes(), boxes()).prop_map(|(gt, trk)| {
            let place = |x: u8, y: u8| [f64::from(x), f64::from(y) * 2.0, 4.0, 4.0];
            let mut gt: Vec<GtBox> = gt
                .into_iter()
                .map(|(t, id, x, y)| g(t, id, place(x, y)))
                .collect();
            let mut trk: Vec<TrkBox> = trk
                .into_iter()
                .map(|(t, id, x, y)| k(t, id, place(x, y)))
                .collect();
            gt.sort_by_key(|b| (b.frame, b.id));
            gt.dedup_by_key(|b| (b.frame, b.id));
            trk.sort_by_key(|b| (b.frame, b.id));
            trk.dedup_by_key(|b| (b.frame, b.id));
            SeqData::build(&input(6, gt, trk), Preproc::None).unwrap()
        })
    }

    #[test]
    fn iou_follows_trackeval_conventions() {
        let a = corners(&BBox::new(0.0, 0.0, 10.0, 10.0));
        assert_eq!(iou(&a, &corners(&BBox::new(0.0, 0.0, 10.0, 5.0))), 0.5);
        assert_eq!(iou(&a, &corners(&BBox::new(0.0, 0.0, 0.0, 5.0))), 0.0);
        assert_eq!(iou(&a, &corners(&BBox::new(20.0, 0.0, 5.0, 5.0))), 0.0);
    }

    #[test]
    fn ids_are_relabelled_and_frames_grouped() {
        let inp = input(
            3,
            vec![g(2, 40, [0.0; 4]), g(0, -3, [0.0; 4]), g(2, 7, [0.0; 4])],
            vec![k(1, 9, [0.0; 4])],
        );
        let d = SeqData::build(&inp, Preproc::None).unwrap();
        assert_eq!((d.num_gt_ids, d.num_trk_ids, d.num_gt_dets()), (3, 1, 3));
        assert_eq!(d.frame(0).gt, [0]);
        assert_eq!(d.frame(2).gt, [2, 1]);
        assert_eq!(d.frame(1).trk, [0]);
        assert_eq!(d.gt_counts(), [1.0, 1.0, 1.0]);
    }

    #[test]
    fn only_frames_with_a_box_are_stored() {
        let b = [0.0, 0.0, 4.0, 4.0];
        let inp = input(
            u32::MAX,
            vec![g(5, 1, b), g(4_000_000_000, 1, b)],
            vec![k(5, 2, b)],
        );
        let d = SeqData::build(&inp, Preproc::None).unwrap();
        assert_eq!(d.num_frames, u32::MAX as usize);
        assert_eq!(d.frames().count(), 2);
        assert_eq!((d.frame(5).gt, d.frame(5).trk), (&[0][..], &[0][..]));
        assert_eq!(d.frame(4_000_000_000).gt, [0]);
        assert!(d.frame(6).gt.is_empty() && d.frame(6).sim.is_empty());
    }

    proptest::proptest! {
        /// Frames without a box, between the others or after them, change no metric: what
        /// lets [`SeqData`] leave them out.
        #[test]
        fn empty_frames_change_no_metric(
            boxes in proptest::collection::vec((0u32..6, 0i64..4, 0u8..6, proptest::bool::ANY), 0..24)
        ) {
            use crate::combine::SequenceResult;
            let seq = |spread: u32, num_frames: u32| {
                let place = |x: u8| [f64::from(x), 0.0, 4.0, 4.0];
                let mut gt: Vec<GtBox> = Vec::new();
                let mut trk: Vec<TrkBox> = Vec::new();
                for &(t, id, x, is_gt) in &boxes {
                    let t = t * spread;
                    if is_gt && !gt.iter().any(|b| (b.frame, b.id) == (t, id)) {
                        gt.push(g(t, id, place(x)));
                    } else if !is_gt && !trk.iter().any(|b| (b.frame, b.id) == (t, id)) {
                        trk.push(k(t, id, place(x)));
                    }
                }
                let data = SeqData::build(&input(num_frames, gt, trk), Preproc::None).unwrap();
                SequenceResult::evaluate(&data).unwrap()
            };
            proptest::prop_assert_eq!(seq(1, 6), seq(1000, u32::MAX));
        }
    }

    #[test]
    fn mot17_removes_distractor_matches_and_non_pedestrians() {
        let b = [0.0, 0.0, 10.0, 10.0];
        let far = [50.0, 0.0, 10.0, 10.0];
        let mut gt = vec![g(0, 1, b), g(0, 2, far), g(0, 3, [100.0, 0.0, 10.0, 10.0])];
        gt[0].class = 7; // static person: a distractor
        gt[1].flag = 0; // ignored pedestrian
        gt[2].class = 3; // car: not evaluated, not a distractor
        let trk = vec![k(0, 1, b), k(0, 2, far), k(0, 3, [100.0, 0.0, 10.0, 10.0])];
        let d = SeqData::build(&input(1, gt.clone(), trk.clone()), Preproc::Mot17).unwrap();
        assert_eq!((d.num_gt_dets(), d.num_trk_dets()), (0, 2));
        let none = SeqData::build(&input(1, gt, trk), Preproc::None).unwrap();
        assert_eq!((none.num_gt_dets(), none.num_trk_dets()), (2, 3));
    }

    #[test]
    fn input_errors_name_file_and_frame() {
        let dup = input(2, vec![g(1, 5, [0.0; 4]), g(1, 5, [1.0; 4])], vec![]);
        let e = SeqData::build(&dup, Preproc::None).unwrap_err().to_string();
        assert_eq!(
            e,
            "gt.txt: frame 2: ground truth id 5 appears twice in this frame"
        );
        let out = input(2, vec![], vec![k(2, 1, [0.0; 4])]);
        let e = SeqData::build(&out, Preproc::None).unwrap_err().to_string();
        assert!(
            e.starts_with("trk.txt: frame 3: frame outside the sequence (2 frames"),
            "{e}"
        );
        let mut bad = input(
            1,
            vec![g(0, 1, [0.0, 0.0, 1.0, 1.0])],
            vec![k(0, 1, [0.0, 0.0, 1.0, 1.0])],
        );
        bad.gt[0].class = -1;
        let e = SeqData::build(&bad, Preproc::Mot17)
            .unwrap_err()
            .to_string();
        assert!(e.contains("class -1 is not a MOTChallenge class"), "{e}");
    }
}
