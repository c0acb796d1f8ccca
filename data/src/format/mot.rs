//! MOTChallenge text formats: ground truth (`gt/gt.txt`), tracker results (`<seq>.txt`) and
//! `seqinfo.ini`, readers and writers.
//!
//! Layout and column meanings follow the MOTChallenge format description shipped with TrackEval
//! (`docs/MOTChallenge-format.txt`): one box per line, frames 1-based, boxes as top-left corner
//! plus size in pixels. Fields may be separated by commas or by white space (TrackEval sniffs the
//! delimiter); columns beyond the ones read here are ignored.
//!
//! Every parse error names the file and the 1-based line.

use std::fmt::Write as _;
use std::path::Path;

use super::fields::{parse_box, parse_float, parse_frame, parse_int, parse_rows};
use crate::error::{DataError, Result};
use crate::geometry::BBox;
use crate::text::{read_text, write_text};

/// One ground-truth box: `frame,id,x,y,w,h,flag,class,visibility`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtRow {
    /// 1-based frame number.
    pub frame: u32,
    /// Track identity.
    pub id: i64,
    /// The box in pixels.
    pub bbox: BBox,
    /// Column 7: 0 marks a box to ignore, anything else a box to evaluate (default 1).
    /// A fractional value is truncated towards zero, as TrackEval's `astype(int)` does.
    pub flag: i32,
    /// Column 8: the class (1 = pedestrian in MOT16/17/20; −1 or a world coordinate in
    /// MOT15/TUD files; default −1). Truncated towards zero like `flag`.
    pub class: i32,
    /// Column 9: visible fraction in `[0, 1]` (−1 where unknown; default 1).
    pub visibility: f64,
}

/// One tracker output box: `frame,id,x,y,w,h,conf,-1,-1,-1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResultRow {
    /// 1-based frame number.
    pub frame: u32,
    /// Track identity.
    pub id: i64,
    /// The box in pixels.
    pub bbox: BBox,
    /// Detection confidence (column 7).
    pub conf: f64,
}

/// The `[Sequence]` section of a MOTChallenge `seqinfo.ini`.
///
/// Only `seqLength` matters for evaluation; every key is optional when reading.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SeqInfo {
    /// `name`: the sequence name.
    pub name: Option<String>,
    /// `imDir`: the image folder inside the sequence folder (usually `img1`).
    pub im_dir: Option<String>,
    /// `frameRate`: frames per second.
    pub frame_rate: Option<f64>,
    /// `seqLength`: the number of frames.
    pub seq_length: Option<u32>,
    /// `imWidth`: image width in pixels.
    pub im_width: Option<u32>,
    /// `imHeight`: image height in pixels.
    pub im_height: Option<u32>,
    /// `imExt`: image file extension including the dot (usually `.jpg`).
    pub im_ext: Option<String>,
}

impl SeqInfo {
    /// The image folder name, `img1` when `imDir` is absent.
    pub fn image_dir(&self) -> &str {
        self.im_dir.as_deref().unwrap_or("img1")
    }

    /// The image extension, `.jpg` when `imExt` is absent.
    pub(crate) fn image_ext(&self) -> &str {
        self.im_ext.as_deref().unwrap_or(".jpg")
    }

    /// `seqLength`, or an error naming `path` when it is absent.
    pub fn require_seq_length(&self, path: &Path) -> Result<u32> {
        self.seq_length
            .ok_or_else(|| DataError::invalid(path, "no seqLength in [Sequence]"))
    }
}

/// Parses ground-truth text. `path` is used in error messages only.
///
/// At least six columns are required; missing `flag`, `class` and `visibility` default to
/// 1, −1 and 1.
pub(crate) fn parse_gt(text: &str, path: &Path) -> Result<Vec<GtRow>> {
    parse_rows(text, path, 6, |f| {
        let (frame, id, bbox) = frame_id_box(f)?;
        let flag = f
            .get(6)
            .map_or(Ok(1), |s| parse_float(s).map(|v| v as i32))?;
        let class = f
            .get(7)
            .map_or(Ok(-1), |s| parse_float(s).map(|v| v as i32))?;
        let visibility = f.get(8).map_or(Ok(1.0), |s| parse_float(s))?;
        Ok(GtRow {
            frame,
            id,
            bbox,
            flag,
            class,
            visibility,
        })
    })
}

/// Parses tracker result text. `path` is used in error messages only.
///
/// At least six columns are required; a missing confidence defaults to 1.
pub(crate) fn parse_results(text: &str, path: &Path) -> Result<Vec<ResultRow>> {
    parse_rows(text, path, 6, |f| {
        let (frame, id, bbox) = frame_id_box(f)?;
        let conf = f.get(6).map_or(Ok(1.0), |s| parse_float(s))?;
        Ok(ResultRow {
            frame,
            id,
            bbox,
            conf,
        })
    })
}

/// Reads a ground-truth file (`gt/gt.txt`).
pub fn read_gt(path: &Path) -> Result<Vec<GtRow>> {
    parse_gt(&read_text(path)?, path)
}

/// Reads a tracker result file (`<seq>.txt`).
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>> {
    parse_results(&read_text(path)?, path)
}

/// Formats ground-truth rows as MOTChallenge text, one comma-separated line per row.
pub fn format_gt(rows: &[GtRow]) -> String {
    let mut out = String::with_capacity(rows.len() * 48);
    for r in rows {
        let b = r.bbox;
        // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            r.frame, r.id, b.x, b.y, b.w, b.h, r.flag, r.class, r.visibility
        );
    }
    out
}

/// Formats tracker results as MOTChallenge text (`frame,id,x,y,w,h,conf,-1,-1,-1`).
pub fn format_results(rows: &[ResultRow]) -> String {
    let mut out = String::with_capacity(rows.len() * 48);
    for r in rows {
        let b = r.bbox;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},-1,-1,-1",
            r.frame, r.id, b.x, b.y, b.w, b.h, r.conf
        );
    }
    out
}

/// Writes ground-truth rows to `path` (parent folders are created).
pub fn write_gt(path: &Path, rows: &[GtRow]) -> Result<()> {
    write_text(path, &format_gt(rows))
}

/// Writes tracker results to `path` (parent folders are created).
pub fn write_results(path: &Path, rows: &[ResultRow]) -> Result<()> {
    write_text(path, &format_results(rows))
}

/// Parses `seqinfo.ini` text: the keys of the `[Sequence]` section, matched case-insensitively
/// as Python's `configparser` does. Other sections, `;`/`#` comments and unknown keys are
/// ignored. A file without a `[Sequence]` section is an error.
pub(crate) fn parse_seqinfo(text: &str, path: &Path) -> Result<SeqInfo> {
    let mut info = SeqInfo::default();
    let mut section: Option<String> = None;
    let mut seen_sequence = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with(';') || line.starts_with('#') {
            continue;
        }
        let err = |m: String| DataError::parse(path, i + 1, m);
        if let Some(rest) = line.strip_prefix('[') {
            let name = rest
                .strip_suffix(']')
                .ok_or_else(|| err(format!("malformed section header `{line}`")))?;
            let name = name.trim().to_string();
            seen_sequence |= name.eq_ignore_ascii_case("sequence");
            section = Some(name);
            continue;
        }
        let Some((key, value)) = line.split_once(['=', ':']) else {
            return Err(err(format!("expected `key=value`, found `{line}`")));
        };
        if section
            .as_deref()
            .is_some_and(|s| s.eq_ignore_ascii_case("sequence"))
        {
            set_seqinfo_key(&mut info, key.trim(), value.trim()).map_err(err)?;
        }
    }
    if !seen_sequence {
        return Err(DataError::invalid(path, "no [Sequence] section"));
    }
    Ok(info)
}

/// Reads a `seqinfo.ini` file.
pub fn read_seqinfo(path: &Path) -> Result<SeqInfo> {
    parse_seqinfo(&read_text(path)?, path)
}

/// Formats a `seqinfo.ini` with the keys that are set, in the usual MOTChallenge order.
pub fn format_seqinfo(info: &SeqInfo) -> String {
    let mut out = String::from("[Sequence]\n");
    let mut put = |k: &str, v: Option<String>| {
        if let Some(v) = v {
            let _ = writeln!(out, "{k}={v}");
        }
    };
    put("name", info.name.clone());
    put("imDir", info.im_dir.clone());
    put("frameRate", info.frame_rate.map(|v| v.to_string()));
    put("seqLength", info.seq_length.map(|v| v.to_string()));
    put("imWidth", info.im_width.map(|v| v.to_string()));
    put("imHeight", info.im_height.map(|v| v.to_string()));
    put("imExt", info.im_ext.clone());
    out
}

/// Writes a `seqinfo.ini` file (parent folders are created).
pub fn write_seqinfo(path: &Path, info: &SeqInfo) -> Result<()> {
    write_text(path, &format_seqinfo(info))
}

fn set_seqinfo_key(info: &mut SeqInfo, key: &str, value: &str) -> std::result::Result<(), String> {
    let uint = |v: &str| {
        v.parse::<u32>()
            .map_err(|_| format!("`{key}` must be a non-negative integer, found `{v}`"))
    };
    match key.to_ascii_lowercase().as_str() {
        "name" => info.name = Some(value.to_string()),
        "imdir" => info.im_dir = Some(value.to_string()),
        "imext" => info.im_ext = Some(value.to_string()),
        "seqlength" => info.seq_length = Some(uint(value)?),
        "imwidth" => info.im_width = Some(uint(value)?),
        "imheight" => info.im_height = Some(uint(value)?),
        "framerate" => {
            let v = parse_float(value).map_err(|m| format!("`{key}`: {m}"))?;
            info.frame_rate = Some(v);
        }
        _ => {}
    }
    Ok(())
}

/// The common first six columns: frame (≥ 1), id, and a box with finite corner and finite,
/// non-negative size.
fn frame_id_box(f: &[&str]) -> std::result::Result<(u32, i64, BBox), String> {
    let frame = parse_frame(f[0], 1)?;
    let id = parse_int(f[1]).map_err(|m| format!("id: {m}"))?;
    Ok((frame, id, parse_box(&f[2..6])?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p() -> &'static Path {
        Path::new("x/gt.txt")
    }

    #[test]
    fn parses_gt_with_commas_spaces_and_extra_columns() {
        let text = "1,3,10.5,20,30,40,1,1,0.75,99\n\n2 4 0 0 5 6 0 7 1\n3,5,1,2,3,4\n4,6,1,2,3,4,1,4.4852,5.5,0\n";
        let rows = parse_gt(text, p()).unwrap();
        assert_eq!(rows.len(), 4);
        assert_eq!((rows[3].class, rows[3].visibility), (4, 5.5));
        assert_eq!(
            rows[0],
            GtRow {
                frame: 1,
                id: 3,
                bbox: BBox::new(10.5, 20.0, 30.0, 40.0),
                flag: 1,
                class: 1,
                visibility: 0.75
            }
        );
        assert_eq!((rows[1].frame, rows[1].flag, rows[1].class), (2, 0, 7));
        assert_eq!(
            (rows[2].flag, rows[2].class, rows[2].visibility),
            (1, -1, 1.0)
        );
    }

    #[test]
    fn tud_style_float_ids_are_accepted() {
        let rows = parse_results("1.0, 2.0, 1, 2, 3, 4, 0.5, -1, -1, -1", p()).unwrap();
        assert_eq!((rows[0].frame, rows[0].id, rows[0].conf), (1, 2, 0.5));
    }

    #[test]
    fn errors_name_file_and_line() {
        let cases = [
            (
                "1,1,0,0,1,1\n1,2,0,0,1\n",
                "x/gt.txt:2: expected at least 6 fields",
            ),
            (
                "0,1,0,0,1,1\n",
                "x/gt.txt:1: frame 0 is out of range: frames are numbered from 1 to 4294967295",
            ),
            (
                "1099511627776,1,0,0,1,1\n",
                "x/gt.txt:1: frame 1099511627776 is out of range: frames are numbered from 1 to 4294967295",
            ),
            ("1,1,0,0,-1,1\n", "x/gt.txt:1: negative box size"),
            ("1,1,0,nan,1,1\n", "x/gt.txt:1: y: non-finite"),
            ("1,a,0,0,1,1\n", "x/gt.txt:1: id: not a number"),
            ("1.5,1,0,0,1,1\n", "x/gt.txt:1: frame: not an integer"),
            ("1,1,0,0,1,inf\n", "x/gt.txt:1: height: non-finite"),
        ];
        for (text, want) in cases {
            let e = parse_gt(text, p()).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e:?} should start with {want:?}");
        }
    }

    #[test]
    fn gt_and_results_round_trip_through_files() {
        let dir = tempfile::tempdir().unwrap();
        let gt = vec![
            GtRow {
                frame: 1,
                id: 1,
                bbox: BBox::new(0.1, 2.0, 3.25, 4.0),
                flag: 1,
                class: 1,
                visibility: 0.5,
            },
            GtRow {
                frame: 7,
                id: -3,
                bbox: BBox::new(-5.0, 0.0, 0.0, 1e6),
                flag: 0,
                class: 8,
                visibility: -1.0,
            },
        ];
        let res = vec![ResultRow {
            frame: 2,
            id: 9,
            bbox: BBox::new(1.0 / 3.0, 0.0, 1.0, 2.0),
            conf: 0.9,
        }];
        let gp = dir.path().join("s/gt/gt.txt");
        let rp = dir.path().join("pred/s.txt");
        write_gt(&gp, &gt).unwrap();
        write_results(&rp, &res).unwrap();
        assert_eq!(read_gt(&gp).unwrap(), gt);
        assert_eq!(read_results(&rp).unwrap(), res);
        assert!(
            std::fs::read_to_string(&rp)
                .unwrap()
                .ends_with(",0.9,-1,-1,-1\n")
        );
    }

    #[test]
    fn seqinfo_round_trip_and_tolerance() {
        let text = "; comment\n[Sequence]\nname=MOT17-02\nimDir=img1\nframeRate=30\nseqLength=600\nimWidth=1920\nimHeight=1080\nimExt=.jpg\n[Other]\nseqLength=x\n";
        let info = parse_seqinfo(text, p()).unwrap();
        assert_eq!(info.seq_length, Some(600));
        assert_eq!(info.frame_rate, Some(30.0));
        assert_eq!(parse_seqinfo(&format_seqinfo(&info), p()).unwrap(), info);
        let minimal = parse_seqinfo("[sequence]\nSEQLENGTH = 5\n", p()).unwrap();
        assert_eq!(
            (minimal.seq_length, minimal.image_dir(), minimal.image_ext()),
            (Some(5), "img1", ".jpg")
        );
        let none = parse_seqinfo("[Sequence]\nname=a\n", p()).unwrap();
        assert!(
            none.require_seq_length(p())
                .unwrap_err()
                .to_string()
                .contains("no seqLength")
        );
        assert!(
            parse_seqinfo("name=a\n", p())
                .unwrap_err()
                .to_string()
                .contains("no [Sequence] section")
        );
        let bad = parse_seqinfo("[Sequence]\nseqLength=-3\n", p())
            .unwrap_err()
            .to_string();
        assert!(bad.starts_with("x/gt.txt:2: `seqLength` must be"), "{bad}");
    }

    #[test]
    fn files_with_a_byte_order_mark_are_read_and_bad_utf8_names_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.txt");
        std::fs::write(&path, b"\xEF\xBB\xBF1,1,0,0,1,1\n").unwrap();
        assert_eq!(read_gt(&path).unwrap()[0].frame, 1);
        assert_eq!(read_results(&path).unwrap()[0].id, 1);
        std::fs::write(&path, b"\xEF\xBB\xBF[Sequence]\nseqLength=4\n").unwrap();
        assert_eq!(read_seqinfo(&path).unwrap().seq_length, Some(4));
        std::fs::write(&path, b"1,1,0,0,1,1\n2,1,0,0,1,1\xFF\n").unwrap();
        let e = read_gt(&path).unwrap_err().to_string();
        assert!(
            e.ends_with("gt.txt:2: invalid UTF-8 (byte 0xff at byte 12 of the line)"),
            "{e}"
        );
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let e = read_gt(Path::new("/nonexistent/gt.txt"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/gt.txt: "), "{e}");
    }

    proptest! {
        #[test]
        fn parsers_never_panic_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse_gt(&text, p());
            let _ = parse_results(&text, p());
            let _ = parse_seqinfo(&text, p());
        }

        #[test]
        fn parsers_never_panic_on_random_numeric_lines(
            lines in proptest::collection::vec(proptest::collection::vec("-?[0-9]{0,3}(\\.[0-9]{0,2})?|nan|inf|x|", 0..12), 0..8)
        ) {
            let text: String = lines.iter().map(|l| l.join(",") + "\n").collect();
            if let Ok(rows) = parse_gt(&text, p()) {
                prop_assert!(rows.iter().all(|r| r.frame >= 1 && r.bbox.w >= 0.0 && r.bbox.h.is_finite()));
            }
            let _ = parse_results(&text, p());
        }
    }
}
