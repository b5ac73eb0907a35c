//! The data set builder (`seg-train dataset`): MCAP recordings of the node graph ->
//! transitions `(s_t, a_t, r_t, s_t+1, done_t+1)` in the file layout of [`crate::data`].
//!
//! The steps, each in its own module:
//!
//! - [`read`]: every message of each MCAP file, grouped by `(episode, tick)`; a truncated
//!   file is read up to its last complete chunk (with a warning naming it); scans, which
//!   carry no episode or tick, are matched to their tick by stamp.
//! - [`episode`]: one episode's consistency checks (START and END events, every per-tick
//!   message present exactly once, status flags), a replay of the episode in
//!   `seg_world::Env` with the recorded commands (which checks that the recorded actions
//!   produced the recorded states, and gives the terminal state `s_K`, which the graph
//!   does not publish as a tick), and the lidar scan of `s_K` (`seg_lidar::Lidar`).
//! - [`build`]: the states (`seg_lidar` semantics: `K`-stack padded at the start by
//!   repeating the first scan, `p_t` from [`seg_lidar::observation::target_in_ev_frame`],
//!   `m_t = (v, dv/dt, steering angle)`), rewards recomputed with `seg_world::reward` and the configured
//!   constants, done flags, and the summary.
//! - [`summary`]: the JSON summary ([`BuildSummary`], stored in the file's header next
//!   to [`crate::data::DatasetMeta`]) and its text form.
//! - [`cli`]: `seg-train dataset RECORDINGS... --out FILE` and `--info FILE`.
//!
//! Policy for bad input (see the crate README, "Data set format"): a missing path is an
//! error naming it; an episode cut off (no END event), or with a per-tick message
//! missing or twice, inconsistent status flags, or a replay that does not reproduce the
//! recorded states, is **dropped with a warning** naming the file, episode, tick and
//! topic, and counted per reason in the summary; `--strict` turns any drop into an
//! error.

pub mod build;
pub mod cli;
pub mod episode;
pub mod keep;
pub mod read;
pub mod summary;

#[cfg(test)]
mod tests;

pub use build::{BuildOptions, BuildOutput, build, build_keeping, write};
pub use cli::{DatasetArgs, run_cli};
pub use keep::KeepHolds;
pub use summary::{BUILD_META_KEY, BuildSummary, DropReason, read_summaries};

use seg_world::{EnvConfig, RewardConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Errors of the data set builder. Every variant about a file names it.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Opening or reading a recording (names the path).
    #[error(transparent)]
    Bag(#[from] seg_bag::BagError),
    /// A file system error.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A folder without `.mcap` files.
    #[error("{} holds no .mcap file", path.display())]
    NoFiles {
        /// The folder.
        path: PathBuf,
    },
    /// No recordings were given.
    #[error("no recordings given")]
    NoInput,
    /// The configuration (file, `--set`, or a value out of range).
    #[error("dataset config: {0}")]
    Config(String),
    /// An episode that is dropped, in `--strict` mode.
    #[error("{} episode {episode}: {reason} (--strict: no episode may be dropped)", file.display())]
    Dropped {
        /// The recording.
        file: PathBuf,
        /// The episode number in the recording.
        episode: u32,
        /// What is wrong (names the tick and topic where one is at fault).
        reason: String,
    },
    /// Episodes whose scans have different shapes cannot share one data set.
    #[error("{} episode {episode}: {what} is {got}, earlier episodes have {expected}", file.display())]
    Mismatch {
        /// The recording.
        file: PathBuf,
        /// The episode number in the recording.
        episode: u32,
        /// Which quantity (`beams per scan`, `range_max`).
        what: &'static str,
        /// Its value in this episode.
        got: String,
        /// Its value before.
        expected: String,
    },
    /// Nothing usable was found.
    #[error("no transitions: {0}")]
    Empty(String),
    /// The data set file (writing, or reading its header).
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
}

/// Builder configuration (`--config FILE` TOML, then `--set key=value`; every key
/// optional, unknown keys are errors).
///
/// `reward` is what the data set's rewards are computed with; change it to rebuild
/// with other constants without re-collecting. `env` is the world the recording was
/// made in (the simulator's `EnvConfig`, default unless the graph changed it): the
/// replay runs in it, and `env.reward` is only used to check the recorded reward terms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Scans per state `K` (DESIGN.md §3, *default* 4).
    pub k: usize,
    /// Store each state's `K - 1` older scans redrawn as seen from its own lidar pose
    /// (`seg_lidar::warp`, the observation's `motion_compensate`): the differences then
    /// show what moved, not the EV's own motion. Each state has its own stack, so the
    /// frames grow about `K`-fold. False (the default): the raw scans, shared.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub motion_compensate: bool,
    /// Reward constants of the data set (`reward.c_goal`, `reward.lambda`, ...).
    pub reward: RewardConfig,
    /// The recording's world (for the replay).
    pub env: EnvConfig,
    /// Largest difference between a replayed and a recorded state (m, rad, m/s, m/s^2)
    /// that still counts as the same; larger drops the episode. Same build, same
    /// machine: the replay is bit-identical, the tolerance only absorbs libm
    /// differences between machines.
    pub replay_tolerance: f64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            k: seg_lidar::ObservationConfig::default().k,
            motion_compensate: false,
            reward: RewardConfig::default(),
            env: EnvConfig::default(),
            replay_tolerance: 1e-6,
        }
    }
}

impl DatasetConfig {
    /// Defaults, then the TOML file (if any), then the `key=value` overrides (dotted
    /// keys reach into tables); checked with [`Self::validate`]. Errors name the file
    /// (and line) or the override, and the key.
    pub fn load(file: Option<&std::path::Path>, sets: &[String]) -> Result<Self, DatasetError> {
        let cfg: Self = seg_common::params::load_params(file, sets).map_err(|e| DatasetError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Range checks of every part.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |m: String| DatasetError::Config(m);
        seg_lidar::ObservationConfig { k: self.k, motion_compensate: self.motion_compensate }
            .validate()
            .map_err(|e| bad(e.to_string()))?;
        self.reward.validate().map_err(|e| bad(e.to_string()))?;
        self.env.validate().map_err(|e| bad(format!("env: {e}")))?;
        if !(self.replay_tolerance.is_finite() && self.replay_tolerance >= 0.0) {
            return Err(bad(format!("replay_tolerance must be finite and >= 0, got {}", self.replay_tolerance)));
        }
        Ok(())
    }
}
