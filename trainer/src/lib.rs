//! SEG-Parking offline RL trainer (paper §IV-C, §V-A; DESIGN.md §7): BC pretraining of
//! the state encoder, then CQL with Wolpertinger targets, and the baselines SAC, SAC-N,
//! BC and TD3-BC on the same encoder and data.
//!
//! - [`data`]: the data set file format (the builder's output) and batches;
//! - [`dataset`]: the builder, MCAP recordings -> data set file (`seg-train dataset`);
//! - [`algo`]: the learners and their update rules;
//! - [`fit`]: the two-stage training loop with metrics, curves and checkpoints;
//! - [`config`]: the configuration (`--set key=value`);
//! - [`synthetic`]: a small synthetic data set in the real layout;
//!
//! The networks live in `seg-nets`, shared with the policy node.

#![warn(missing_docs)]

pub mod algo;
pub mod config;
pub mod data;
pub mod dataset;
pub mod fit;
pub mod plot;
pub mod synthetic;

pub use algo::{Algo, Learner, Metric, Stage, StateCache, StepStats};
pub use config::TrainConfig;
pub use data::{Batch, Dataset, DatasetArrays, DatasetMeta, States};

/// Errors of the trainer library.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Networks or checkpoints.
    #[error(transparent)]
    Net(#[from] seg_nets::NetError),
    /// The data set.
    #[error(transparent)]
    Data(#[from] data::DataError),
    /// The configuration.
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// Writing outputs.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A JSON file (a run's `summary.json`) that does not parse, or a value that does
    /// not serialise.
    #[error("{path}: JSON: {source}")]
    Json {
        /// The file.
        path: std::path::PathBuf,
        /// The parser's error (it names the line and column).
        source: serde_json::Error,
    },
    /// `device` names no device.
    #[error("device {0:?}: expected cpu, cuda or cuda:N")]
    Device(String),
    /// Training produced a non-finite loss.
    #[error("training diverged at step {step}: {what} is {value}")]
    Diverged {
        /// Gradient step (of its stage).
        step: u64,
        /// Which metric.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A broken invariant of the learners (a bug, not bad input), named.
    #[error("{0}")]
    Other(String),
}

/// The source revision of this build's checkout: `git describe --always --dirty` in
/// the crate's folder, or `unknown` when git or the repository is not there.
pub fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["-C", env!("CARGO_MANIFEST_DIR"), "describe", "--always", "--dirty"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".to_owned())
}
