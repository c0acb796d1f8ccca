//! The parsers under test, each with its fixture and valid seed files.

use std::path::Path;

use burn::backend::NdArray;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::record::{FullPrecisionSettings, NamedMpkBytesRecorder, Recorder};
use burn::tensor::backend::Backend;
use omnitrack_data::dataset::ReadOptions;
use omnitrack_data::dataset::mot::read_mot_sequence;
use omnitrack_data::format::jrdb::{self, TrackingRow};
use omnitrack_data::format::mot::{self, GtRow, ResultRow, SeqInfo};
use omnitrack_data::{BBox, sequence};
use omnitrack_eval::{Format, Options};
use omnitrack_infer::ManagerConfig;

use super::{Naming, Target};

/// Every parser: MOTChallenge gt, results and `seqinfo.ini` (alone, and read as a whole data
/// set by the data-set reader and the evaluator), JRDB labels and results, the tracker
/// configuration, a training `state.json`, the JPEG check and the network-record check.
pub fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "mot-gt",
            file: "gt/gt.txt",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![gt_text()],
            parse: |p| mot::read_gt(p).map(drop).map_err(|e| e.to_string()),
        },
        Target {
            name: "mot-results",
            file: "results/seq.txt",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![results_text()],
            parse: |p| mot::read_results(p).map(drop).map_err(|e| e.to_string()),
        },
        Target {
            name: "seqinfo",
            file: "seqinfo/seqinfo.ini",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![seqinfo_text()],
            parse: |p| mot::read_seqinfo(p).map(drop).map_err(|e| e.to_string()),
        },
        Target {
            name: "mot-sequence-gt",
            file: "seq-gt/root/seq/gt/gt.txt",
            names: Naming::Fixture,
            setup: |d| write_sequence(&d.join("seq-gt/root/seq")),
            seeds: || vec![gt_text()],
            parse: |p| read_and_evaluate(&sequence_dir(p, 2)),
        },
        Target {
            name: "mot-sequence-seqinfo",
            file: "seq-info/root/seq/seqinfo.ini",
            names: Naming::Fixture,
            setup: |d| write_sequence(&d.join("seq-info/root/seq")),
            seeds: || vec![seqinfo_text()],
            parse: |p| read_and_evaluate(&sequence_dir(p, 1)),
        },
        Target {
            name: "jrdb-labels",
            file: "jrdb-labels/seq.json",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![jrdb_labels_text()],
            parse: |p| {
                jrdb::read_stitched_labels(p)
                    .map(drop)
                    .map_err(|e| e.to_string())
            },
        },
        Target {
            name: "jrdb-results",
            file: "jrdb-results/seq.txt",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![jrdb_results_text()],
            parse: |p| jrdb::read_tracking(p).map(drop).map_err(|e| e.to_string()),
        },
        Target {
            name: "tracker-config",
            file: "tracker/config.json",
            names: Naming::File,
            setup: |_| {},
            seeds: || {
                let full = serde_json::to_vec_pretty(&ManagerConfig::default()).unwrap_or_default();
                vec![
                    full,
                    br#"{"tbd": {"new_track_thresh": 0.8}, "max_tracklets": 50}"#.to_vec(),
                ]
            },
            parse: |p| {
                ManagerConfig::from_json_file(p)
                    .map(drop)
                    .map_err(|e| e.to_string())
            },
        },
        Target {
            name: "state-json",
            file: "state/state.json",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![include_bytes!("../../../checkpoints/small-synth/state.json").to_vec()],
            parse: |p| {
                omnitrack_train::checkpoint::read_state(p)
                    .map(drop)
                    .map_err(|e| e.to_string())
            },
        },
        Target {
            name: "jpeg",
            file: "jpeg/000001.jpg",
            names: Naming::File,
            setup: |_| {},
            seeds: || vec![jpeg_bytes()],
            parse: |p| sequence::load_rgb(p).map(drop).map_err(|e| e.to_string()),
        },
        Target {
            name: "network-record",
            file: "record/model.mpk",
            names: Naming::Nothing,
            setup: |_| {},
            seeds: || vec![record_bytes(2), record_bytes(3)],
            parse: |p| {
                let bytes = std::fs::read(p).map_err(|e| e.to_string())?;
                omnitrack_model::check_record_fits(&tiny(2), &bytes).map_err(|e| e.to_string())
            },
        },
    ]
}

fn gt_rows() -> Vec<GtRow> {
    (1..=2)
        .flat_map(|frame| {
            (1..=3).map(move |id| GtRow {
                frame,
                id,
                bbox: BBox::new(f64::from(id as u8) * 2.5, 0.5, 2.0, 3.0),
                flag: 1,
                class: 1,
                visibility: 0.75,
            })
        })
        .collect()
}

fn gt_text() -> Vec<u8> {
    mot::format_gt(&gt_rows()).into_bytes()
}

fn results_text() -> Vec<u8> {
    let rows: Vec<ResultRow> = gt_rows()
        .iter()
        .map(|r| ResultRow {
            frame: r.frame,
            id: r.id + 10,
            bbox: r.bbox,
            conf: 0.9,
        })
        .collect();
    mot::format_results(&rows).into_bytes()
}

/// Frames 1 and 2 of 8×4 PNG images.
fn seqinfo_text() -> Vec<u8> {
    let info = SeqInfo {
        name: Some("seq".into()),
        im_dir: Some("img1".into()),
        frame_rate: Some(10.0),
        seq_length: Some(2),
        im_width: Some(8),
        im_height: Some(4),
        im_ext: Some(".png".into()),
    };
    mot::format_seqinfo(&info).into_bytes()
}

fn jrdb_labels_text() -> Vec<u8> {
    br#"{"labels": {
  "000000.jpg": [{"label_id": "pedestrian:1", "box": [0, 0, 10, 10], "attributes": {"occlusion": "Fully_visible", "no_eval": false}},
                 {"label_id": "pedestrian:2", "box": [3750, 5, 20, 10], "attributes": {"occlusion": "Severely_occluded"}}],
  "000001.jpg": [{"label_id": "pedestrian:1", "box": [1.5, 0, 10, 10.25]}]
}}"#
    .to_vec()
}

fn jrdb_results_text() -> Vec<u8> {
    let b = BBox::new(1.0, 2.0, 10.0, 20.0);
    let rows = [
        TrackingRow::pedestrian(0, 1, b, 0.9),
        TrackingRow::pedestrian(1, 1, b, 0.8),
        TrackingRow::pedestrian(1, 2, BBox::new(3755.0, 0.0, 10.0, 5.0), 1.0),
    ];
    jrdb::format_tracking(&rows).into_bytes()
}

fn jpeg_bytes() -> Vec<u8> {
    let image = image::RgbImage::from_fn(16, 8, |x, y| image::Rgb([16 * x as u8, 32 * y as u8, 7]));
    let mut out = std::io::Cursor::new(Vec::new());
    // Encoding a small image into memory cannot fail.
    let _ = image.write_to(&mut out, image::ImageFormat::Jpeg);
    out.into_inner()
}

/// A small network with a list of layers and an optional one, the shapes a record check
/// compares.
#[derive(Module, Debug)]
struct Tiny<B: Backend> {
    layers: Vec<Linear<B>>,
    head: Option<Linear<B>>,
}

fn tiny(layers: usize) -> Tiny<NdArray> {
    let device = Default::default();
    Tiny {
        layers: (0..layers)
            .map(|_| LinearConfig::new(3, 3).init(&device))
            .collect(),
        head: Some(LinearConfig::new(3, 2).with_bias(false).init(&device)),
    }
}

fn record_bytes(layers: usize) -> Vec<u8> {
    NamedMpkBytesRecorder::<FullPrecisionSettings>::default()
        .record(tiny(layers).into_record(), ())
        .unwrap_or_default()
}

/// The sequence folder `levels` above `file`.
fn sequence_dir(file: &Path, levels: usize) -> std::path::PathBuf {
    file.ancestors().nth(levels).unwrap_or(file).to_path_buf()
}

/// A MOTChallenge sequence folder `dir` of two 8×4 frames, its ground truth, and tracker
/// results for it in `dir/pred`.
fn write_sequence(dir: &Path) {
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        if let Some(parent) = path.parent() {
            let _ = std::fs::create_dir_all(parent);
        }
        let _ = std::fs::write(path, bytes);
    };
    write("seqinfo.ini", &seqinfo_text());
    write("gt/gt.txt", &gt_text());
    write("pred/seq.txt", &results_text());
    for frame in 1..=2u8 {
        let image = image::RgbImage::from_pixel(8, 4, image::Rgb([frame, 0, 0]));
        let mut png = std::io::Cursor::new(Vec::new());
        let _ = image.write_to(&mut png, image::ImageFormat::Png);
        write(&format!("img1/{frame:06}.png"), &png.into_inner());
    }
}

/// Reads the sequence folder `dir` as `data check`, `infer` and `train` do (strictly and
/// skipping bad frames) and evaluates its results against its ground truth as `eval` does.
fn read_and_evaluate(dir: &Path) -> Result<(), String> {
    for skip_bad_frames in [false, true] {
        let options = ReadOptions {
            skip_bad_frames,
            ..ReadOptions::default()
        };
        read_mot_sequence(dir, &options).map_err(|e| e.to_string())?;
    }
    let options = Options {
        format: Format::Mot,
        preproc: None,
        seqs: vec![],
        threads: 1,
    };
    let root = dir.parent().unwrap_or(dir);
    omnitrack_eval::evaluate_dirs(root, &dir.join("pred"), &options)
        .map(drop)
        .map_err(|e| e.to_string())
}
