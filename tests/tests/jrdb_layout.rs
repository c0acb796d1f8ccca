//! The same synthetic sequences in the MOTChallenge layout and in the JRDB layout (stitched
//! images named from 0, `labels_2d_stitched` JSON), read by `data`, tracked by `infer`'s
//! pipeline, written in each layout's result format and scored by `eval`, give the same
//! metrics: the readers, the writers and the two evaluation paths agree on frames, boxes and
//! identities.

use std::path::Path;

use omnitrack_data::dataset::jrdb::{image_dir, label_path, write_stitched_labels};
use omnitrack_data::dataset::split::read_dataset;
use omnitrack_data::dataset::{Format, ReadOptions};
use omnitrack_data::format::jrdb::{StitchedFrame, StitchedLabel};
use omnitrack_data::sequence::Sequence;
use omnitrack_data::synth::{SynthConfig, SynthSequence, SynthSplit};
use omnitrack_eval::{Options, Summary, evaluate_dirs};
use omnitrack_infer::{GroundTruthModel, Mode, TrackOptions, track_dataset};

const FRAMES: usize = 30;
const SEQUENCES: u32 = 2;

/// Writes the sequences in the MOTChallenge layout under `root`.
fn write_mot(root: &Path) {
    let config = SynthConfig {
        frames: FRAMES,
        ..SynthConfig::default()
    };
    for i in 0..SEQUENCES {
        let seq = SynthSequence::for_split(&config, 11, SynthSplit::Test, i).unwrap();
        seq.write_mot(&root.join(seq.name()), &|_| {}).unwrap();
    }
}

/// Writes `sequences` (read from the MOTChallenge layout) again in the JRDB layout under `root`:
/// frame n's image becomes `{n-1:06}.jpg`, every box a fully visible pedestrian.
fn write_jrdb(root: &Path, sequences: &[Sequence]) {
    for seq in sequences {
        let dir = image_dir(root, &seq.name);
        std::fs::create_dir_all(&dir).unwrap();
        let frames: Vec<StitchedFrame> = seq
            .frames
            .iter()
            .map(|f| {
                let image = format!("{:06}.jpg", f.number - 1);
                std::fs::copy(f.image.path().unwrap(), dir.join(&image)).unwrap();
                let labels = f
                    .annotations
                    .iter()
                    .map(|a| StitchedLabel {
                        class: "pedestrian".into(),
                        id: a.id as i64,
                        bbox: a.bbox,
                        occlusion: None,
                        no_eval: false,
                    })
                    .collect();
                StitchedFrame {
                    frame: f.number - 1,
                    image,
                    labels,
                }
            })
            .collect();
        write_stitched_labels(&label_path(root, &seq.name), &frames).unwrap();
    }
}

fn read(root: &Path, format: Format) -> Vec<Sequence> {
    let loaded = read_dataset(root, format, None, &ReadOptions::default()).unwrap();
    loaded.into_iter().map(|l| l.sequence).collect()
}

/// Tracks `sequences` with jittered ground truth, writes the results in `format` to `out` and
/// scores them against `root`.
fn track_and_score(root: &Path, sequences: &[Sequence], format: Format, out: &Path) -> Summary {
    let mut model = GroundTruthModel::new(sequences, 0.05);
    let options = TrackOptions::new(Mode::Ensemble);
    let written = track_dataset(
        &mut model,
        sequences,
        &options,
        out,
        format,
        &mut |_| Ok(()),
    );
    assert_eq!(written.unwrap().len(), SEQUENCES as usize);
    let options = Options {
        format: format.into(),
        preproc: None,
        seqs: Vec::new(),
        threads: 1,
    };
    evaluate_dirs(root, out, &options)
        .unwrap()
        .combined
        .summary()
}

#[test]
fn both_layouts_track_and_score_alike() {
    let dir = tempfile::tempdir().unwrap();
    let (mot, jrdb) = (dir.path().join("mot"), dir.path().join("jrdb"));
    write_mot(&mot);
    let mot_sequences = read(&mot, Format::Mot);
    write_jrdb(&jrdb, &mot_sequences);
    let jrdb_sequences = read(&jrdb, Format::Jrdb);
    for (m, j) in mot_sequences.iter().zip(&jrdb_sequences) {
        assert_eq!((&m.name, m.len(), m.width), (&j.name, j.len(), j.width));
        assert_eq!(m.annotation_count(), j.annotation_count());
        assert_eq!(j.frames[0].number, 0, "JRDB frames are numbered from 0");
    }

    let from_mot = track_and_score(&mot, &mot_sequences, Format::Mot, &dir.path().join("a"));
    let from_jrdb = track_and_score(&jrdb, &jrdb_sequences, Format::Jrdb, &dir.path().join("b"));
    assert!(from_mot.clr_tp > 0 && from_mot.hota > 0.5, "{from_mot:?}");
    let pairs = [
        (from_mot.hota, from_jrdb.hota),
        (from_mot.ass_a, from_jrdb.ass_a),
        (from_mot.mota, from_jrdb.mota),
        (from_mot.idf1, from_jrdb.idf1),
        (from_mot.ospa, from_jrdb.ospa),
    ];
    for (a, b) in pairs {
        assert!((a - b).abs() < 1e-9, "{from_mot:?}\n{from_jrdb:?}");
    }
    assert_eq!(
        (from_mot.clr_tp, from_mot.clr_fp, from_mot.idsw),
        (from_jrdb.clr_tp, from_jrdb.clr_fp, from_jrdb.idsw)
    );
    // The JRDB result rows are numbered from 0, as the toolkit reads them.
    let rows = std::fs::read_to_string(dir.path().join("b/synth-test-0000.txt")).unwrap();
    assert!(rows.lines().next().unwrap().starts_with("0 "), "{rows}");
}
