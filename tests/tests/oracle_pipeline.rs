//! Synthetic panoramas → Tracklet Management (TBD branch, fed with noisy ground-truth
//! detections) → MOTChallenge result files → `eval`. Checks that the crates agree on formats
//! and conventions (1-based frames, boxes past the seam, ids) and that tracking clean
//! detections through the seam gives a high score.

use std::path::Path;

use omnitrack_data::BBox;
use omnitrack_data::format::mot::{ResultRow, write_results};
use omnitrack_data::synth::{StyleChoice, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_eval::{Format, Options, evaluate_dirs};
use omnitrack_infer::{Detection, FrameOutputs, ManagerConfig, Mode, TrackletManager};

const FRAMES: usize = 60;
const SEQUENCES: u32 = 2;

/// The classic world, whose people walk alone: the thresholds below were set on it, and the
/// varied worlds' pairs walking side by side are a harder scene for the same detections.
fn synth_config() -> SynthConfig {
    SynthConfig {
        frames: FRAMES,
        style: StyleChoice::Classic,
        ..SynthConfig::default()
    }
}

fn write_ground_truth(root: &Path) -> Vec<SynthSequence> {
    (0..SEQUENCES)
        .map(|i| {
            let seq = SynthSequence::for_split(&synth_config(), 7, SynthSplit::Test, i).unwrap();
            seq.write_mot(&root.join(seq.name()), &|_| {}).unwrap();
            seq
        })
        .collect()
}

fn options() -> Options {
    Options {
        format: Format::Mot,
        preproc: None,
        seqs: Vec::new(),
        threads: 1,
    }
}

/// A deterministic ±1.5 px jitter, so detections are not exact copies of the ground truth.
fn jitter(bbox: BBox, k: u64) -> BBox {
    let j = |s: u64| ((k.wrapping_mul(2654435761).wrapping_add(s) % 7) as f64 - 3.0) * 0.5;
    BBox::new(bbox.x + j(1), bbox.y + j(2), bbox.w + j(3), bbox.h + j(4))
}

/// Tracks every sequence with the TBD branch on jittered ground-truth boxes.
fn track(seqs: &[SynthSequence], out: &Path) {
    for seq in seqs {
        let width = f64::from(seq.config().width);
        let mut manager = TrackletManager::new(ManagerConfig::default(), Mode::Tbd, width).unwrap();
        let mut rows = Vec::new();
        for frame in 0..seq.len() {
            let candidates = seq
                .annotations(frame)
                .unwrap()
                .iter()
                .filter(|a| a.visibility >= 0.5)
                .map(|a| {
                    Detection::new(jitter(a.bbox, a.id * 1000 + frame as u64), 0.9, Vec::new())
                })
                .collect();
            // The TBD branch reads the FlexiTrack outputs too; scored 0 they carry no evidence.
            let track_outputs = manager
                .live_tracklets()
                .iter()
                .map(|t| Detection::new(t.anchor, 0.0, Vec::new()))
                .collect();
            let result = manager
                .step(FrameOutputs::new(track_outputs, candidates))
                .unwrap();
            rows.extend(result.tracks.iter().map(|t| ResultRow {
                frame: frame as u32 + 1,
                id: t.id as i64,
                bbox: t.bbox,
                conf: t.score,
            }));
        }
        write_results(&out.join(format!("{}.txt", seq.name())), &rows).unwrap();
    }
}

#[test]
fn ground_truth_scores_perfectly_against_itself() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    let seqs = write_ground_truth(&gt);
    for seq in &seqs {
        let rows: Vec<ResultRow> = (0..seq.len())
            .flat_map(|f| {
                seq.annotations(f)
                    .unwrap()
                    .into_iter()
                    .map(move |a| ResultRow {
                        frame: f as u32 + 1,
                        id: a.id as i64,
                        bbox: a.bbox,
                        conf: 1.0,
                    })
            })
            .collect();
        write_results(&pred.join(format!("{}.txt", seq.name())), &rows).unwrap();
    }
    let summary = evaluate_dirs(&gt, &pred, &options())
        .unwrap()
        .combined
        .summary();
    assert!(summary.clr_tp > 0);
    assert_eq!(summary.hota, 1.0);
    assert_eq!(summary.mota, 1.0);
    assert_eq!(summary.idf1, 1.0);
    assert_eq!(summary.idsw, 0);
    assert!(summary.ospa.abs() < 1e-12);
}

#[test]
fn tracking_clean_detections_scores_high() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    let seqs = write_ground_truth(&gt);
    track(&seqs, &pred);
    let eval = evaluate_dirs(&gt, &pred, &options()).unwrap();
    assert_eq!(eval.sequences.len(), SEQUENCES as usize);
    let s = eval.combined.summary();
    println!("{}", eval.table());
    // Detections miss only the boxes under half visible, so detection recall stays high and
    // nearly every identity survives occlusions and the seam.
    assert!(s.hota > 0.7, "HOTA {}", s.hota);
    assert!(s.ass_a > 0.75, "AssA {}", s.ass_a);
    assert!(s.idf1 > 0.9, "IDF1 {}", s.idf1);
    assert!(s.mota > 0.85, "MOTA {}", s.mota);
    let precision = s.clr_tp as f64 / (s.clr_tp + s.clr_fp) as f64;
    assert!(precision > 0.95, "CLEAR precision {precision}");
}
