//! The error type of the Tracklet Management.

use thiserror::Error;

use crate::frame_outputs::OutputSource;

/// Everything that can go wrong when configuring or driving the Tracklet Management.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InferError {
    /// A tracking mode string that is not one of the four modes.
    #[error("invalid tracking mode `{given}`: expected one of e2e, tbd, ensemble, auto")]
    InvalidMode {
        /// The string that was given.
        given: String,
    },
    /// A configuration value outside its valid range.
    #[error("invalid configuration: `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// Name of the offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
    /// The decoder did not return one FlexiTrack output per live tracklet.
    #[error("frame {frame}: expected {expected} track outputs (one per live tracklet), got {got}")]
    TrackOutputCount {
        /// Frame index within the sequence (0-based).
        frame: u64,
        /// Number of live tracklets.
        expected: usize,
        /// Number of track outputs given.
        got: usize,
    },
    /// A decoder output with a non-finite or out-of-range value.
    #[error("frame {frame}: {kind} output {index}: {reason}")]
    InvalidOutput {
        /// Frame index within the sequence (0-based).
        frame: u64,
        /// Which list the output is in.
        kind: OutputSource,
        /// Its position in that list.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The assignment solver rejected a cost matrix.
    #[error("assignment failed: {0}")]
    Assignment(String),
    /// The network could not be loaded or run.
    #[error("{path}: {message}")]
    Network {
        /// The checkpoint (or file in it) concerned.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A frame model failed in a way that is not tied to a file.
    #[error("frame model: {0}")]
    Model(String),
    /// A data set could not be read (the message names the file, and the line where one
    /// applies). Kept as text so that the error stays `Clone` and comparable.
    #[error("{0}")]
    Data(String),
    /// A tracker configuration file could not be parsed (the message has line and column).
    #[error("{}: {message}", path.display())]
    ConfigFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A file or folder could not be created, written or listed.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file or folder.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A frame's image does not fit its sequence.
    #[error("sequence {sequence}, frame {frame}: {message}")]
    Frame {
        /// Sequence name.
        sequence: String,
        /// Frame number as the data set writes it.
        frame: u32,
        /// What is wrong.
        message: String,
    },
    /// A `--checkpoint` path that is not a run folder or a checkpoint folder.
    #[error("{}: {message}", path.display())]
    Checkpoint {
        /// The path given.
        path: std::path::PathBuf,
        /// What is wrong with it.
        message: String,
    },
}

impl From<omnitrack_data::DataError> for InferError {
    fn from(e: omnitrack_data::DataError) -> Self {
        Self::Data(e.to_string())
    }
}

impl InferError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<std::path::PathBuf>, e: &std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}

/// `Result` with [`InferError`].
pub type Result<T> = std::result::Result<T, InferError>;

/// Checks that `value` is finite and lies in `[lo, hi]`.
pub(crate) fn check_range(field: &'static str, value: f64, lo: f64, hi: f64) -> Result<()> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(InferError::InvalidConfig {
            field,
            value,
            reason: range_reason(lo, hi),
        })
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(field: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(InferError::InvalidConfig {
            field,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Checks that a count is at least 1.
pub(crate) fn check_at_least_one(field: &'static str, value: usize) -> Result<()> {
    if value >= 1 {
        Ok(())
    } else {
        Err(InferError::InvalidConfig {
            field,
            value: value as f64,
            reason: "must be at least 1",
        })
    }
}

fn range_reason(lo: f64, hi: f64) -> &'static str {
    if lo == 0.0 && hi == 1.0 {
        "must lie in [0, 1]"
    } else {
        "out of range"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checks_reject_nan_and_outliers() {
        assert!(check_range("x", 0.5, 0.0, 1.0).is_ok());
        assert!(check_range("x", f64::NAN, 0.0, 1.0).is_err());
        let err = check_range("tau", 1.5, 0.0, 1.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid configuration: `tau` = 1.5: must lie in [0, 1]"
        );
        assert!(check_positive("w", 0.0).is_err());
        assert!(check_positive("w", f64::INFINITY).is_err());
        assert!(check_positive("w", 3.0).is_ok());
    }
}
