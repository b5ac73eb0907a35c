//! The sim node's run summary (`summary_path` of its params): what a graph run did,
//! per episode. The evaluation through the graph and the tests read it.

use seg_world::{Pose2, TaskType};
use serde::{Deserialize, Serialize};

/// One finished episode, as the sim saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Run-wide episode number.
    pub episode: u32,
    /// Task type, slot, index in the cell and scenario seed.
    pub task_type: TaskType,
    pub slot: u8,
    pub index: u32,
    pub seed: u64,
    /// `success`, `target_failure`, `collision` or `timeout`.
    pub outcome: String,
    /// Steps taken.
    pub ticks: u32,
    /// Final rear-axle poses.
    pub ev_final: Pose2,
    pub ov_final: Option<Pose2>,
    /// The EV's executed actions, one per tick (`[accel, steer, gear]`).
    pub ev_actions: Vec<[f64; 3]>,
}

/// The run's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub episodes: Vec<EpisodeSummary>,
    /// Total steps over all episodes.
    pub ticks: u64,
    /// Wall time of the episodes (readiness wait excluded), seconds.
    pub wall_s: f64,
}
