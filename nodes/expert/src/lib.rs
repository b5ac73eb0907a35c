//! The expert driver (DESIGN.md §4): Reeds-Shepp curves, Hybrid A*, a speed profile
//! tracked by a finite-horizon LQR, the paper's epsilon-noise behaviour policy and the
//! priority rule between the two cars.

pub mod path;

pub use path::{Path, PathPoint};
