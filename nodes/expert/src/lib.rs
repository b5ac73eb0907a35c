//! The expert driver (DESIGN.md §4): Reeds-Shepp curves, Hybrid A*, a speed profile
//! tracked by a finite-horizon LQR, the paper's epsilon-noise behaviour policy and the
//! priority rule between the two cars.

pub mod path;
pub mod lqr;
pub mod path_builder;
pub mod speed_profile;
pub mod tracker;
pub mod noise;

pub use path::{Path, PathPoint};
pub use lqr::{LqrError, LqrWeights};
pub use path_builder::PathBuilder;
pub use speed_profile::{SpeedProfile, SpeedProfileConfig};
pub use noise::{BehaviourPolicy, NoiseError, Selection};
pub use tracker::{TrackError, TrackPhase, Tracker, TrackerConfig, TrackingErrors};
