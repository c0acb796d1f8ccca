//! CLEAR MOT metrics (Bernardin & Stiefelhagen, 2008) exactly as TrackEval's
//! `metrics/clear.py` computes them, IoU threshold 0.5.
//!
//! TrackEval quirk kept on purpose: a frame with no ground truth or no tracker boxes is skipped
//! before the matching state is updated, so it neither breaks the continuation bonus nor
//! counts as a gap for Frag.

use crate::assign::Assigner;
use crate::error::Result;
use crate::sequence_data::{EPS, SeqData};

/// IoU threshold of a CLEAR match.
pub(crate) const THRESHOLD: f64 = 0.5;

/// CLEAR results of one sequence or a combination.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clear {
    /// Matched boxes.
    pub tp: u64,
    /// Missed ground-truth boxes.
    pub fn_: u64,
    /// Unmatched tracker boxes.
    pub fp: u64,
    /// Identity switches.
    pub idsw: u64,
    /// Fragmentations.
    pub frag: u64,
    /// Mostly tracked ids (tracked in > 80 % of their frames).
    pub mt: u64,
    /// Partially tracked ids (≥ 20 %, not MT).
    pub pt: u64,
    /// Mostly lost ids.
    pub ml: u64,
    /// Sum of the IoU of the matches.
    pub motp_sum: f64,
    /// MOTA = (TP − FP − IDSW) / max(1, TP + FN); 0 for a sequence without ground truth or
    /// without tracker boxes, as TrackEval reports it.
    pub mota: f64,
    /// MOTP = mean IoU of the matches.
    pub motp: f64,
}

impl Clear {
    /// Evaluates one sequence.
    pub(crate) fn evaluate(data: &SeqData) -> Result<Self> {
        if data.num_trk_dets() == 0 {
            return Ok(Self {
                fn_: data.num_gt_dets() as u64,
                ml: data.num_gt_ids as u64,
                ..Self::default()
            });
        }
        if data.num_gt_dets() == 0 {
            return Ok(Self {
                fp: data.num_trk_dets() as u64,
                ..Self::default()
            });
        }
        let g = data.num_gt_ids;
        let mut res = Self::default();
        let mut present = vec![0u32; g];
        let mut matched = vec![0u32; g];
        let mut frags = vec![0u32; g];
        let mut last_ever: Vec<Option<u32>> = vec![None; g];
        let mut prev_step: Vec<Option<u32>> = vec![None; g];
        let mut step: Vec<(u32, u32, f64)> = Vec::new();
        let mut assigner = Assigner::default();
        for fr in data.frames() {
            let (ng, nt) = (fr.gt.len(), fr.trk.len());
            if ng == 0 {
                res.fp += nt as u64;
                continue;
            }
            if nt == 0 {
                res.fn_ += ng as u64;
                fr.gt.iter().for_each(|&i| present[i as usize] += 1);
                continue;
            }
            let score = |i: usize, j: usize| {
                let s = fr.s(i, j);
                let bonus = if prev_step[fr.gt[i] as usize] == Some(fr.trk[j]) {
                    1000.0
                } else {
                    0.0
                };
                if s < THRESHOLD - EPS { 0.0 } else { bonus + s }
            };
            step.clear();
            assigner.maximise(ng, nt, score, |i, j, sc| {
                if sc > EPS {
                    step.push((fr.gt[i], fr.trk[j], fr.s(i, j)));
                }
            })?;
            for &(gi, kj, s) in &step {
                let gi = gi as usize;
                res.idsw += u64::from(last_ever[gi].is_some_and(|p| p != kj));
                last_ever[gi] = Some(kj);
                matched[gi] += 1;
                res.motp_sum += s;
            }
            fr.gt.iter().for_each(|&i| present[i as usize] += 1);
            for &(gi, _, _) in &step {
                frags[gi as usize] += u32::from(prev_step[gi as usize].is_none());
            }
            prev_step.fill(None);
            for &(gi, kj, _) in &step {
                prev_step[gi as usize] = Some(kj);
            }
            res.tp += step.len() as u64;
            res.fn_ += (ng - step.len()) as u64;
            res.fp += (nt - step.len()) as u64;
        }
        for i in 0..g {
            let ratio = f64::from(matched[i]) / f64::from(present[i].max(1));
            res.mt += u64::from(ratio > 0.8);
            res.pt += u64::from((0.2..=0.8).contains(&ratio));
        }
        res.ml = g as u64 - res.mt - res.pt;
        res.frag = frags
            .iter()
            .filter(|&&f| f > 0)
            .map(|&f| u64::from(f - 1))
            .sum();
        res.finalise();
        Ok(res)
    }

    /// Combines sequences: integer fields and the IoU sum are added, MOTA and MOTP recomputed.
    pub(crate) fn combine(all: &[&Clear]) -> Self {
        let mut res = Self::default();
        for c in all {
            res.tp += c.tp;
            res.fn_ += c.fn_;
            res.fp += c.fp;
            res.idsw += c.idsw;
            res.frag += c.frag;
            res.mt += c.mt;
            res.pt += c.pt;
            res.ml += c.ml;
            res.motp_sum += c.motp_sum;
        }
        res.finalise();
        res
    }

    fn finalise(&mut self) {
        let n = ((self.tp + self.fn_) as f64).max(1.0);
        self.mota = (self.tp as f64 - self.fp as f64 - self.idsw as f64) / n;
        self.motp = self.motp_sum / (self.tp as f64).max(1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence_data::tests::{g, input, k};
    use crate::sequence_data::{Preproc, SeqData};

    const B: [f64; 4] = [0.0, 0.0, 10.0, 10.0];

    fn eval(
        num_frames: u32,
        gt: Vec<crate::sequence_data::GtBox>,
        trk: Vec<crate::sequence_data::TrkBox>,
    ) -> Clear {
        Clear::evaluate(&SeqData::build(&input(num_frames, gt, trk), Preproc::None).unwrap())
            .unwrap()
    }

    fn seq_a() -> Clear {
        eval(
            3,
            (0..3).map(|t| g(t, 1, B)).collect(),
            vec![k(0, 1, B), k(1, 1, B), k(2, 2, B)],
        )
    }

    fn seq_b() -> Clear {
        let trk = vec![
            k(0, 7, [0.0, 0.0, 10.0, 5.0]),
            k(1, 7, B),
            k(1, 8, [100.0, 100.0, 10.0, 10.0]),
        ];
        eval(2, vec![g(0, 1, B), g(1, 1, B)], trk)
    }

    #[test]
    fn seq_a_and_b_hand_values() {
        let a = seq_a();
        assert_eq!(
            (a.tp, a.fp, a.fn_, a.idsw, a.frag, a.mt, a.pt, a.ml),
            (3, 0, 0, 1, 0, 1, 0, 0)
        );
        assert!((a.mota - 2.0 / 3.0).abs() < 1e-12);
        let b = seq_b();
        assert_eq!((b.tp, b.fp, b.fn_, b.idsw), (2, 1, 0, 0));
        assert!((b.mota - 0.5).abs() < 1e-12 && (b.motp - 0.75).abs() < 1e-12);
        let c = Clear::combine(&[&a, &b]);
        assert!((c.mota - 0.6).abs() < 1e-12 && (c.motp - 0.9).abs() < 1e-12);
    }

    #[test]
    fn empty_frame_gap_is_not_a_fragment_but_a_busy_one_is() {
        let gt: Vec<_> = (0..3).map(|t| g(t, 1, B)).collect();
        let quiet = eval(3, gt.clone(), vec![k(0, 1, B), k(2, 1, B)]);
        assert_eq!((quiet.frag, quiet.tp, quiet.fn_), (0, 2, 1));
        let busy = eval(
            3,
            gt,
            vec![k(0, 1, B), k(1, 9, [50.0, 50.0, 5.0, 5.0]), k(2, 1, B)],
        );
        assert_eq!((busy.frag, busy.tp, busy.fp), (1, 2, 1));
    }

    #[test]
    fn continuation_bonus_prefers_the_previous_tracker() {
        // Frame 2: tracker 2 overlaps better, but tracker 1 continues the match: no switch.
        let gt = vec![g(0, 1, B), g(1, 1, B)];
        let trk = vec![
            k(0, 1, B),
            k(1, 1, [0.0, 0.0, 10.0, 8.0]),
            k(1, 2, [0.0, 0.0, 10.0, 9.0]),
        ];
        let c = eval(2, gt, trk);
        assert_eq!((c.idsw, c.tp, c.fp), (0, 2, 1));
        assert!((c.motp_sum - 1.8).abs() < 1e-12);
    }

    #[test]
    fn empty_sequences_report_zero_mota_but_combine_from_counts() {
        let no_trk = eval(2, vec![g(0, 1, B), g(1, 1, B)], vec![]);
        assert_eq!((no_trk.fn_, no_trk.ml, no_trk.mota), (2, 1, 0.0));
        let no_gt = eval(1, vec![], vec![k(0, 1, B)]);
        assert_eq!((no_gt.fp, no_gt.mota), (1, 0.0));
        assert_eq!(Clear::combine(&[&no_gt]).mota, -1.0);
    }
}
