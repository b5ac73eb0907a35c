//! Small pieces that every SEG-Parking binary shares and that need neither zenoh nor
//! libtorch, so that any crate can use them.
//!
//! - [`logging`]: the one tracing set-up of every binary (filter, stderr, colours only
//!   on a terminal).
//! - [`color`]: the speed colour ramp of the PNGs and the viewer.
//! - [`bench`]: the benchmarks' one harness (bench mode, filters, order statistics).
//! - [`bins`]: where the workspace's other binaries are (beside the running one).
//! - [`params`]: params files and `--set key=value` overrides into serde structs.
//! - [`snapshot`]: snapshot tests of rendered text (tables, reports) against committed files.

pub mod bench;
pub mod bins;
pub mod color;
pub mod logging;
pub mod params;
pub mod snapshot;
