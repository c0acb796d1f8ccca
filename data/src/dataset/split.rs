//! A data-set root with several sequences: listing them, reading them all, and splitting them
//! into training and validation by a list of sequence names.
//!
//! - MOTChallenge layout: every sub-folder of the root that has a `seqinfo.ini` is a sequence.
//! - JRDB: every `labels/labels_2d_stitched/<seq>.json` (or, for unlabelled data, every folder
//!   of `images/image_stitched/`) is a sequence.
//!
//! Name lists are text files with one sequence name a line; blank lines, `#` comments and a
//! MOTChallenge seqmap's `name` header are skipped.

use std::path::Path;

use super::jrdb::read_jrdb_sequence;
use super::mot::read_mot_sequence;
use super::{Format, Loaded, ReadOptions};
use crate::error::{DataError, Result};

/// The 7 JRDB training sequences that OmniTrack holds out for validation.
pub const JRDB_VALIDATION: [&str; 7] = [
    "clark-center-2019-02-28_1",
    "gates-ai-lab-2019-02-08_0",
    "huang-2-2019-01-25_0",
    "meyer-green-2019-03-16_0",
    "nvidia-aud-2019-04-18_0",
    "tressider-2019-03-16_1",
    "tressider-2019-04-26_2",
];

/// Sequence names of a training/validation split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Split {
    /// Sequences to train on.
    pub train: Vec<String>,
    /// Held-out sequences.
    pub val: Vec<String>,
}

/// The format of the data-set root: JRDB when it has `labels/labels_2d_stitched` or
/// `images/image_stitched`, MOTChallenge otherwise.
pub fn detect_format(root: &Path) -> Format {
    let jrdb = root.join("labels").join("labels_2d_stitched").is_dir()
        || root.join("images").join("image_stitched").is_dir();
    if jrdb { Format::Jrdb } else { Format::Mot }
}

/// The sequence names under `root`, sorted. A root without sequences is an error.
pub fn sequence_names(root: &Path, format: Format, options: &ReadOptions) -> Result<Vec<String>> {
    let mut names = match format {
        Format::Mot => sub_folders(root)?
            .into_iter()
            .filter(|n| root.join(n).join("seqinfo.ini").is_file())
            .collect(),
        Format::Jrdb => {
            let labels = root.join("labels").join("labels_2d_stitched");
            if options.require_labels || !root.join("images").join("image_stitched").is_dir() {
                json_stems(&labels)?
            } else {
                sub_folders(&root.join("images").join("image_stitched"))?
            }
        }
    };
    names.sort();
    if names.is_empty() {
        let what = match format {
            Format::Mot => "no sequence folders (sub-folders with a seqinfo.ini)",
            Format::Jrdb => "no JRDB sequences",
        };
        return Err(DataError::invalid(root, what));
    }
    Ok(names)
}

/// The sequences of `root` that `--seqs` selects: all of them when `seqs` is empty, else `seqs`
/// in the given order. A name that is not under `root` is an error naming `root` and listing
/// the names found.
pub fn select_sequences(
    root: &Path,
    format: Format,
    options: &ReadOptions,
    seqs: &[String],
) -> Result<Vec<String>> {
    let all = sequence_names(root, format, options)?;
    if let Some(unknown) = seqs.iter().find(|s| !all.contains(s)) {
        let message = format!("no sequence `{unknown}` (found: {})", all.join(", "));
        return Err(DataError::invalid(root, message));
    }
    Ok(if seqs.is_empty() { all } else { seqs.to_vec() })
}

/// Reads sequence `name` of `root`.
pub fn read_sequence(
    root: &Path,
    name: &str,
    format: Format,
    options: &ReadOptions,
) -> Result<Loaded> {
    match format {
        Format::Mot => read_mot_sequence(&root.join(name), options),
        Format::Jrdb => read_jrdb_sequence(root, name, options),
    }
}

/// Reads the sequences `names` of `root` (all of them when `None`).
pub fn read_dataset(
    root: &Path,
    format: Format,
    names: Option<&[String]>,
    options: &ReadOptions,
) -> Result<Vec<Loaded>> {
    let all;
    let names = match names {
        Some(n) => n,
        None => {
            all = sequence_names(root, format, options)?;
            &all
        }
    };
    names
        .iter()
        .map(|n| read_sequence(root, n, format, options))
        .collect()
}

/// Splits `names` into training and validation: the validation sequences are `val`, all of
/// which must be among `names` (an unknown name is an error naming `root`).
pub fn split_by_names(root: &Path, names: &[String], val: &[String]) -> Result<Split> {
    if let Some(missing) = val.iter().find(|v| !names.contains(v)) {
        return Err(DataError::invalid(
            root,
            format!("validation sequence `{missing}` is not in the data set"),
        ));
    }
    let train: Vec<String> = names.iter().filter(|n| !val.contains(n)).cloned().collect();
    if train.is_empty() {
        return Err(DataError::invalid(
            root,
            "every sequence is in the validation list: nothing to train on",
        ));
    }
    Ok(Split {
        train,
        val: val.to_vec(),
    })
}

/// Parses a name list (see the module documentation). `path` is used in error messages.
pub fn parse_name_list(text: &str, path: &Path) -> Result<Vec<String>> {
    let mut names: Vec<String> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let name = line.trim();
        if name.is_empty() || name.starts_with('#') || (i == 0 && name.eq_ignore_ascii_case("name"))
        {
            continue;
        }
        if name.contains(['/', '\\']) || name == "." || name == ".." {
            return Err(DataError::parse(
                path,
                i + 1,
                format!("`{name}` is not a sequence name"),
            ));
        }
        if names.iter().any(|n| n == name) {
            return Err(DataError::parse(
                path,
                i + 1,
                format!("`{name}` is listed twice"),
            ));
        }
        names.push(name.to_string());
    }
    Ok(names)
}

/// Reads a name list file.
pub fn read_name_list(path: &Path) -> Result<Vec<String>> {
    parse_name_list(&crate::text::read_text(path)?, path)
}

fn sub_folders(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        if entry.path().is_dir() {
            out.push(entry.file_name().to_string_lossy().into_owned());
        }
    }
    Ok(out)
}

fn json_stems(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let path = entry.map_err(|e| DataError::io(dir, e))?.path();
        if let (Some("json"), Some(stem)) =
            (path.extension().and_then(|e| e.to_str()), path.file_stem())
        {
            out.push(stem.to_string_lossy().into_owned());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::jrdb::tests::{fixture as jrdb_fixture, label};
    use crate::dataset::mot::tests::fixture as mot_fixture;
    use crate::format::jrdb::StitchedFrame;
    use crate::geometry::BBox;
    use proptest::prelude::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn mot_root_lists_reads_and_splits() {
        let root = tempfile::tempdir().unwrap();
        for name in ["b", "a", "c"] {
            mot_fixture(&root.path().join(name), 2, "1,1,0,0,4,5\n");
        }
        std::fs::create_dir_all(root.path().join("not-a-sequence")).unwrap();
        std::fs::write(root.path().join("a.preview.png"), b"x").unwrap();
        assert_eq!(detect_format(root.path()), Format::Mot);
        let opts = ReadOptions::default();
        let all = sequence_names(root.path(), Format::Mot, &opts).unwrap();
        assert_eq!(all, names(&["a", "b", "c"]));
        assert_eq!(
            read_dataset(root.path(), Format::Mot, None, &opts)
                .unwrap()
                .len(),
            3
        );
        let split = split_by_names(root.path(), &all, &names(&["b"])).unwrap();
        assert_eq!(
            split,
            Split {
                train: names(&["a", "c"]),
                val: names(&["b"])
            }
        );
        let err = split_by_names(root.path(), &all, &names(&["zz"]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("zz"), "{err}");
        assert!(split_by_names(root.path(), &all, &all).is_err());
    }

    #[test]
    fn jrdb_root_lists_and_reads() {
        let root = tempfile::tempdir().unwrap();
        let frames = vec![StitchedFrame {
            frame: 0,
            image: "000000.jpg".into(),
            labels: vec![label(1, BBox::new(1.0, 1.0, 3.0, 3.0), None)],
        }];
        jrdb_fixture(root.path(), JRDB_VALIDATION[0], 2, &frames);
        jrdb_fixture(root.path(), "bytes-cafe-2019-02-07_0", 2, &frames);
        assert_eq!(detect_format(root.path()), Format::Jrdb);
        let all = sequence_names(root.path(), Format::Jrdb, &ReadOptions::default()).unwrap();
        assert_eq!(all.len(), 2);
        let val = names(&[JRDB_VALIDATION[0]]);
        let split = split_by_names(root.path(), &all, &val).unwrap();
        assert_eq!(split.train, names(&["bytes-cafe-2019-02-07_0"]));
        let loaded = read_dataset(
            root.path(),
            Format::Jrdb,
            Some(&split.val),
            &ReadOptions::default(),
        )
        .unwrap();
        assert_eq!(loaded[0].sequence.annotation_count(), 1);
    }

    #[test]
    fn empty_roots_are_errors() {
        let root = tempfile::tempdir().unwrap();
        let err = sequence_names(root.path(), Format::Mot, &ReadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("no sequence folders"), "{err}");
        assert!(
            sequence_names(
                &root.path().join("missing"),
                Format::Mot,
                &ReadOptions::default()
            )
            .is_err()
        );
    }

    #[test]
    fn name_lists() {
        let p = Path::new("val.txt");
        assert_eq!(
            parse_name_list("name\nMOT17-02\n\n# c\n MOT17-04 \n", p).unwrap(),
            names(&["MOT17-02", "MOT17-04"])
        );
        assert!(
            parse_name_list("a\n../b\n", p)
                .unwrap_err()
                .to_string()
                .contains("val.txt:2")
        );
        assert!(
            parse_name_list("a\na\n", p)
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
    }

    proptest! {
        #[test]
        fn name_list_parser_never_panics(text in "[a-z0-9_/.# \n-]{0,120}") {
            if let Ok(list) = parse_name_list(&text, Path::new("l")) {
                prop_assert!(list.iter().all(|n| !n.is_empty() && !n.contains('/')));
            }
        }
    }
}
