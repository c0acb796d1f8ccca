//! `seqLength` decides no allocation: the memory `eval` needs follows the boxes it reads. The
//! allocator counts the bytes live at the peak while one sequence with a handful of boxes is
//! evaluated, with a `seqLength` of 3, 10^7 and 4·10^9.

use std::path::Path;

use omnitrack_data::BBox;
use omnitrack_data::CountingAlloc;
use omnitrack_data::format::mot::{self, GtRow, ResultRow, SeqInfo};
use omnitrack_eval::{Format, Options, evaluate_dirs};

#[global_allocator]
static ALLOCATOR: CountingAlloc = CountingAlloc::new();

/// A sequence of `seq_length` frames with 3 ground-truth and 3 tracker boxes in frames 1–3.
fn write_sequence(root: &Path, seq_length: u32) {
    let bbox = BBox::new(0.0, 0.0, 10.0, 10.0);
    let (mut gt, mut res) = (Vec::new(), Vec::new());
    for frame in 1..=3 {
        let (flag, class, visibility, conf) = (1, 1, 1.0, 1.0);
        gt.push(GtRow {
            frame,
            id: 1,
            bbox,
            flag,
            class,
            visibility,
        });
        res.push(ResultRow {
            frame,
            id: 7,
            bbox,
            conf,
        });
    }
    mot::write_gt(&root.join("gt/s/gt/gt.txt"), &gt).unwrap();
    mot::write_results(&root.join("pred/s.txt"), &res).unwrap();
    let info = SeqInfo {
        seq_length: Some(seq_length),
        ..SeqInfo::default()
    };
    mot::write_seqinfo(&root.join("gt/s/seqinfo.ini"), &info).unwrap();
}

/// The peak of live heap bytes while evaluating `root`, above what was live before.
fn peak_while_evaluating(root: &Path) -> usize {
    let opts = Options {
        format: Format::Mot,
        preproc: None,
        seqs: vec![],
        threads: 1,
    };
    let before = ALLOCATOR.reset_peak();
    let ev = evaluate_dirs(&root.join("gt"), &root.join("pred"), &opts).unwrap();
    let peak = ALLOCATOR.peak() - before;
    let s = ev.sequences[0].1.summary();
    assert_eq!((s.clr_tp, s.clr_fn, s.clr_fp, s.idsw), (3, 0, 0, 0));
    peak
}

#[test]
fn a_huge_seq_length_allocates_nothing_for_its_empty_frames() {
    let dir = tempfile::tempdir().unwrap();
    write_sequence(dir.path(), 3);
    let exact = peak_while_evaluating(dir.path());
    // Plausible (a 4-day video at 30 fps), and past any memory at one byte a frame.
    for seq_length in [10_000_000, 4_000_000_000] {
        write_sequence(dir.path(), seq_length);
        let peak = peak_while_evaluating(dir.path());
        assert!(
            peak < exact + 4096,
            "seqLength 3: {exact} bytes at the peak, seqLength {seq_length}: {peak}"
        );
    }
}
