//! A MOTChallenge-layout sequence folder with its images: `seqinfo.ini`, the image folder and
//! extension it names (`imDir`, `imExt`; `img1` and `.jpg` when absent), and `gt/gt.txt`.
//! This is how MOT17/20, DanceTrack, QuadTrack, BipTrack and the synthetic data are read.
//!
//! Images are matched to frames by the number in their file name (`000001.jpg` is frame 1; a
//! folder numbered from 0 is shifted by one); a folder whose names are not numbers is taken in
//! sorted order. Frame rate 30 is assumed when `seqinfo.ini` has none.
//!
//! As in TrackEval, `seqLength` gives the frames `1..=seqLength`; a frame without its image is a
//! missing image (an error, or skipped and counted with `skip_bad_frames`), so a `seqLength`
//! beyond the last image is refused naming the field. Memory follows the images and boxes that
//! exist, never `seqLength` alone.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use super::{Guard, Loaded, ReadOptions, Warnings};
use crate::error::{DataError, Result};
use crate::format::mot::{GtRow, parse_gt, read_seqinfo};
use crate::sequence::{Annotation, Frame, ImageSource, Sequence};
use crate::text::read_text;

/// Frame rate assumed when `seqinfo.ini` has no `frameRate`.
pub(crate) const DEFAULT_FRAME_RATE: f64 = 30.0;

/// Reads the sequence folder `dir`.
pub fn read_mot_sequence(dir: &Path, options: &ReadOptions) -> Result<Loaded> {
    let info_path = dir.join("seqinfo.ini");
    let info = read_seqinfo(&info_path)?;
    let length = info.require_seq_length(&info_path)?;
    if length == 0 {
        return Err(DataError::invalid(
            &info_path,
            "seqLength is 0: the sequence has no frames",
        ));
    }
    let name = info.name.clone().unwrap_or_else(|| folder_name(dir));
    let image_dir = dir.join(info.image_dir());
    let images = frame_images(&image_dir, info.image_ext(), length)?;
    let mut warnings = Warnings::default();
    let mut guard = Guard::new(options, &mut warnings);
    let gt_path = dir.join("gt").join("gt.txt");
    let mut annotations = read_annotations(&gt_path, length, options, &mut guard)?;
    let (width, height) = match (info.im_width, info.im_height) {
        (Some(w), Some(h)) if w > 0 && h > 0 => (w, h),
        _ => first_image_size(&images, options.skip_bad_frames, &info_path)?,
    };
    let frame_rate = info
        .frame_rate
        .filter(|r| *r > 0.0)
        .unwrap_or(DEFAULT_FRAME_RATE);
    let missing = |number: u32| {
        let expected = image_dir.join(format!("{number:06}{}", info.image_ext()));
        DataError::invalid(&expected, format!("missing image of frame {number}"))
    };
    let last = images.last().map_or(0, |(n, _)| *n);
    let mut frames = Vec::with_capacity(images.len());
    let mut next = 1;
    for (number, path) in images {
        if number > next {
            guard.bad_run(missing(next), u64::from(number - next))?;
        }
        next = number + 1;
        frames.push(Frame {
            number,
            timestamp: f64::from(number - 1) / frame_rate,
            image: ImageSource::Path(path),
            annotations: annotations.remove(&number).unwrap_or_default(),
        });
    }
    if last < length {
        let m = if last == 0 {
            format!("seqLength {length}, but no frame of 1 to {length} has an image")
        } else {
            format!(
                "seqLength {length} is beyond the last image (frame {last}): frames {} to {length} have none",
                last + 1
            )
        };
        guard.bad_run(DataError::invalid(&info_path, m), u64::from(length - last))?;
    }
    let sequence = Sequence {
        name,
        width,
        height,
        frame_rate,
        frames,
    };
    sequence.validate(dir)?;
    Ok(Loaded { sequence, warnings })
}

/// The last component of `dir`, as the sequence name when `seqinfo.ini` has none.
pub(crate) fn folder_name(dir: &Path) -> String {
    dir.file_name().map_or_else(
        || dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The frame number and image of each frame of `1..=length` that has one, in frame order.
fn frame_images(dir: &Path, ext: &str, length: u32) -> Result<Vec<(u32, PathBuf)>> {
    let ext = ext.trim_start_matches('.').to_ascii_lowercase();
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| DataError::io(dir, e))?.path();
        let matches = path
            .extension()
            .is_some_and(|e| e.to_string_lossy().to_ascii_lowercase() == ext);
        if matches && path.is_file() {
            files.push(path);
        }
    }
    if files.is_empty() {
        return Err(DataError::invalid(
            dir,
            format!("no .{ext} images: the sequence has no frames"),
        ));
    }
    let numbers: Option<Vec<u64>> = files
        .iter()
        .map(|p| {
            p.file_stem()
                .and_then(|s| s.to_str())
                .and_then(|s| s.parse().ok())
        })
        .collect();
    match numbers {
        Some(numbers) => {
            let base = u64::from(numbers.iter().min() == Some(&0));
            let mut numbered: Vec<(u32, PathBuf)> = files
                .into_iter()
                .zip(numbers)
                .filter_map(|(path, n)| {
                    let frame = u32::try_from(n.checked_add(base)?).ok()?;
                    (1..=length).contains(&frame).then_some((frame, path))
                })
                .collect();
            numbered.sort_by_key(|(n, _)| *n);
            // `1.jpg` and `000001.jpg` are one frame.
            numbered.dedup_by_key(|(n, _)| *n);
            Ok(numbered)
        }
        None => {
            files.sort();
            if files.len() != length as usize {
                let m = format!("{} .{ext} images but seqLength is {length}", files.len());
                return Err(DataError::invalid(dir, m));
            }
            Ok((1..).zip(files).collect())
        }
    }
}

/// The size of the first image, or when skipping bad frames of the first readable one (the
/// unreadable ones are counted when they are loaded).
fn first_image_size(
    images: &[(u32, PathBuf)],
    skip_bad_frames: bool,
    info_path: &Path,
) -> Result<(u32, u32)> {
    let mut first_error = None;
    for (_, path) in images {
        match image::image_dimensions(path) {
            Ok(size) => return Ok(size),
            Err(e) => {
                let e = DataError::invalid(path, format!("cannot read image size: {e}"));
                if !skip_bad_frames {
                    return Err(e);
                }
                first_error.get_or_insert(e);
            }
        }
    }
    Err(first_error
        .unwrap_or_else(|| DataError::invalid(info_path, "no image to take the size from")))
}

/// Ground truth by frame number (frames without any left out). A missing `gt.txt` gives no
/// boxes unless labels are required.
fn read_annotations(
    path: &Path,
    length: u32,
    options: &ReadOptions,
    guard: &mut Guard,
) -> Result<BTreeMap<u32, Vec<Annotation>>> {
    let mut per_frame = BTreeMap::<u32, Vec<Annotation>>::new();
    let text = match read_text(path) {
        Ok(text) => text,
        Err(DataError::Io { error, .. })
            if error.kind() == std::io::ErrorKind::NotFound && !options.require_labels =>
        {
            return Ok(per_frame);
        }
        Err(e) => return Err(e),
    };
    let mut seen = HashSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match gt_line(line, path, i + 1, length) {
            Ok(Some((row, _))) if !options.keep_ignored && row.flag == 0 => {}
            Ok(Some((row, _)))
                if options
                    .classes
                    .as_ref()
                    .is_some_and(|c| !c.contains(&row.class)) => {}
            Ok(Some((row, ann))) => {
                if seen.insert((row.frame, ann.id)) {
                    per_frame.entry(row.frame).or_default().push(ann);
                } else {
                    let m = format!("id {} appears twice in frame {}", ann.id, row.frame);
                    guard.bad(DataError::parse(path, i + 1, m))?;
                }
            }
            Ok(None) => {}
            Err(e) => guard.bad(e)?,
        }
    }
    Ok(per_frame)
}

/// One ground-truth line: the row and its annotation, checked against the sequence length.
fn gt_line(
    line: &str,
    path: &Path,
    number: usize,
    length: u32,
) -> Result<Option<(GtRow, Annotation)>> {
    let rows = parse_gt(line, path).map_err(|e| match e {
        DataError::Parse { message, .. } => DataError::parse(path, number, message),
        other => other,
    })?;
    let Some(row) = rows.into_iter().next() else {
        return Ok(None);
    };
    let bad = |m: String| Err(DataError::parse(path, number, m));
    if row.frame > length {
        return bad(format!(
            "frame {} outside the sequence's {length} frames (seqLength)",
            row.frame
        ));
    }
    if row.bbox.w <= 0.0 || row.bbox.h <= 0.0 {
        return bad(format!(
            "box has non-positive size {}×{}",
            row.bbox.w, row.bbox.h
        ));
    }
    let Ok(id) = u64::try_from(row.id) else {
        return bad(format!("negative id {}", row.id));
    };
    let visibility = if row.visibility < 0.0 {
        1.0
    } else {
        row.visibility.min(1.0) as f32
    };
    Ok(Some((
        row,
        Annotation {
            id,
            bbox: row.bbox,
            visibility,
        },
    )))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::format::mot::{SeqInfo, format_gt, write_seqinfo};
    use crate::geometry::BBox;
    use image::RgbImage;
    use proptest::prelude::*;

    /// Writes a MOT sequence folder `dir` with `frames` small PNG images and `gt` text.
    pub(crate) fn fixture(dir: &Path, frames: u32, gt: &str) {
        let info = SeqInfo {
            name: Some("seq".into()),
            im_dir: Some("img1".into()),
            frame_rate: Some(10.0),
            seq_length: Some(frames),
            im_width: Some(32),
            im_height: Some(8),
            im_ext: Some(".png".into()),
        };
        write_seqinfo(&dir.join("seqinfo.ini"), &info).unwrap();
        std::fs::create_dir_all(dir.join("img1")).unwrap();
        for f in 1..=frames {
            RgbImage::from_pixel(32, 8, image::Rgb([f as u8, 0, 0]))
                .save(dir.join(format!("img1/{f:06}.png")))
                .unwrap();
        }
        std::fs::create_dir_all(dir.join("gt")).unwrap();
        std::fs::write(dir.join("gt/gt.txt"), gt).unwrap();
    }

    fn read(dir: &Path) -> Result<Loaded> {
        read_mot_sequence(dir, &ReadOptions::default())
    }

    #[test]
    fn reads_a_sequence() {
        let dir = tempfile::tempdir().unwrap();
        fixture(
            dir.path(),
            3,
            "1,1,30,1,4,5,1,1,0.5\n\n2,1,31,1,4,5,1,1,1\n2,7,3,2,2,2,0,1,1\n3,2,0,0,1,1,1,1,-1\n",
        );
        let s = read(dir.path()).unwrap().sequence;
        assert_eq!(
            (s.name.as_str(), s.width, s.height, s.len()),
            ("seq", 32, 8, 3)
        );
        assert_eq!(
            s.frames[0].annotations,
            vec![Annotation {
                id: 1,
                bbox: BBox::new(30.0, 1.0, 4.0, 5.0),
                visibility: 0.5
            }]
        );
        assert_eq!(
            s.frames[1].annotations.len(),
            1,
            "flag-0 row is ignored by default"
        );
        assert_eq!(s.frames[2].annotations[0].visibility, 1.0);
        assert!((s.frames[2].timestamp - 0.2).abs() < 1e-12);
        assert_eq!(
            s.frames[1].image.load().unwrap().get_pixel(0, 0).0,
            [2, 0, 0]
        );
        let kept = read_mot_sequence(
            dir.path(),
            &ReadOptions {
                keep_ignored: true,
                ..ReadOptions::default()
            },
        )
        .unwrap();
        assert_eq!(kept.sequence.frames[1].annotations.len(), 2);
        std::fs::write(
            dir.path().join("gt/gt.txt"),
            "1,1,0,0,4,5,1,1,1\n1,2,0,0,4,5,1,3,1\n2,3,0,0,4,5\n",
        )
        .unwrap();
        let pedestrians = ReadOptions {
            classes: Some(vec![1]),
            ..ReadOptions::default()
        };
        let s = read_mot_sequence(dir.path(), &pedestrians)
            .unwrap()
            .sequence;
        assert_eq!(
            s.annotation_count(),
            1,
            "class 3 and the class-less row are left out"
        );
    }

    #[test]
    fn bad_gt_lines_name_file_and_line() {
        let cases = [
            ("1,1,0,0,4,5,1,1,1\n2,1,x,0,4,5\n", ":2:", "x"),
            ("1,1,0,0,0,5,1,1,1\n", ":1:", "non-positive"),
            ("1,1,0,0,4,5,1,1,1\n\n9,1,0,0,4,5,1,1,1\n", ":3:", "outside"),
            ("1,-4,0,0,4,5,1,1,1\n", ":1:", "negative id"),
            ("1,1,0,0,4,5\n1,1,2,0,4,5\n", ":2:", "twice"),
            ("1,1,0,0\n", ":1:", "fields"),
        ];
        for (gt, line, what) in cases {
            let dir = tempfile::tempdir().unwrap();
            fixture(dir.path(), 3, gt);
            let err = read(dir.path()).unwrap_err().to_string();
            assert!(
                err.contains("gt.txt") && err.contains(line) && err.contains(what),
                "{gt:?}: {err}"
            );
            let lenient = ReadOptions {
                skip_bad_frames: true,
                ..ReadOptions::default()
            };
            let loaded = read_mot_sequence(dir.path(), &lenient).unwrap();
            assert_eq!(loaded.warnings.skipped, 1, "{gt:?}");
        }
    }

    #[test]
    fn missing_images_and_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        fixture(dir.path(), 3, "1,1,0,0,4,5,1,1,1\n");
        std::fs::remove_file(dir.path().join("img1/000002.png")).unwrap();
        let err = read(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("000002.png") && err.contains("missing image of frame 2"),
            "{err}"
        );
        let lenient = ReadOptions {
            skip_bad_frames: true,
            ..ReadOptions::default()
        };
        let loaded = read_mot_sequence(dir.path(), &lenient).unwrap();
        assert_eq!((loaded.sequence.len(), loaded.warnings.skipped), (2, 1));
        assert_eq!(loaded.sequence.frames[1].number, 3);

        std::fs::remove_file(dir.path().join("gt/gt.txt")).unwrap();
        assert!(read(dir.path()).unwrap_err().to_string().contains("gt.txt"));
        let unlabelled = ReadOptions {
            require_labels: false,
            skip_bad_frames: true,
            ..ReadOptions::default()
        };
        assert_eq!(
            read_mot_sequence(dir.path(), &unlabelled)
                .unwrap()
                .sequence
                .annotation_count(),
            0
        );

        std::fs::remove_file(dir.path().join("seqinfo.ini")).unwrap();
        assert!(
            read(dir.path())
                .unwrap_err()
                .to_string()
                .contains("seqinfo.ini")
        );
    }

    #[test]
    fn a_seq_length_beyond_the_last_image_is_refused_naming_the_field() {
        let dir = tempfile::tempdir().unwrap();
        fixture(dir.path(), 3, "1,1,0,0,4,5,1,1,1\n3,1,0,0,4,5,1,1,1\n");
        let info = dir.path().join("seqinfo.ini");
        let text = std::fs::read_to_string(&info).unwrap();
        std::fs::write(&info, text.replace("seqLength=3", "seqLength=4000000000")).unwrap();
        let err = read(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("seqinfo.ini: seqLength 4000000000 is beyond the last image (frame 3)"),
            "{err}"
        );
        // Skipped, the frames without an image are counted; nothing is allocated for them.
        let lenient = ReadOptions {
            skip_bad_frames: true,
            ..ReadOptions::default()
        };
        let loaded = read_mot_sequence(dir.path(), &lenient).unwrap();
        assert_eq!(loaded.sequence.len(), 3);
        assert_eq!(loaded.warnings.skipped, 3_999_999_997);
        assert_eq!(loaded.sequence.annotation_count(), 2);
    }

    #[test]
    fn files_with_a_byte_order_mark_are_read() {
        let dir = tempfile::tempdir().unwrap();
        fixture(dir.path(), 2, "\u{feff}1,1,0,0,4,5,1,1,1\n");
        let info = dir.path().join("seqinfo.ini");
        let text = std::fs::read_to_string(&info).unwrap();
        std::fs::write(&info, format!("\u{feff}{text}")).unwrap();
        let s = read(dir.path()).unwrap().sequence;
        assert_eq!(
            (s.len(), s.annotation_count(), s.name.as_str()),
            (2, 1, "seq")
        );
    }

    #[test]
    fn empty_sequences_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        fixture(dir.path(), 2, "");
        for f in 1..=2 {
            std::fs::remove_file(dir.path().join(format!("img1/{f:06}.png"))).unwrap();
        }
        let err = read(dir.path()).unwrap_err().to_string();
        assert!(err.contains("img1") && err.contains("no frames"), "{err}");
        let info = dir.path().join("seqinfo.ini");
        std::fs::write(&info, "[Sequence]\nseqLength=0\n").unwrap();
        assert!(
            read(dir.path())
                .unwrap_err()
                .to_string()
                .contains("seqLength is 0")
        );
    }

    #[test]
    fn zero_based_and_unnumbered_image_names() {
        let dir = tempfile::tempdir().unwrap();
        fixture(dir.path(), 2, "2,1,0,0,4,5\n");
        for (from, to) in [("000001", "000000"), ("000002", "000001")] {
            std::fs::rename(
                dir.path().join(format!("img1/{from}.png")),
                dir.path().join(format!("img1/{to}.png")),
            )
            .unwrap();
        }
        let s = read(dir.path()).unwrap().sequence;
        assert!(s.frames[1].image.path().unwrap().ends_with("000001.png"));
        for (from, to) in [("000000", "a"), ("000001", "b")] {
            std::fs::rename(
                dir.path().join(format!("img1/{from}.png")),
                dir.path().join(format!("img1/{to}.png")),
            )
            .unwrap();
        }
        let s = read(dir.path()).unwrap().sequence;
        assert!(s.frames[1].image.path().unwrap().ends_with("b.png"));
    }

    #[test]
    fn round_trip_through_the_writers() {
        let rows: Vec<GtRow> = (1..=3)
            .flat_map(|f| {
                (1..=2).map(move |id| GtRow {
                    frame: f,
                    id,
                    bbox: BBox::new(f as f64 * 1.25, 0.5, 3.0 + id as f64, 2.75),
                    flag: 1,
                    class: 1,
                    visibility: 0.25 * id as f64,
                })
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        fixture(dir.path(), 3, &format_gt(&rows));
        let s = read(dir.path()).unwrap().sequence;
        let back: Vec<(u32, u64, BBox, f32)> = s
            .frames
            .iter()
            .flat_map(|f| {
                f.annotations
                    .iter()
                    .map(move |a| (f.number, a.id, a.bbox, a.visibility))
            })
            .collect();
        let want: Vec<(u32, u64, BBox, f32)> = rows
            .iter()
            .map(|r| (r.frame, r.id as u64, r.bbox, r.visibility as f32))
            .collect();
        assert_eq!(back, want);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn arbitrary_gt_text_never_panics(gt in "[0-9,.\\- \nx]{0,200}") {
            let dir = tempfile::tempdir().unwrap();
            fixture(dir.path(), 2, &gt);
            let strict = read(dir.path());
            if let Err(e) = &strict {
                prop_assert!(e.to_string().contains("gt.txt"));
            }
            let lenient = read_mot_sequence(dir.path(), &ReadOptions { skip_bad_frames: true, ..ReadOptions::default() });
            prop_assert!(lenient.is_ok());
            if strict.is_err() {
                prop_assert!(lenient.unwrap().warnings.skipped > 0);
            }
        }
    }
}
