//! Content hashes of a checkpoint's record files (`model.mpk`, `optimizer.mpk`), kept in the
//! checkpoint's `state.json`, so that a damaged or swapped file is refused, naming it, before it
//! is loaded: a damaged network record whose layout still fits would load as another network
//! without a word ([`crate::record_layout`] checks the layout, not the values).
//!
//! SHA-256: one pass at disk speed over a few megabytes, and no other dependency. The
//! algorithm is recorded beside the hashes. Checkpoints written before hashes were recorded
//! have none and are read unchecked.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The algorithm of the hashes this version writes and checks.
pub(crate) const HASH_ALGORITHM: &str = "sha256";

/// The hashes of a checkpoint's record files, by file name.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordHashes {
    /// The algorithm, `sha256`.
    pub algorithm: String,
    /// Lower-case hexadecimal hash of each file, by its name in the checkpoint folder.
    pub files: BTreeMap<String, String>,
}

/// Why a record file cannot be used: the file and the problem.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct RecordFileError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub problem: RecordFileProblem,
}

/// What is wrong with a record file.
#[derive(Debug, thiserror::Error)]
pub enum RecordFileProblem {
    /// It cannot be read.
    #[error("{0}")]
    Io(std::io::Error),
    /// It is not the file its `state.json` recorded.
    #[error(
        "its content differs from the {0} hash in the checkpoint's state.json (the file is \
         damaged, truncated or from another checkpoint)"
    )]
    Differs(String),
    /// The hashes were written with an algorithm this version does not know.
    #[error(
        "the checkpoint's state.json records `{0}` hashes; only {HASH_ALGORITHM} can be checked"
    )]
    UnknownAlgorithm(String),
}

impl RecordHashes {
    /// The hashes of `files`, each a file name and its content.
    pub fn of(files: &[(&str, &[u8])]) -> Self {
        let files = files
            .iter()
            .map(|(name, bytes)| (name.to_string(), hex_sha256(bytes)))
            .collect();
        Self {
            algorithm: HASH_ALGORITHM.to_string(),
            files,
        }
    }
}

/// Reads the record file `name` of the checkpoint folder `dir`, and checks it against its hash
/// when `hashes` (from the folder's `state.json`) records one.
pub fn read_record_file(
    dir: &Path,
    name: &str,
    hashes: Option<&RecordHashes>,
) -> Result<Vec<u8>, RecordFileError> {
    let path = dir.join(name);
    match std::fs::read(&path) {
        Ok(bytes) => check_record_file(&path, &bytes, hashes).map(|()| bytes),
        Err(e) => Err(RecordFileError {
            path,
            problem: RecordFileProblem::Io(e),
        }),
    }
}

/// Checks `bytes`, the content of the record file `path`, against the hash that `hashes` (from
/// its folder's `state.json`) records for the file's name, if any.
pub fn check_record_file(
    path: &Path,
    bytes: &[u8],
    hashes: Option<&RecordHashes>,
) -> Result<(), RecordFileError> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let problem = match hashes.and_then(|h| Some((&h.algorithm, h.files.get(name)?))) {
        None => return Ok(()),
        Some((algorithm, _)) if algorithm != HASH_ALGORITHM => {
            RecordFileProblem::UnknownAlgorithm(algorithm.clone())
        }
        Some((algorithm, expected)) if hex_sha256(bytes) != *expected => {
            RecordFileProblem::Differs(algorithm.clone())
        }
        Some(_) => return Ok(()),
    };
    Err(RecordFileError {
        path: path.to_path_buf(),
        problem,
    })
}

fn hex_sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(content: &[u8]) -> (tempfile::TempDir, RecordHashes) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("model.mpk"), content).unwrap();
        (dir, RecordHashes::of(&[("model.mpk", content)]))
    }

    #[test]
    fn the_hash_is_sha256() {
        // FIPS 180-2's example: SHA-256("abc").
        assert_eq!(
            RecordHashes::of(&[("a", b"abc")]).files["a"],
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn an_intact_file_is_read() {
        let (dir, hashes) = folder(b"record bytes");
        let bytes = read_record_file(dir.path(), "model.mpk", Some(&hashes)).unwrap();
        assert_eq!(bytes, b"record bytes");
    }

    #[test]
    fn a_changed_or_truncated_file_is_named() {
        let (dir, hashes) = folder(b"record bytes");
        for damaged in [&b"record bytez"[..], b"record"] {
            std::fs::write(dir.path().join("model.mpk"), damaged).unwrap();
            let err = read_record_file(dir.path(), "model.mpk", Some(&hashes)).unwrap_err();
            assert!(
                matches!(err.problem, RecordFileProblem::Differs(_)),
                "{err}"
            );
            let msg = err.to_string();
            assert!(msg.contains("model.mpk") && msg.contains("sha256"), "{msg}");
        }
    }

    #[test]
    fn files_without_a_hash_are_read_unchecked() {
        let (dir, hashes) = folder(b"record bytes");
        std::fs::write(dir.path().join("other.mpk"), b"x").unwrap();
        assert!(read_record_file(dir.path(), "other.mpk", Some(&hashes)).is_ok());
        std::fs::write(dir.path().join("model.mpk"), b"changed").unwrap();
        assert!(read_record_file(dir.path(), "model.mpk", None).is_ok());
    }

    #[test]
    fn an_unknown_algorithm_is_refused() {
        let (dir, mut hashes) = folder(b"record bytes");
        hashes.algorithm = "md4".into();
        let err = read_record_file(dir.path(), "model.mpk", Some(&hashes)).unwrap_err();
        assert!(err.to_string().contains("md4"), "{err}");
    }

    #[test]
    fn a_missing_file_is_named() {
        let (dir, hashes) = folder(b"record bytes");
        let err = read_record_file(dir.path(), "optimizer.mpk", Some(&hashes)).unwrap_err();
        assert!(err.to_string().contains("optimizer.mpk"), "{err}");
    }
}
