//! Finding and reading the sequences of a ground-truth root and a result folder, in the
//! MOTChallenge or the JRDB layout, and evaluating them in parallel.

use std::path::{Path, PathBuf};

use omnitrack_data::DataError;
use omnitrack_data::format::{
    jrdb::{self, Occlusion},
    mot,
};
use rayon::prelude::*;

use crate::combine::SequenceResult;
use crate::error::Result;
use crate::report::{COMBINED, Evaluation};
use crate::sequence_data::{GtBox, Preproc, SeqData, SeqInput, Source, TrkBox};

/// Layout of the ground truth and of the result files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// MOTChallenge: `<gt>/<seq>/gt/gt.txt` + `<gt>/<seq>/seqinfo.ini`; results
    /// `<pred>/<seq>.txt` with rows `frame,id,x,y,w,h,conf,…`, frames from 1.
    Mot,
    /// JRDB: `<gt>/labels/labels_2d_stitched/<seq>.json` (or the JSON files directly in
    /// `<gt>`); results `<pred>/<seq>.txt` in the KITTI-like JRDB format, frames from 0.
    Jrdb,
}

impl From<omnitrack_data::dataset::Format> for Format {
    /// The evaluation layout of a data set read in this layout.
    fn from(format: omnitrack_data::dataset::Format) -> Self {
        match format {
            omnitrack_data::dataset::Format::Mot => Self::Mot,
            omnitrack_data::dataset::Format::Jrdb => Self::Jrdb,
        }
    }
}

/// What to evaluate and how.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// File layout.
    pub format: Format,
    /// MOTChallenge preprocessing; `None` chooses per sequence: MOT17 for MOT16/17/20-style
    /// ground truth, none for MOT15/TUD-style files (see `auto_preproc`). JRDB
    /// ground truth is always filtered as the JRDB toolkit does (pedestrians, not fully
    /// occluded).
    pub preproc: Option<Preproc>,
    /// Evaluate only these sequences (all when empty).
    pub seqs: Vec<String>,
    /// Worker threads (at least 1).
    pub threads: usize,
}

/// One sequence to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Sequence name.
    pub name: String,
    /// Ground-truth file (`gt.txt` or the labels JSON).
    pub gt: PathBuf,
    /// The sequence folder (MOT) or the stitched image folder (JRDB, may be absent).
    pub info: PathBuf,
    /// Result file (may be absent: no output for this sequence).
    pub pred: PathBuf,
}

impl Job {
    /// Whether the result file exists; without one the sequence scores as an empty tracker
    /// output.
    pub fn has_results(&self) -> bool {
        self.pred.exists()
    }
}

/// Evaluates every sequence of `gt_root` against the results in `pred_dir`.
pub fn evaluate_dirs(gt_root: &Path, pred_dir: &Path, opts: &Options) -> Result<Evaluation> {
    evaluate_jobs(&discover(gt_root, pred_dir, opts)?, opts)
}

/// Evaluates the sequences [`discover`] found, on `opts.threads` threads; a job without a
/// result file scores as an empty tracker output. The first failing job, in job order, gives
/// the error.
pub fn evaluate_jobs(jobs: &[Job], opts: &Options) -> Result<Evaluation> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()?;
    // An indexed parallel iterator collects in job order.
    let results: Vec<Result<SequenceResult>> = pool.install(|| {
        jobs.par_iter()
            .map(|job| {
                let (input, preproc) = load(job, opts)?;
                SequenceResult::evaluate(&SeqData::build(&input, preproc)?)
            })
            .collect()
    });
    let mut sequences = Vec::with_capacity(jobs.len());
    for (job, r) in jobs.iter().zip(results) {
        sequences.push((job.name.clone(), r?));
    }
    Ok(Evaluation::new(sequences))
}

/// Lists the sequences to evaluate and checks the result folder: every `<name>.txt` in it must
/// belong to a ground-truth sequence.
pub fn discover(gt_root: &Path, pred_dir: &Path, opts: &Options) -> Result<Vec<Job>> {
    let all = gt_sequences(gt_root, opts.format)?;
    check_results(pred_dir, &all)?;
    jobs(gt_root, pred_dir, &all, opts)
}

/// Lists the sequences `opts` selects, as [`discover`] does, but leaves alone what else the
/// result folder holds: for a tracker whose output folder also has results of sequences
/// without ground truth.
pub fn discover_selected(gt_root: &Path, pred_dir: &Path, opts: &Options) -> Result<Vec<Job>> {
    let all = gt_sequences(gt_root, opts.format)?;
    jobs(gt_root, pred_dir, &all, opts)
}

/// Every sequence of `gt_root` with its ground-truth file, by name; none is an error.
fn gt_sequences(gt_root: &Path, format: Format) -> Result<Vec<(String, PathBuf)>> {
    let mut all = match format {
        Format::Mot => mot_sequences(gt_root)?,
        Format::Jrdb => jrdb_sequences(gt_root)?,
    };
    all.sort();
    if all.is_empty() {
        let want = match format {
            Format::Mot => "<seq>/gt/gt.txt",
            Format::Jrdb => "labels/labels_2d_stitched/<seq>.json",
        };
        return Err(
            DataError::invalid(gt_root, format!("no sequences found (expected {want})")).into(),
        );
    }
    Ok(all)
}

/// The jobs of the sequences `opts` selects out of `all`.
fn jobs(
    gt_root: &Path,
    pred_dir: &Path,
    all: &[(String, PathBuf)],
    opts: &Options,
) -> Result<Vec<Job>> {
    let mut names: Vec<String> = if opts.seqs.is_empty() {
        all.iter().map(|(n, _)| n.clone()).collect()
    } else {
        opts.seqs.clone()
    };
    names.dedup();
    names
        .into_iter()
        .map(|name| {
            let Some((_, gt)) = all.iter().find(|(n, _)| *n == name) else {
                return Err(DataError::invalid(
                    gt_root,
                    format!("no ground truth for sequence `{name}`"),
                )
                .into());
            };
            if name == COMBINED {
                return Err(DataError::invalid(
                    gt,
                    format!("a sequence may not be called `{COMBINED}`"),
                )
                .into());
            }
            let info = match opts.format {
                Format::Mot => gt_root.join(&name),
                Format::Jrdb => gt_root.join("images").join("image_stitched").join(&name),
            };
            Ok(Job {
                pred: pred_dir.join(format!("{name}.txt")),
                name,
                gt: gt.clone(),
                info,
            })
        })
        .collect()
}

fn list_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut out = Vec::new();
    for e in entries {
        out.push(e.map_err(|e| DataError::io(dir, e))?.path());
    }
    Ok(out)
}

fn file_name(p: &Path) -> Option<String> {
    p.file_name().and_then(|n| n.to_str()).map(str::to_string)
}

fn stem_with_ext(p: &Path, ext: &str) -> Option<String> {
    (p.extension().and_then(|e| e.to_str()) == Some(ext) && p.is_file())
        .then(|| p.file_stem().and_then(|n| n.to_str()).map(str::to_string))
        .flatten()
}

/// `(name, gt.txt)` of every sub-folder holding `gt/gt.txt`.
fn mot_sequences(root: &Path) -> Result<Vec<(String, PathBuf)>> {
    Ok(list_dir(root)?
        .into_iter()
        .filter_map(|d| Some((file_name(&d)?, d.join("gt").join("gt.txt"))))
        .filter(|(_, gt)| gt.is_file())
        .collect())
}

/// The folder holding the labels JSON files of a JRDB root.
fn jrdb_labels_dir(root: &Path) -> PathBuf {
    let nested = root.join("labels").join("labels_2d_stitched");
    if nested.is_dir() {
        nested
    } else {
        root.to_path_buf()
    }
}

fn jrdb_sequences(root: &Path) -> Result<Vec<(String, PathBuf)>> {
    Ok(list_dir(&jrdb_labels_dir(root))?
        .into_iter()
        .filter_map(|p| Some((stem_with_ext(&p, "json")?, p)))
        .collect())
}

fn check_results(pred_dir: &Path, all: &[(String, PathBuf)]) -> Result<()> {
    let results: Vec<(String, PathBuf)> = list_dir(pred_dir)?
        .into_iter()
        .filter_map(|p| Some((stem_with_ext(&p, "txt")?, p)))
        .collect();
    if results.is_empty() {
        return Err(DataError::invalid(pred_dir, "no result files (<seq>.txt)").into());
    }
    let mut results = results;
    results.sort();
    match results
        .iter()
        .find(|(n, _)| !all.iter().any(|(g, _)| g == n))
    {
        Some((name, path)) => Err(DataError::invalid(
            path,
            format!("result file for unknown sequence `{name}` (no ground truth)"),
        )
        .into()),
        None => Ok(()),
    }
}

/// Reads one sequence; returns the boxes and the preprocessing to apply.
pub(crate) fn load(job: &Job, opts: &Options) -> Result<(SeqInput, Preproc)> {
    match opts.format {
        Format::Mot => load_mot(job, opts.preproc),
        Format::Jrdb => load_jrdb(job),
    }
}

fn text_source(path: &Path, frame_base: u32) -> Source {
    Source {
        path: path.to_path_buf(),
        frame_base,
        text_rows: true,
    }
}

fn load_mot(job: &Job, preproc: Option<Preproc>) -> Result<(SeqInput, Preproc)> {
    let ini = job.info.join("seqinfo.ini");
    if !ini.is_file() {
        return Err(DataError::invalid(
            &ini,
            "missing seqinfo.ini (seqLength gives the number of frames)",
        )
        .into());
    }
    let num_frames = mot::read_seqinfo(&ini)?.require_seq_length(&ini)?;
    let rows = mot::read_gt(&job.gt)?;
    let preproc = preproc.unwrap_or_else(|| auto_preproc(&rows));
    let gt = rows
        .iter()
        .enumerate()
        .map(|(i, r)| GtBox {
            frame: r.frame - 1,
            id: r.id,
            bbox: r.bbox,
            flag: r.flag,
            class: r.class,
            row: i as u32,
        })
        .collect();
    let trk = if job.has_results() {
        let rows = mot::read_results(&job.pred)?;
        rows.iter()
            .enumerate()
            .map(|(i, r)| TrkBox {
                frame: r.frame - 1,
                id: r.id,
                bbox: r.bbox,
                row: i as u32,
            })
            .collect()
    } else {
        Vec::new()
    };
    let input = SeqInput {
        num_frames,
        gt,
        gt_source: text_source(&job.gt, 1),
        trk,
        trk_source: text_source(&job.pred, 1),
    };
    Ok((input, preproc))
}

/// MOT17 preprocessing for MOT16/17/20-style ground truth (every class in 1–13 and every
/// visibility in [0, 1]); none for MOT15/TUD-style files, whose columns 8–10 hold −1 or world
/// coordinates.
pub(crate) fn auto_preproc(rows: &[mot::GtRow]) -> Preproc {
    let mot17_style =
        |r: &mot::GtRow| (1..=13).contains(&r.class) && (0.0..=1.0).contains(&r.visibility);
    if !rows.is_empty() && rows.iter().all(mot17_style) {
        Preproc::Mot17
    } else {
        Preproc::None
    }
}

/// JRDB ground truth as `JRDB2DBox` keeps it: pedestrians with a non-negative id that are not
/// fully occluded; tracker rows: pedestrians with a non-negative id.
fn load_jrdb(job: &Job) -> Result<(SeqInput, Preproc)> {
    let frames = jrdb::read_stitched_labels(&job.gt)?;
    let mut gt = Vec::new();
    let mut row = 0u32;
    for f in &frames {
        for l in &f.labels {
            let keep = l.class.eq_ignore_ascii_case("pedestrian")
                && l.id >= 0
                && l.occlusion != Some(Occlusion::FullyOccluded);
            if keep {
                gt.push(GtBox {
                    frame: f.frame,
                    id: l.id,
                    bbox: l.bbox,
                    flag: 1,
                    class: 1,
                    row,
                });
            }
            row += 1;
        }
    }
    let images = if job.info.is_dir() {
        list_dir(&job.info)?.iter().filter(|p| p.is_file()).count() as u32
    } else {
        0
    };
    let num_frames = frames.last().map_or(0, |f| f.frame + 1).max(images);
    let trk = if job.has_results() {
        let rows = jrdb::read_tracking(&job.pred)?;
        rows.iter()
            .enumerate()
            .filter(|(_, r)| r.is_pedestrian() && r.id >= 0)
            .map(|(i, r)| TrkBox {
                frame: r.frame,
                id: r.id,
                bbox: r.bbox,
                row: i as u32,
            })
            .collect()
    } else {
        Vec::new()
    };
    let gt_source = Source {
        path: job.gt.clone(),
        frame_base: 0,
        text_rows: false,
    };
    Ok((
        SeqInput {
            num_frames,
            gt,
            gt_source,
            trk,
            trk_source: text_source(&job.pred, 0),
        },
        Preproc::None,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnitrack_data::BBox;
    use omnitrack_data::format::jrdb::TrackingRow;
    use omnitrack_data::format::mot::{GtRow, ResultRow, SeqInfo};

    fn opts(format: Format) -> Options {
        Options {
            format,
            preproc: None,
            seqs: vec![],
            threads: 2,
        }
    }

    fn gt_row(frame: u32, id: i64) -> GtRow {
        GtRow {
            frame,
            id,
            bbox: BBox::new(0.0, 0.0, 10.0, 10.0),
            flag: 1,
            class: 1,
            visibility: 1.0,
        }
    }

    fn write_mot_seq(root: &Path, name: &str, len: u32, rows: &[GtRow]) {
        mot::write_gt(&root.join(name).join("gt/gt.txt"), rows).unwrap();
        let info = SeqInfo {
            name: Some(name.into()),
            seq_length: Some(len),
            ..SeqInfo::default()
        };
        mot::write_seqinfo(&root.join(name).join("seqinfo.ini"), &info).unwrap();
    }

    #[test]
    fn mot_layout_with_a_missing_result_file() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mot_seq(&gt, "a", 2, &[gt_row(1, 1), gt_row(2, 1)]);
        write_mot_seq(&gt, "b", 1, &[gt_row(1, 4)]);
        std::fs::create_dir_all(gt.join("seqmaps")).unwrap();
        let res = [ResultRow {
            frame: 1,
            id: 3,
            bbox: BBox::new(0.0, 0.0, 10.0, 10.0),
            conf: 1.0,
        }];
        mot::write_results(&pred.join("a.txt"), &res).unwrap();
        let ev = evaluate_dirs(&gt, &pred, &opts(Format::Mot)).unwrap();
        let names: Vec<&str> = ev.sequences.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["a", "b"]);
        let (a, b) = (ev.sequences[0].1.summary(), ev.sequences[1].1.summary());
        assert_eq!((a.clr_tp, a.clr_fn, b.clr_fn, b.ml), (1, 1, 1, 1));
        assert_eq!(ev.combined.summary().clr_fn, 2);
        let only_b = Options {
            seqs: vec!["b".into()],
            ..opts(Format::Mot)
        };
        assert_eq!(
            evaluate_dirs(&gt, &pred, &only_b).unwrap().sequences.len(),
            1
        );
    }

    #[test]
    fn auto_preproc_tells_mot17_from_mot15_style() {
        let mot17 = [
            gt_row(1, 1),
            GtRow {
                class: 7,
                visibility: 0.2,
                ..gt_row(1, 2)
            },
        ];
        assert_eq!(auto_preproc(&mot17), Preproc::Mot17);
        let tud_campus = [GtRow {
            class: -1,
            visibility: -1.0,
            ..gt_row(1, 1)
        }];
        assert_eq!(auto_preproc(&tud_campus), Preproc::None);
        let tud_stadtmitte = [GtRow {
            class: 4,
            visibility: 5.5016,
            ..gt_row(1, 1)
        }];
        assert_eq!(auto_preproc(&tud_stadtmitte), Preproc::None);
        assert_eq!(auto_preproc(&[]), Preproc::None);
    }

    #[test]
    fn layout_errors_name_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        std::fs::create_dir_all(&gt).unwrap();
        std::fs::create_dir_all(&pred).unwrap();
        let err = |o: &Options| evaluate_dirs(&gt, &pred, o).unwrap_err().to_string();
        assert!(err(&opts(Format::Mot)).contains("no sequences found"));
        write_mot_seq(&gt, "a", 1, &[gt_row(1, 1)]);
        assert!(err(&opts(Format::Mot)).ends_with("pred: no result files (<seq>.txt)"));
        mot::write_results(&pred.join("zz.txt"), &[]).unwrap();
        assert!(err(&opts(Format::Mot)).contains("zz.txt: result file for unknown sequence `zz`"));
        std::fs::remove_file(pred.join("zz.txt")).unwrap();
        mot::write_results(&pred.join("a.txt"), &[]).unwrap();
        let missing = Options {
            seqs: vec!["q".into()],
            ..opts(Format::Mot)
        };
        assert!(err(&missing).contains("no ground truth for sequence `q`"));
        std::fs::write(gt.join("a/seqinfo.ini"), "[Sequence]\nname=a\n").unwrap();
        assert!(err(&opts(Format::Mot)).contains("seqinfo.ini: no seqLength"));
        std::fs::remove_file(gt.join("a/seqinfo.ini")).unwrap();
        assert!(err(&opts(Format::Mot)).contains("missing seqinfo.ini"));
    }

    #[test]
    fn jrdb_layout_drops_fully_occluded_and_shifts_frames() {
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("jrdb/labels/labels_2d_stitched");
        std::fs::create_dir_all(&labels).unwrap();
        let json = r#"{"labels": {
            "000000.jpg": [{"label_id": "pedestrian:1", "box": [0, 0, 10, 10], "attributes": {"occlusion": "Fully_visible"}},
                           {"label_id": "pedestrian:2", "box": [50, 0, 10, 10], "attributes": {"occlusion": "Fully_occluded"}}],
            "000001.jpg": [{"label_id": "pedestrian:1", "box": [0, 0, 10, 10], "attributes": {"occlusion": "Mostly_visible"}}]}}"#;
        std::fs::write(labels.join("seq-x.json"), json).unwrap();
        let b = BBox::new(0.0, 0.0, 10.0, 10.0);
        let mut rows = vec![
            TrackingRow::pedestrian(0, 5, b, 0.9),
            TrackingRow::pedestrian(1, 5, b, 0.9),
        ];
        rows.push(TrackingRow {
            class: "Car".into(),
            ..TrackingRow::pedestrian(1, 6, BBox::new(50.0, 0.0, 10.0, 10.0), 1.0)
        });
        let pred = dir.path().join("pred");
        jrdb::write_tracking(&pred.join("seq-x.txt"), &rows).unwrap();
        let ev = evaluate_dirs(&dir.path().join("jrdb"), &pred, &opts(Format::Jrdb)).unwrap();
        let s = ev.sequences[0].1.summary();
        assert_eq!((s.clr_tp, s.clr_fn, s.clr_fp, s.idsw), (2, 0, 0, 0));
        assert!((s.hota - 1.0).abs() < 1e-12);
        jrdb::write_tracking(
            &pred.join("seq-x.txt"),
            &[TrackingRow::pedestrian(2, 5, b, 1.0)],
        )
        .unwrap();
        let e = evaluate_dirs(&dir.path().join("jrdb"), &pred, &opts(Format::Jrdb))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(
                "seq-x.txt:1: frame 2: frame outside the sequence (2 frames, numbered from 0)"
            ),
            "{e}"
        );
    }
}
