//! The expert driver (DESIGN.md §4): Reeds-Shepp curves, Hybrid A*, a speed profile
//! tracked by a finite-horizon LQR, the paper's epsilon-noise behaviour policy and the
//! priority rule between the two cars.

pub mod collision;
pub mod driver;
pub mod episode;
pub mod fixtures;
pub mod heuristic;
pub mod hybrid_astar;
pub mod lqr;
pub mod noise;
pub mod path;
pub mod path_builder;
pub mod reeds_shepp;
pub mod speed_profile;
pub mod tracker;

pub use driver::{
    ClearanceSpeed, DriverInput, DriverStatus, ExpertConfig, ExpertDriver, ExpertError, ExpertOutput, HoldShortConfig,
    OtherVehicle, PathPlanner, Priority,
};
pub use episode::{ExpertPair, sweep_zone};
pub use hybrid_astar::{PlanError, PlanStats, Planner, PlannerConfig, SearchDirection};
pub use lqr::{LqrError, LqrWeights};
pub use noise::{BehaviourPolicy, HoldNoise, NoiseError, Selection};
pub use path::{Path, PathPoint};
pub use path_builder::PathBuilder;
pub use reeds_shepp::{RsPath, RsSegment, SegmentKind};
pub use speed_profile::{SpeedProfile, SpeedProfileConfig};
pub use tracker::{TrackError, TrackPhase, Tracker, TrackerConfig, TrackingErrors};
