//! A JRDB 2D stitched sequence: `images/image_stitched/<seq>/<frame:06>.jpg` and
//! `labels/labels_2d_stitched/<seq>.json` under a JRDB split folder (e.g.
//! `train_dataset_with_activity`).
//!
//! - Frames are the numbered images (0-based, as JRDB names them), in order; an image without
//!   labels is a frame with no people.
//! - With [`ReadOptions::visible_only`] only `Fully_visible` and `Mostly_visible` boxes are kept,
//!   as the reference training data does; the occlusion level also sets
//!   [`Annotation::visibility`] (1, 0.75, 0.35, 0).
//! - Identities are the numbers of `pedestrian:N`, per sequence.
//! - A box crossing the seam stays one box: a negative left edge is wrapped into `[0, W)` and the
//!   box then runs past the right edge, as JRDB's own labels do.
//! - Times are `frame / 15` s (JRDB records at 15 fps).

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use serde_json::json;

use super::{Guard, Loaded, ReadOptions, Warnings};
use crate::error::{DataError, Result};
use crate::format::jrdb::{Occlusion, StitchedFrame, StitchedLabel, read_stitched_labels};
use crate::sequence::{Annotation, Frame, ImageSource, Sequence};

/// JRDB's frame rate.
pub(crate) const JRDB_FRAME_RATE: f64 = 15.0;

/// The image folder of sequence `name` under the JRDB split folder `root`.
pub fn image_dir(root: &Path, name: &str) -> PathBuf {
    root.join("images").join("image_stitched").join(name)
}

/// The label file of sequence `name` under the JRDB split folder `root`.
pub fn label_path(root: &Path, name: &str) -> PathBuf {
    root.join("labels")
        .join("labels_2d_stitched")
        .join(format!("{name}.json"))
}

/// The visible fraction standing for a JRDB occlusion level (no attribute: fully visible).
pub(crate) fn visibility_of(occlusion: Option<Occlusion>) -> f32 {
    match occlusion {
        None | Some(Occlusion::FullyVisible) => 1.0,
        Some(Occlusion::MostlyVisible) => 0.75,
        Some(Occlusion::SeverelyOccluded) => 0.35,
        Some(Occlusion::FullyOccluded) => 0.0,
    }
}

/// Reads sequence `name` of the JRDB split folder `root`.
pub(crate) fn read_jrdb_sequence(root: &Path, name: &str, options: &ReadOptions) -> Result<Loaded> {
    let dir = image_dir(root, name);
    let images = numbered_images(&dir)?;
    let label_file = label_path(root, name);
    let labels = if label_file.exists() || options.require_labels {
        read_stitched_labels(&label_file)?
    } else {
        Vec::new()
    };
    let (width, height) = image::image_dimensions(&images[0].1)
        .map_err(|e| DataError::invalid(&images[0].1, format!("cannot read image size: {e}")))?;
    let mut warnings = Warnings::default();
    let mut guard = Guard::new(options, &mut warnings);
    let mut by_frame: BTreeMap<u32, StitchedFrame> =
        labels.into_iter().map(|f| (f.frame, f)).collect();
    let mut frames = Vec::with_capacity(images.len());
    for (number, path) in images {
        let labelled = by_frame
            .remove(&number)
            .map(|f| f.labels)
            .unwrap_or_default();
        let annotations =
            frame_annotations(&labelled, number, width, &label_file, options, &mut guard)?;
        let timestamp = f64::from(number) / JRDB_FRAME_RATE;
        frames.push(Frame {
            number,
            timestamp,
            image: ImageSource::Path(path),
            annotations,
        });
    }
    for orphan in by_frame.into_values() {
        let m = format!(
            "labels for `{}` but no such image in {}",
            orphan.image,
            dir.display()
        );
        guard.bad(DataError::invalid(&label_file, m))?;
    }
    let sequence = Sequence {
        name: name.to_string(),
        width,
        height,
        frame_rate: JRDB_FRAME_RATE,
        frames,
    };
    sequence.validate(&dir)?;
    Ok(Loaded { sequence, warnings })
}

/// The `.jpg`/`.png` images of `dir` with numeric names, sorted by number.
fn numbered_images(dir: &Path) -> Result<Vec<(u32, PathBuf)>> {
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut images = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| DataError::io(dir, e))?.path();
        let is_image = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("png"));
        let number = path
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse::<u32>().ok());
        if let (true, Some(n)) = (is_image, number) {
            images.push((n, path));
        }
    }
    if images.is_empty() {
        return Err(DataError::invalid(
            dir,
            "no numbered .jpg/.png images: the sequence has no frames",
        ));
    }
    images.sort();
    Ok(images)
}

/// The annotations of one frame after the occlusion filter; bad boxes fail or are counted.
fn frame_annotations(
    labels: &[StitchedLabel],
    number: u32,
    width: u32,
    file: &Path,
    options: &ReadOptions,
    guard: &mut Guard,
) -> Result<Vec<Annotation>> {
    let mut out = Vec::with_capacity(labels.len());
    let mut seen = HashSet::new();
    for label in labels {
        let visible = matches!(
            label.occlusion,
            None | Some(Occlusion::FullyVisible | Occlusion::MostlyVisible)
        );
        if options.visible_only && !visible {
            continue;
        }
        let b = label.bbox;
        let bad = |m: String| {
            DataError::invalid(
                file,
                format!("frame {number:06}, {}:{}: {m}", label.class, label.id),
            )
        };
        if !(b.w > 0.0 && b.h > 0.0) {
            guard.bad(bad(format!("box has non-positive size {}×{}", b.w, b.h)))?;
            continue;
        }
        let Ok(id) = u64::try_from(label.id) else {
            guard.bad(bad("negative id".into()))?;
            continue;
        };
        if !seen.insert(id) {
            guard.bad(bad("id appears twice in the frame".into()))?;
            continue;
        }
        out.push(Annotation {
            id,
            bbox: b.wrapped(f64::from(width)),
            visibility: visibility_of(label.occlusion),
        });
    }
    Ok(out)
}

/// Writes `frames` as a `labels_2d_stitched` JSON file (the format [`read_stitched_labels`]
/// reads), creating the parent folders.
pub fn write_stitched_labels(path: &Path, frames: &[StitchedFrame]) -> Result<()> {
    let labels: serde_json::Map<String, serde_json::Value> = frames
        .iter()
        .map(|f| {
            let boxes: Vec<serde_json::Value> = f
                .labels
                .iter()
                .map(|l| {
                    let mut attributes = serde_json::Map::new();
                    if let Some(o) = l.occlusion {
                        attributes.insert("occlusion".into(), json!(o.label()));
                    }
                    attributes.insert("no_eval".into(), json!(l.no_eval));
                    json!({
                        "label_id": format!("{}:{}", l.class, l.id),
                        "box": [l.bbox.x, l.bbox.y, l.bbox.w, l.bbox.h],
                        "attributes": attributes,
                    })
                })
                .collect();
            (f.image.clone(), serde_json::Value::Array(boxes))
        })
        .collect();
    let text = serde_json::to_string_pretty(&json!({ "labels": labels }))
        .map_err(|e| DataError::invalid(path, format!("cannot encode JSON: {e}")))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::BBox;
    use image::RgbImage;
    use proptest::prelude::*;

    pub(crate) fn label(id: i64, bbox: BBox, occlusion: Option<Occlusion>) -> StitchedLabel {
        StitchedLabel {
            class: "pedestrian".into(),
            id,
            bbox,
            occlusion,
            no_eval: false,
        }
    }

    /// Writes sequence `name` with `frames` images of 40×8 under `root` and `labels`.
    pub(crate) fn fixture(root: &Path, name: &str, frames: u32, labels: &[StitchedFrame]) {
        let dir = image_dir(root, name);
        std::fs::create_dir_all(&dir).unwrap();
        for f in 0..frames {
            RgbImage::from_pixel(40, 8, image::Rgb([0, f as u8, 0]))
                .save(dir.join(format!("{f:06}.jpg")))
                .unwrap();
        }
        write_stitched_labels(&label_path(root, name), labels).unwrap();
    }

    fn frame(n: u32, labels: Vec<StitchedLabel>) -> StitchedFrame {
        StitchedFrame {
            frame: n,
            image: format!("{n:06}.jpg"),
            labels,
        }
    }

    #[test]
    fn reads_filters_and_keeps_seam_boxes_whole() {
        let root = tempfile::tempdir().unwrap();
        let labels = vec![
            frame(
                0,
                vec![
                    label(
                        3,
                        BBox::new(35.0, 1.0, 10.0, 5.0),
                        Some(Occlusion::FullyVisible),
                    ),
                    label(
                        4,
                        BBox::new(-3.0, 1.0, 6.0, 5.0),
                        Some(Occlusion::MostlyVisible),
                    ),
                    label(
                        5,
                        BBox::new(10.0, 1.0, 4.0, 5.0),
                        Some(Occlusion::SeverelyOccluded),
                    ),
                ],
            ),
            frame(2, vec![label(3, BBox::new(1.0, 1.0, 4.0, 5.0), None)]),
        ];
        fixture(root.path(), "seq-a", 3, &labels);
        let s = read_jrdb_sequence(root.path(), "seq-a", &ReadOptions::default())
            .unwrap()
            .sequence;
        assert_eq!((s.width, s.height, s.len()), (40, 8, 3));
        assert_eq!(s.frames[0].number, 0);
        let f0 = &s.frames[0].annotations;
        assert_eq!(f0.len(), 2, "severely occluded box filtered");
        assert_eq!(
            f0[0].bbox,
            BBox::new(35.0, 1.0, 10.0, 5.0),
            "runs past the right edge, one box"
        );
        assert_eq!(
            f0[1].bbox,
            BBox::new(37.0, 1.0, 6.0, 5.0),
            "negative left edge wrapped"
        );
        assert_eq!(f0[1].visibility, 0.75);
        assert!(s.frames[1].annotations.is_empty());
        assert_eq!(s.frames[2].annotations[0].id, 3);
        assert!((s.frames[2].timestamp - 2.0 / 15.0).abs() < 1e-12);
        let all = ReadOptions {
            visible_only: false,
            ..ReadOptions::default()
        };
        let s = read_jrdb_sequence(root.path(), "seq-a", &all)
            .unwrap()
            .sequence;
        assert_eq!(s.frames[0].annotations.len(), 3);
    }

    #[test]
    fn bad_labels_fail_or_are_counted() {
        let cases = [
            (
                vec![frame(
                    0,
                    vec![label(1, BBox::new(0.0, 0.0, 0.0, 5.0), None)],
                )],
                "non-positive",
            ),
            (
                vec![frame(
                    0,
                    vec![label(-2, BBox::new(0.0, 0.0, 3.0, 5.0), None)],
                )],
                "negative id",
            ),
            (
                vec![frame(
                    0,
                    vec![
                        label(1, BBox::new(0.0, 0.0, 3.0, 5.0), None),
                        label(1, BBox::new(9.0, 0.0, 3.0, 5.0), None),
                    ],
                )],
                "twice",
            ),
            (
                vec![frame(
                    7,
                    vec![label(1, BBox::new(0.0, 0.0, 3.0, 5.0), None)],
                )],
                "no such image",
            ),
        ];
        for (labels, what) in cases {
            let root = tempfile::tempdir().unwrap();
            fixture(root.path(), "s", 2, &labels);
            let err = read_jrdb_sequence(root.path(), "s", &ReadOptions::default())
                .unwrap_err()
                .to_string();
            assert!(err.contains("s.json") && err.contains(what), "{err}");
            let lenient = ReadOptions {
                skip_bad_frames: true,
                ..ReadOptions::default()
            };
            assert_eq!(
                read_jrdb_sequence(root.path(), "s", &lenient)
                    .unwrap()
                    .warnings
                    .skipped,
                1
            );
        }
    }

    #[test]
    fn malformed_json_and_missing_files_name_the_file() {
        let root = tempfile::tempdir().unwrap();
        fixture(root.path(), "s", 1, &[]);
        std::fs::write(
            label_path(root.path(), "s"),
            "{\"labels\": {\n \"000000.jpg\": [ {\"box\": 3 ]",
        )
        .unwrap();
        let err = read_jrdb_sequence(root.path(), "s", &ReadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("s.json:2"), "{err}");
        std::fs::remove_file(label_path(root.path(), "s")).unwrap();
        assert!(
            read_jrdb_sequence(root.path(), "s", &ReadOptions::default())
                .unwrap_err()
                .to_string()
                .contains("s.json")
        );
        let unlabelled = ReadOptions {
            require_labels: false,
            ..ReadOptions::default()
        };
        assert_eq!(
            read_jrdb_sequence(root.path(), "s", &unlabelled)
                .unwrap()
                .sequence
                .len(),
            1
        );
        std::fs::remove_file(image_dir(root.path(), "s").join("000000.jpg")).unwrap();
        let err = read_jrdb_sequence(root.path(), "s", &unlabelled)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no frames"), "{err}");
    }

    #[test]
    fn labels_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.json");
        let frames = vec![
            frame(
                0,
                vec![label(
                    1,
                    BBox::new(3700.5, 10.25, 120.0, 300.0),
                    Some(Occlusion::FullyOccluded),
                )],
            ),
            frame(
                12,
                vec![
                    label(2, BBox::new(1.0, 2.0, 3.0, 4.0), None),
                    label(
                        7,
                        BBox::new(5.0, 6.0, 7.0, 8.0),
                        Some(Occlusion::MostlyVisible),
                    ),
                ],
            ),
        ];
        write_stitched_labels(&path, &frames).unwrap();
        assert_eq!(read_stitched_labels(&path).unwrap(), frames);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn arbitrary_label_files_never_panic(text in "[\\[\\]{}\":,0-9a-z_. \n-]{0,160}") {
            let root = tempfile::tempdir().unwrap();
            fixture(root.path(), "s", 1, &[]);
            std::fs::write(label_path(root.path(), "s"), &text).unwrap();
            for skip in [false, true] {
                let options = ReadOptions { skip_bad_frames: skip, ..ReadOptions::default() };
                if let Err(e) = read_jrdb_sequence(root.path(), "s", &options) {
                    prop_assert!(e.to_string().contains("s.json"), "{}", e);
                }
            }
        }

        #[test]
        fn arbitrary_boxes_round_trip_or_fail_cleanly(x in -50.0f64..50.0, w in -5.0f64..20.0, occ in 0usize..5) {
            let occlusion = [None, Some(Occlusion::FullyVisible), Some(Occlusion::MostlyVisible), Some(Occlusion::SeverelyOccluded), Some(Occlusion::FullyOccluded)][occ];
            let root = tempfile::tempdir().unwrap();
            fixture(root.path(), "s", 1, &[frame(0, vec![label(1, BBox::new(x, 0.0, w, 3.0), occlusion)])]);
            let all = ReadOptions { visible_only: false, ..ReadOptions::default() };
            match read_jrdb_sequence(root.path(), "s", &all) {
                Ok(l) => {
                    let a = l.sequence.frames[0].annotations[0];
                    // JSON float parsing may be off by an ulp, hence the tolerances.
                    prop_assert!(w > 0.0 && (0.0..40.0).contains(&a.bbox.x) && (a.bbox.w - w).abs() < 1e-9);
                    let turns = (a.bbox.x - x) / 40.0;
                    prop_assert!((turns - turns.round()).abs() < 1e-9, "{} vs {}", a.bbox.x, x);
                }
                Err(e) => prop_assert!(w <= 0.0 || e.to_string().contains("negative"), "{}", e),
            }
        }
    }
}
