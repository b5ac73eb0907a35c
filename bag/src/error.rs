//! The library's error type.

use std::path::PathBuf;

/// What can go wrong reading, writing or recovering a recording.
///
/// Every variant that concerns a file names its path.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file or folder does not exist or cannot be opened.
    #[error("cannot open {}: {source}", path.display())]
    Open {
        /// The path given.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file cannot be created (for writing).
    #[error("cannot create {}: {source}", path.display())]
    Create {
        /// The path given.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A folder holds no `*.mcap` file.
    #[error("{} holds no .mcap file", path.display())]
    NoFiles {
        /// The folder.
        path: PathBuf,
    },
    /// An I/O error while reading or writing an open file.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error("{} is not an MCAP file (bad magic bytes)", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP library reported an error (a malformed record, a write failure, ...).
    #[error("MCAP error in {}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The MCAP error.
        source: mcap::McapError,
    },
    /// A topic that is not in the recording.
    #[error("{} has no topic {topic:?} (topics: {})", path.display(), available.join(", "))]
    UnknownTopic {
        /// The recording (file or folder).
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// The topics it has.
        available: Vec<String>,
    },
    /// A topic whose channel carries another type than the one asked for.
    #[error("{}: topic {topic:?} carries {found:?}, not {expected}", path.display())]
    TypeMismatch {
        /// The recording.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The type asked for.
        expected: &'static str,
        /// The channel's schema name (empty for a channel without schema).
        found: String,
    },
    /// A payload that does not decode as its channel's type.
    #[error("{}: message on {topic:?} at log time {log_time_ns} ns does not decode as {type_name}: {source}", path.display())]
    Decode {
        /// The recording.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The type it should have been.
        type_name: String,
        /// The message's log time.
        log_time_ns: u64,
        /// The codec's error.
        source: Box<seg_msgs::DecodeError>,
    },
    /// A message could not be encoded (a string with a NUL, ...).
    #[error("cannot encode a {type_name} for {topic:?}: {source}")]
    Encode {
        /// The topic.
        topic: String,
        /// The type.
        type_name: &'static str,
        /// The codec's error.
        source: seg_msgs::EncodeError,
    },
    /// A message references a channel the writer was not told about.
    #[error("{}: unknown channel id {id}", path.display())]
    UnknownChannel {
        /// The file.
        path: PathBuf,
        /// The channel id.
        id: u16,
    },
}

impl BagError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BagError::Io { path: path.into(), source }
    }

    pub(crate) fn mcap(path: impl Into<PathBuf>, source: mcap::McapError) -> Self {
        BagError::Mcap { path: path.into(), source }
    }
}
