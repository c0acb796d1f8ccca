//! JRDB 2D formats: the stitched-panorama labels (`labels/labels_2d_stitched/<seq>.json`) and
//! the KITTI-like tracking text (`<seq>.txt`) that the JRDB toolkit's `JRDB2DBox` evaluator reads.
//!
//! Label JSON: `{"labels": {"000000.jpg": [{"label_id": "pedestrian:12", "box": [x, y, w, h],
//! "attributes": {"occlusion": "Fully_visible", "no_eval": false, ...}, ...}, ...], ...}}`.
//! Frames are 0-based (the number in the image file name). Boxes are in pixels of the 3760×480
//! panorama and may cross the seam (`x < 0` or `x + w > 3760`); they are kept as given.
//!
//! Tracking text, one box per line, white-space separated:
//! `frame id Pedestrian trunc occl alpha x y w h h3 w3 l3 x3 y3 z3 rot_y [score]` with 0-based
//! frames and columns 7–10 read as `x y w h` (as `JRDB2DBox` reads them); the score is column 18
//! and defaults to 1.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;

use super::fields::{parse_box, parse_float, parse_frame, parse_int, parse_rows};
use crate::error::{DataError, Result};
use crate::geometry::BBox;
use crate::text::{read_text, write_text};

/// Width of the JRDB stitched panorama in pixels (`calibration/defaults.yaml`).
pub const STITCHED_WIDTH: u32 = 3760;
/// Height of the JRDB stitched panorama in pixels.
pub const STITCHED_HEIGHT: u32 = 480;

/// JRDB's occlusion attribute, in the order of the toolkit's enum index (0 … 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Occlusion {
    /// `Fully_visible` (index 0).
    FullyVisible,
    /// `Mostly_visible` (index 1).
    MostlyVisible,
    /// `Severely_occluded` (index 2).
    SeverelyOccluded,
    /// `Fully_occluded` (index 3): dropped from the ground truth by the JRDB evaluator.
    FullyOccluded,
}

impl Occlusion {
    /// Parses the label spelling (`Fully_visible`, …), case-insensitively.
    pub(crate) fn from_label(s: &str) -> Option<Self> {
        const NAMES: [(&str, Occlusion); 4] = [
            ("fully_visible", Occlusion::FullyVisible),
            ("mostly_visible", Occlusion::MostlyVisible),
            ("severely_occluded", Occlusion::SeverelyOccluded),
            ("fully_occluded", Occlusion::FullyOccluded),
        ];
        NAMES
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(s))
            .map(|&(_, o)| o)
    }

    /// The label spelling.
    pub fn label(self) -> &'static str {
        match self {
            Occlusion::FullyVisible => "Fully_visible",
            Occlusion::MostlyVisible => "Mostly_visible",
            Occlusion::SeverelyOccluded => "Severely_occluded",
            Occlusion::FullyOccluded => "Fully_occluded",
        }
    }

    /// The toolkit's index: 0 fully visible … 3 fully occluded.
    pub fn index(self) -> u8 {
        self as u8
    }
}

/// One labelled box of a stitched frame.
#[derive(Debug, Clone, PartialEq)]
pub struct StitchedLabel {
    /// The class, the part of `label_id` before the `:` (`pedestrian`).
    pub class: String,
    /// The track id, the integer after the `:` (as in the file; OmniTrack adds 1 for MOT files).
    pub id: i64,
    /// The box `[x, y, w, h]` in pixels, as given (may cross the seam).
    pub bbox: BBox,
    /// The `occlusion` attribute; `None` when the label has none.
    pub occlusion: Option<Occlusion>,
    /// The `no_eval` attribute (false when absent).
    pub no_eval: bool,
}

/// The labels of one stitched frame.
#[derive(Debug, Clone, PartialEq)]
pub struct StitchedFrame {
    /// 0-based frame number (from the image name, `000123.jpg` → 123).
    pub frame: u32,
    /// The image file name used as the key (`000123.jpg`).
    pub image: String,
    /// The boxes of the frame, in file order.
    pub labels: Vec<StitchedLabel>,
}

#[derive(Deserialize)]
struct RawFile {
    labels: BTreeMap<String, Vec<RawLabel>>,
}

#[derive(Deserialize)]
struct RawLabel {
    label_id: String,
    #[serde(rename = "box")]
    bbox: [f64; 4],
    #[serde(default)]
    attributes: Option<RawAttributes>,
}

#[derive(Deserialize)]
struct RawAttributes {
    #[serde(default)]
    occlusion: Option<String>,
    #[serde(default)]
    no_eval: Option<bool>,
}

/// Parses a `labels_2d_stitched/<seq>.json` text; frames come back sorted by frame number.
/// `path` is used in error messages only.
pub(crate) fn parse_stitched_labels(text: &str, path: &Path) -> Result<Vec<StitchedFrame>> {
    let raw: RawFile =
        serde_json::from_str(text).map_err(|e| DataError::parse(path, e.line(), e.to_string()))?;
    let mut frames = Vec::with_capacity(raw.labels.len());
    for (image, labels) in raw.labels {
        let err = |m: String| DataError::invalid(path, format!("frame `{image}`: {m}"));
        let frame =
            frame_of_image(&image).ok_or_else(|| err("key is not a numbered image name".into()))?;
        let labels = labels
            .into_iter()
            .map(convert_label)
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(err)?;
        frames.push(StitchedFrame {
            frame,
            image,
            labels,
        });
    }
    frames.sort_by_key(|f| f.frame);
    if let Some(w) = frames.windows(2).find(|w| w[0].frame == w[1].frame) {
        return Err(DataError::invalid(
            path,
            format!(
                "frame {} appears twice (`{}`, `{}`)",
                w[0].frame, w[0].image, w[1].image
            ),
        ));
    }
    Ok(frames)
}

/// Reads a `labels_2d_stitched/<seq>.json` file.
pub fn read_stitched_labels(path: &Path) -> Result<Vec<StitchedFrame>> {
    parse_stitched_labels(&read_text(path)?, path)
}

/// The frame number of an image name: the digits before the extension (`000042.jpg` → 42).
fn frame_of_image(name: &str) -> Option<u32> {
    let stem = name.rsplit_once('.').map_or(name, |(s, _)| s);
    if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    stem.parse().ok()
}

fn convert_label(raw: RawLabel) -> std::result::Result<StitchedLabel, String> {
    let (class, id) = raw
        .label_id
        .rsplit_once(':')
        .and_then(|(c, n)| Some((c.to_string(), n.trim().parse::<i64>().ok()?)))
        .ok_or_else(|| format!("label_id `{}` is not `class:number`", raw.label_id))?;
    let [x, y, w, h] = raw.bbox;
    if w < 0.0 || h < 0.0 {
        return Err(format!("{}: negative box size {w}×{h}", raw.label_id));
    }
    let attributes = raw.attributes.unwrap_or(RawAttributes {
        occlusion: None,
        no_eval: None,
    });
    let occlusion = match attributes.occlusion {
        None => None,
        Some(s) => Some(
            Occlusion::from_label(&s)
                .ok_or_else(|| format!("{}: unknown occlusion `{s}`", raw.label_id))?,
        ),
    };
    Ok(StitchedLabel {
        class,
        id,
        bbox: BBox::new(x, y, w, h),
        occlusion,
        no_eval: attributes.no_eval.unwrap_or(false),
    })
}

/// One row of the KITTI-like JRDB 2D tracking text.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingRow {
    /// 0-based frame number.
    pub frame: u32,
    /// Track id (the evaluator drops negative ids).
    pub id: i64,
    /// The class name as written (`Pedestrian`); the evaluator compares it case-insensitively.
    pub class: String,
    /// Truncation (column 4; 0 in submissions).
    pub truncation: f64,
    /// Occlusion level (column 5; the evaluator keeps ground truth up to 2).
    pub occlusion: f64,
    /// The box, columns 7–10 read as `x y w h`.
    pub bbox: BBox,
    /// Confidence (column 18; 1 when absent).
    pub score: f64,
}

impl TrackingRow {
    /// A pedestrian submission row with zero truncation and occlusion.
    pub fn pedestrian(frame: u32, id: i64, bbox: BBox, score: f64) -> Self {
        Self {
            frame,
            id,
            class: "Pedestrian".into(),
            truncation: 0.0,
            occlusion: 0.0,
            bbox,
            score,
        }
    }

    /// Whether the class is `pedestrian` (case-insensitive), the class JRDB evaluates.
    pub fn is_pedestrian(&self) -> bool {
        self.class.eq_ignore_ascii_case("pedestrian")
    }
}

/// Parses JRDB tracking text (at least 10 columns a line). `path` is used in error messages only.
pub(crate) fn parse_tracking(text: &str, path: &Path) -> Result<Vec<TrackingRow>> {
    parse_rows(text, path, 10, tracking_row)
}

fn tracking_row(f: &[&str]) -> std::result::Result<TrackingRow, String> {
    let frame = parse_frame(f[0], 0)?;
    let id = parse_int(f[1]).map_err(|m| format!("id: {m}"))?;
    let truncation = parse_float(f[3]).map_err(|m| format!("truncation: {m}"))?;
    let occlusion = parse_float(f[4]).map_err(|m| format!("occlusion: {m}"))?;
    let bbox = parse_box(&f[6..10])?;
    let score = f
        .get(17)
        .map_or(Ok(1.0), |s| parse_float(s))
        .map_err(|m| format!("score: {m}"))?;
    Ok(TrackingRow {
        frame,
        id,
        class: f[2].to_string(),
        truncation,
        occlusion,
        bbox,
        score,
    })
}

/// Reads a JRDB tracking text file.
pub fn read_tracking(path: &Path) -> Result<Vec<TrackingRow>> {
    parse_tracking(&read_text(path)?, path)
}

/// Formats rows as JRDB tracking text (18 columns; unused 3-D fields written as −1).
pub fn format_tracking(rows: &[TrackingRow]) -> String {
    let mut out = String::with_capacity(rows.len() * 80);
    for r in rows {
        let b = r.bbox;
        let _ = writeln!(
            out,
            "{} {} {} {} {} -1 {} {} {} {} -1 -1 -1 -1 -1 -1 -1 {}",
            r.frame, r.id, r.class, r.truncation, r.occlusion, b.x, b.y, b.w, b.h, r.score
        );
    }
    out
}

/// Writes JRDB tracking text to `path` (parent folders are created).
pub fn write_tracking(path: &Path, rows: &[TrackingRow]) -> Result<()> {
    write_text(path, &format_tracking(rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p() -> &'static Path {
        Path::new("labels/seq.json")
    }

    const SAMPLE: &str = r#"{"labels": {
        "000001.jpg": [{"label_id": "pedestrian:3", "box": [3700.5, 10, 120, 300],
                        "attributes": {"occlusion": "Severely_occluded", "no_eval": true, "area": 5}}],
        "000000.jpg": [{"label_id": "pedestrian:12", "box": [1, 2, 3, 4],
                        "attributes": {"occlusion": "Fully_visible"}, "social_group": {"cluster_ID": 1}},
                       {"label_id": "pedestrian:13", "box": [5, 6, 7, 8]}],
        "000002.jpg": []
    }}"#;

    #[test]
    fn parses_stitched_labels_sorted_with_attributes() {
        let frames = parse_stitched_labels(SAMPLE, p()).unwrap();
        assert_eq!(
            frames.iter().map(|f| f.frame).collect::<Vec<_>>(),
            [0, 1, 2]
        );
        let a = &frames[0].labels[0];
        assert_eq!(
            (a.class.as_str(), a.id, a.bbox, a.occlusion, a.no_eval),
            (
                "pedestrian",
                12,
                BBox::new(1.0, 2.0, 3.0, 4.0),
                Some(Occlusion::FullyVisible),
                false
            )
        );
        assert_eq!(frames[0].labels[1].occlusion, None);
        let b = &frames[1].labels[0];
        assert_eq!(
            (b.id, b.occlusion.map(Occlusion::index), b.no_eval),
            (3, Some(2), true)
        );
        assert!(b.bbox.right() > STITCHED_WIDTH as f64);
        assert!(frames[2].labels.is_empty());
    }

    #[test]
    fn label_errors_name_the_file() {
        let bad = [
            (r#"{"labels": {"x.jpg": []}}"#, "frame `x.jpg`: key is not"),
            (
                r#"{"labels": {"0.jpg": [{"label_id": "pedestrian", "box": [0,0,1,1]}]}}"#,
                "is not `class:number`",
            ),
            (
                r#"{"labels": {"0.jpg": [{"label_id": "p:1", "box": [0,0,-1,1]}]}}"#,
                "negative box size",
            ),
            (
                r#"{"labels": {"0.jpg": [{"label_id": "p:1", "box": [0,0,1,1], "attributes": {"occlusion": "?"}}]}}"#,
                "unknown occlusion",
            ),
            (
                r#"{"labels": {"0.jpg": [], "00.jpg": []}}"#,
                "frame 0 appears twice",
            ),
            (
                r#"{"labels": {"0.jpg": [{"label_id": "p:1", "box": [0,0,1]}]}}"#,
                "labels/seq.json:1:",
            ),
            ("{\n\"labels\": 3}", "labels/seq.json:2:"),
        ];
        for (text, want) in bad {
            let e = parse_stitched_labels(text, p()).unwrap_err().to_string();
            assert!(
                e.starts_with("labels/seq.json") && e.contains(want),
                "{e:?} should contain {want:?}"
            );
        }
    }

    #[test]
    fn tracking_text_round_trips() {
        let rows = vec![
            TrackingRow::pedestrian(0, 1, BBox::new(3407.15, 73.14, 112.53, 279.28), 1.0),
            TrackingRow::pedestrian(5, 2, BBox::new(-3.5, 0.0, 10.0, 20.0), 0.25),
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("data/0000.txt");
        write_tracking(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with(
                "0 1 Pedestrian 0 0 -1 3407.15 73.14 112.53 279.28 -1 -1 -1 -1 -1 -1 -1 1\n"
            ),
            "{text}"
        );
        assert_eq!(read_tracking(&path).unwrap(), rows);
    }

    #[test]
    fn tracking_score_defaults_to_one_and_class_is_case_insensitive() {
        let rows = parse_tracking("3 7 PEDESTRIAN 0 2 -1 1 2 3 4\n", p()).unwrap();
        assert_eq!(
            (rows[0].frame, rows[0].score, rows[0].occlusion),
            (3, 1.0, 2.0)
        );
        assert!(rows[0].is_pedestrian());
        let e = parse_tracking("0 1 Pedestrian 0 0 -1 1 2 3\n", p())
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("labels/seq.json:1: expected at least 10 fields"),
            "{e}"
        );
        let e = parse_tracking("\n-1 1 Pedestrian 0 0 -1 1 2 3 4\n", p())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "labels/seq.json:2: frame -1 is out of range: frames are numbered from 0 to 4294967295"
        );
    }

    #[test]
    fn labels_with_a_byte_order_mark_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("seq.json");
        let json =
            r#"{"labels": {"000003.jpg": [{"label_id": "pedestrian:1", "box": [0, 0, 1, 1]}]}}"#;
        std::fs::write(&path, format!("\u{feff}{json}")).unwrap();
        assert_eq!(read_stitched_labels(&path).unwrap()[0].frame, 3);
    }

    proptest! {
        #[test]
        fn parsers_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse_stitched_labels(&text, p());
            let _ = parse_tracking(&text, p());
        }

        #[test]
        fn label_parser_never_panics_on_near_valid_json(
            key in "[0-9]{0,7}(\\.jpg)?|x",
            id in "[a-z]{0,3}:?-?[0-9]{0,3}",
            b in proptest::collection::vec(-1e3f64..1e3, 0..6),
        ) {
            let text = format!(r#"{{"labels": {{"{key}": [{{"label_id": "{id}", "box": {b:?}}}]}}}}"#);
            let _ = parse_stitched_labels(&text, p());
        }
    }
}
