//! The expert driver (DESIGN.md §4): Reeds-Shepp curves, Hybrid A*, a speed profile
//! tracked by a finite-horizon LQR, the paper's epsilon-noise behaviour policy and the
//! priority rule between the two cars.

pub mod path;
pub mod lqr;
pub mod path_builder;
pub mod speed_profile;
pub mod tracker;
pub mod noise;
pub mod driver;
pub mod episode;
pub mod reeds_shepp;
pub mod collision;
pub mod heuristic;
pub mod hybrid_astar;
pub mod fixtures;
pub mod node;

pub use path::{Path, PathPoint};
pub use lqr::{LqrError, LqrWeights};
pub use path_builder::PathBuilder;
pub use speed_profile::{SpeedProfile, SpeedProfileConfig};
pub use noise::{BehaviourPolicy, NoiseError, Selection};
pub use tracker::{TrackError, TrackPhase, Tracker, TrackerConfig, TrackingErrors};
pub use driver::{
    ClearanceSpeed, DriverInput, DriverStatus, ExpertConfig, ExpertDriver, ExpertError, ExpertOutput, HoldShortConfig, OtherVehicle,
    PathPlanner, Priority,
};
pub use episode::{run_episode, sweep_zone, ExpertPair};
pub use hybrid_astar::{PlanError, PlanStats, Planner, PlannerConfig, SearchDirection};
pub use reeds_shepp::{RsPath, RsSegment, SegmentKind};
