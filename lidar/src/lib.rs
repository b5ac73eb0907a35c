//! 2D lidar of the ego vehicle (EV) and the builder of the learning state `s_t`
//! (DESIGN.md §3, paper §III "State Space").
//!
//! - [`Lidar`] casts `L` beams over 360 degrees from the EV box centre against the
//!   static world (walls and parked cars) and the dynamic boxes passed in (the OV). The
//!   EV is never part of the casting set, so it never sees itself. Ray-box tests are
//!   exact; see [`cast`] for the method and [`reference`](mod@reference) for the parry2d-based
//!   candidates it was benchmarked against (and is tested against).
//! - [`Scan`] holds the ranges in the `sensor_msgs/LaserScan` layout.
//! - [`ObservationBuilder`] keeps the last `K` scans in a ring buffer and builds
//!   [`Observation`] = (`D_t`, `p_t`, `m_t`).
//!
//! The casting and state code has no I/O and no transport; the crate `seg-lidar-node`
//! (`nodes/lidar`) wraps it as the graph's lidar node (`seg-lidar node`, over zenoh).

pub mod cast;
pub mod config;
pub mod fixtures;
pub mod observation;
pub mod reference;
pub mod scan;
pub mod warp;

pub use cast::{Lidar, box_center};
pub use config::LidarConfig;
pub use observation::{Observation, ObservationBuilder, ObservationConfig};
pub use reference::{ParryBvhScene, scan_parry_brute_force};
pub use scan::{LaserScanFields, Scan};

/// Errors of the lidar library.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LidarError {
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A scan with the wrong number of beams was given to the observation builder.
    #[error("scan has {got} beams, the observation builder expects {expected}")]
    BeamCount { expected: usize, got: usize },
}
