//! The SEG-Parking world (DESIGN.md §2): a 2D top-down parking lot with a kinematic
//! bicycle for each car, exact oriented-box collisions (parry2d), scenarios for the
//! paper's three task types, episode outcomes, metrics and the reward.
//!
//! No I/O and no zenoh here: the node crate wraps this library.

pub mod geometry;
pub mod lot;
pub mod vehicle;
pub mod grid;
pub mod obstacles;

pub use geometry::{wrap_angle, Obb, Pose2};
pub use lot::{Lot, LotConfig, Region, Row, Slot, SLOT_COUNT};
pub use vehicle::{Action, Gear, VehicleParams, VehicleState};
pub use obstacles::{Agent, ObstacleKind, StaticObstacle, World};

/// Errors of the world library.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("slot S{index} does not exist (the lot has S1..S{count})")]
    BadSlot { index: u8, count: usize },
    #[error("invalid scenario: {0}")]
    Scenario(String),
}
