//! Typed errors of the data crate. Every variant names the file, and the line where one applies.

use std::path::PathBuf;

/// Result alias of the data crate.
pub type Result<T> = std::result::Result<T, DataError>;

/// Anything that can go wrong while reading or writing data.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be opened, read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error, already part of the message (so not a `source()`,
        /// which `{:#}` would print a second time).
        error: std::io::Error,
    },
    /// A line of a text file is malformed.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// The file is malformed as a whole (a missing key, an invalid structure).
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl DataError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            error,
        }
    }

    /// A malformed line `line` (1-based) of `path`.
    pub fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }

    /// A file or folder that is invalid as a whole.
    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cause_of_a_file_error_is_printed_once() {
        let cause = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let err = anyhow::Error::new(DataError::io("gt/gt.txt", cause));
        // `{:#}` is how the binaries print: the message and every `source()` after it.
        assert_eq!(format!("{err:#}"), "gt/gt.txt: no such file");
    }
}
