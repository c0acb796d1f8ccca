//! Writing a synthetic sequence in the MOTChallenge layout, its frames rendered in parallel.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use image::RgbImage;
use rayon::prelude::*;

use super::sequence::SynthSequence;
use crate::error::{DataError, Result};
use crate::format::mot::{GtRow, SeqInfo, write_gt, write_seqinfo};

/// JPEG quality of written frames.
const JPEG_QUALITY: u8 = 92;

impl SynthSequence {
    /// Writes the sequence in the MOTChallenge layout under `dir` (`img1/000001.jpg…`,
    /// `gt/gt.txt`, `seqinfo.ini`), rendering frames on all cores. `progress` is called with
    /// the number of frames done so far.
    pub fn write_mot(&self, dir: &Path, progress: &(dyn Fn(usize) + Sync)) -> Result<()> {
        let img_dir = dir.join("img1");
        std::fs::create_dir_all(&img_dir).map_err(|e| DataError::io(&img_dir, e))?;
        let done = AtomicUsize::new(0);
        let per_frame = (0..self.len())
            .into_par_iter()
            .map(|i| {
                let rows = self.write_frame(&img_dir, i)?;
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                Ok(rows)
            })
            .collect::<Result<Vec<_>>>()?;
        let mut rows: Vec<GtRow> = per_frame.into_iter().flatten().collect();
        // Frames come back in order; within a frame the file lists boxes by id.
        rows.sort_by_key(|r| (r.frame, r.id));
        write_gt(&dir.join("gt").join("gt.txt"), &rows)?;
        write_seqinfo(&dir.join("seqinfo.ini"), &self.seqinfo())
    }

    /// Renders frame `i` (0-based) into `img_dir`; returns its ground-truth rows.
    fn write_frame(&self, img_dir: &Path, i: usize) -> Result<Vec<GtRow>> {
        let (image, anns) = self.frame(i)?;
        write_jpeg(&img_dir.join(format!("{:06}.jpg", i + 1)), &image)?;
        let frame = i as u32 + 1;
        Ok(anns
            .iter()
            .map(|a| GtRow {
                frame,
                id: a.id as i64,
                bbox: a.bbox,
                flag: 1,
                class: 1,
                visibility: f64::from(a.visibility),
            })
            .collect())
    }

    fn seqinfo(&self) -> SeqInfo {
        let c = self.config();
        SeqInfo {
            name: Some(self.name().to_string()),
            im_dir: Some("img1".into()),
            frame_rate: Some(c.frame_rate),
            seq_length: Some(self.len() as u32),
            im_width: Some(c.width),
            im_height: Some(c.height),
            im_ext: Some(".jpg".into()),
        }
    }
}

/// Encodes `image` as a JPEG file at `path`.
fn write_jpeg(path: &Path, image: &RgbImage) -> Result<()> {
    let bytes = crate::jpeg::encode(image, JPEG_QUALITY)
        .map_err(|e| DataError::invalid(path, format!("cannot encode JPEG: {e}")))?;
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SynthConfig;

    use crate::synth::config::small_test_config as small;

    /// Every file under `dir`, relative path → bytes.
    fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
        let mut out = std::collections::BTreeMap::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.insert(
                        p.strip_prefix(dir).unwrap().display().to_string(),
                        std::fs::read(&p).unwrap(),
                    );
                }
            }
        }
        out
    }

    #[test]
    fn written_files_are_byte_identical_for_one_seed_and_read_back() {
        let cfg = SynthConfig {
            frames: 12,
            ..small()
        };
        let (a, b, c) = (
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
        );
        let count = AtomicUsize::new(0);
        let progress = |n: usize| {
            count.fetch_max(n, Ordering::Relaxed);
        };
        SynthSequence::new(&cfg, 99, "s")
            .unwrap()
            .write_mot(a.path(), &progress)
            .unwrap();
        assert_eq!(count.load(Ordering::Relaxed), 12);
        SynthSequence::new(&cfg, 99, "s")
            .unwrap()
            .write_mot(b.path(), &|_| {})
            .unwrap();
        SynthSequence::new(&cfg, 100, "s")
            .unwrap()
            .write_mot(c.path(), &|_| {})
            .unwrap();
        let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
        assert_eq!(fa.len(), 12 + 2);
        assert!(fa.contains_key("img1/000012.jpg") && fa.contains_key("gt/gt.txt"));
        assert_eq!(fa, fb, "same seed, same bytes");
        assert_ne!(fa["gt/gt.txt"], fc["gt/gt.txt"]);

        // Round trip: the MOT reader gives back the generator's annotations.
        let s = SynthSequence::new(&cfg, 99, "s").unwrap();
        let read = crate::dataset::mot::read_mot_sequence(
            a.path(),
            &crate::dataset::ReadOptions::default(),
        )
        .unwrap();
        assert!(read.warnings.is_empty());
        assert_eq!(
            (
                read.sequence.width,
                read.sequence.height,
                read.sequence.len()
            ),
            (256, 64, 12)
        );
        for (i, frame) in read.sequence.frames.iter().enumerate() {
            assert_eq!(frame.annotations, s.annotations(i).unwrap(), "frame {i}");
        }
        let decoded = read.sequence.frames[3].image.load().unwrap();
        let rendered = s.frame(3).unwrap().0;
        let mean_abs: f64 = decoded
            .as_raw()
            .iter()
            .zip(rendered.as_raw())
            .map(|(&x, &y)| (f64::from(x) - f64::from(y)).abs())
            .sum::<f64>()
            / rendered.as_raw().len() as f64;
        assert!(
            mean_abs < 6.0,
            "JPEG differs from the render by {mean_abs} on average"
        );
    }
}
