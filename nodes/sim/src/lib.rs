//! The simulator node library and the `seg-sim` command line.

pub mod node;
pub mod render;
pub mod report;
pub mod rollout;
pub mod scene;
