//! Typed errors of the evaluation library.

use omnitrack_data::DataError;

/// Result alias of the evaluation library.
pub type Result<T> = std::result::Result<T, EvalError>;

/// Anything that stops an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file or folder is missing or malformed; the message names it (and the line).
    #[error(transparent)]
    Data(#[from] DataError),
    /// The assignment solver rejected a matrix (it holds a NaN or an infinity).
    #[error("assignment failed: {0}")]
    Assignment(String),
    /// The worker threads could not be started.
    #[error("cannot start the evaluation threads: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
    /// Two evaluations cannot be compared sequence by sequence.
    #[error("cannot compare: {0}")]
    Compare(String),
}
