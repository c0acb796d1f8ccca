//! Result files: MOTChallenge `<seq>.txt` (`frame,id,x,y,w,h,conf,-1,-1,-1`) or the KITTI-like
//! JRDB submission format, written atomically ([`write_atomic`]) so that an interrupted run
//! never leaves a half file behind.

use std::path::{Path, PathBuf};

use omnitrack_data::dataset::Format;
use omnitrack_data::durable::{self, write_atomic};
use omnitrack_data::format::jrdb::{self, TrackingRow};
use omnitrack_data::format::mot::{self, ResultRow};

use crate::error::Result;

/// The result rows as the text of a `<seq>.txt` file in `format`. JRDB rows are pedestrians
/// (the class JRDB evaluates) with the frame numbers as given, which the JRDB reader keeps
/// 0-based.
pub(crate) fn format_rows(rows: &[ResultRow], format: Format) -> String {
    match format {
        Format::Mot => mot::format_results(rows),
        Format::Jrdb => {
            let rows: Vec<TrackingRow> = rows
                .iter()
                .map(|r| TrackingRow::pedestrian(r.frame, r.id, r.bbox, r.conf))
                .collect();
            jrdb::format_tracking(&rows)
        }
    }
}

/// The result file of sequence `name` under `out_dir`.
pub(crate) fn result_path(out_dir: &Path, name: &str) -> PathBuf {
    out_dir.join(format!("{name}.txt"))
}

/// Writes the results of sequence `name` to `<out_dir>/<name>.txt` atomically; returns the path.
pub fn write_sequence(
    out_dir: &Path,
    name: &str,
    rows: &[ResultRow],
    format: Format,
) -> Result<PathBuf> {
    let path = result_path(out_dir, name);
    write_atomic(&path, format_rows(rows, format).as_bytes())?;
    Ok(path)
}

/// Creates the output folder `dir` and proves it writable by writing and removing a probe
/// file, so that a read-only folder stops a run before anything is tracked rather than when
/// the first result file is written.
pub fn prepare_out_dir(dir: &Path) -> Result<()> {
    Ok(durable::check_writable(dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnitrack_data::BBox;

    fn rows() -> Vec<ResultRow> {
        vec![
            ResultRow {
                frame: 1,
                id: 3,
                bbox: BBox::new(10.0, 20.0, 30.0, 40.0),
                conf: 0.9,
            },
            ResultRow {
                frame: 2,
                id: 4,
                bbox: BBox::new(500.5, 1.0, 2.0, 3.0),
                conf: 0.25,
            },
        ]
    }

    #[test]
    fn mot_rows_read_back_identically() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_sequence(dir.path(), "seq-a", &rows(), Format::Mot).unwrap();
        assert_eq!(path, dir.path().join("seq-a.txt"));
        assert_eq!(mot::read_results(&path).unwrap(), rows());
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn jrdb_rows_are_pedestrians_with_scores() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_sequence(dir.path(), "seq-b", &rows(), Format::Jrdb).unwrap();
        let back = jrdb::read_tracking(&path).unwrap();
        assert_eq!(back.len(), 2);
        assert!(back.iter().all(TrackingRow::is_pedestrian));
        assert_eq!((back[1].frame, back[1].id), (2, 4));
        assert_eq!(back[1].bbox, BBox::new(500.5, 1.0, 2.0, 3.0));
        assert!((back[1].score - 0.25).abs() < 1e-12);
    }
}
