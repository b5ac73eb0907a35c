//! The simulator node library and the `seg-sim` command line. The episode harness
//! (rollout, tables, drawing) is `seg-eval`, re-exported here under its module names.

pub mod node;
pub use seg_eval::{render, report, rollout, scene};
