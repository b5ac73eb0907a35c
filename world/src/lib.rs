//! The SEG-Parking world (DESIGN.md §2): a 2D top-down parking lot with a kinematic
//! bicycle for each car, exact oriented-box collisions (parry2d), scenarios for the
//! paper's three task types, episode outcomes, metrics and the reward.
//!
//! No I/O and no zenoh here: the node crate wraps this library. The entry point is
//! [`Env`]: `Env::new(EnvConfig::default())`, `reset(&Scenario::generate(..))`, then
//! `step(ev_action, ov_action)` until `StepStatus::done` is set.

#![warn(missing_docs)]

pub mod env;
pub mod geometry;
pub mod grid;
pub mod lot;
pub mod metrics;
pub mod obstacles;
pub mod reward;
pub mod scenario;
pub mod seeds;
pub mod vehicle;

pub use env::{Collision, Env, EnvConfig, StepStatus, TerminationConfig};
pub use geometry::{Obb, Pose2, wrap_angle};
pub use grid::{ActionGrid, Executor, Quantizer};
pub use lot::{Lot, LotConfig, Region, Row, SLOT_COUNT, Slot};
pub use metrics::{EpisodeResult, Metrics, MetricsRow, Outcome, wilson95};
pub use obstacles::{Agent, ObstacleKind, StaticObstacle, World};
pub use reward::{RewardConfig, RewardTerms};
pub use scenario::{Scenario, ScenarioConfig, TaskType};
pub use vehicle::{Action, Gear, VehicleParams, VehicleState};

/// Errors of the world library.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A slot number outside the lot.
    #[error("slot S{index} does not exist (the lot has S1..S{count})")]
    BadSlot {
        /// The slot asked for.
        index: u8,
        /// How many slots the lot has.
        count: usize,
    },
    /// A scenario that cannot be run (inconsistent, or colliding at the start).
    #[error("invalid scenario: {0}")]
    Scenario(String),
    /// A task type name other than `i`, `ii`, `iii`.
    #[error("unknown task type {0:?} (expected i, ii or iii)")]
    BadTaskType(String),
}
