//! Errors of the networks crate.

use std::path::PathBuf;

/// Everything that can go wrong building, running, saving or loading the networks.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// An architecture or normalisation setting that cannot work.
    #[error("invalid network configuration: {0}")]
    Config(String),
    /// An input tensor of the wrong shape.
    #[error("bad input: {0}")]
    Input(String),
    /// A libtorch error.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint file that is not a valid safetensors file or lacks its metadata.
    #[error("{path}: not a SEG checkpoint: {reason}")]
    BadCheckpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint whose architecture differs from what the caller needs.
    #[error("{path}: checkpoint {what} is {found}, expected {expected}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What differs (e.g. `K (scans per state)`, `tensor encoder.goal.weight shape`).
        what: String,
        /// What the caller needs.
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// A tensor the architecture needs is not in the checkpoint.
    #[error("{path}: checkpoint lacks tensor {name} (architecture mismatch?)")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor's full name.
        name: String,
    },
}

impl NetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }
}
