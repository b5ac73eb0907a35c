//! seg-launch: starts a node graph described in a TOML file, wires the nodes to each
//! other over zenoh, streams and stores their logs, restarts them per policy and shuts
//! them down together. See `launch/README.md` for the file format and exit codes.
//!
//! The pieces, in the order a run uses them:
//! - [`graph::load`]: read the file ([`config`]), apply `--set` ([`overrides`]), check
//!   everything and resolve it into a [`Graph`]; every mistake is a [`ConfigError`]
//!   naming file, line:column and key.
//! - [`LaunchPlan::new`]: choose zenoh ports ([`zenoh`]) and build the command lines;
//!   [`LaunchPlan::write_files`] fills the run directory.
//! - [`Supervisor::run`]: start, watch, respawn and stop the processes; returns a
//!   [`RunReport`] whose [`RunReport::exit_code`] is the launcher's.

pub mod config;
pub mod error;
pub mod graph;
pub mod output;
pub mod overrides;
pub mod supervisor;
pub mod zenoh;

pub use error::{ConfigError, Diagnostic, Origin};
pub use graph::{ExecutableLookup, Graph, LoadOptions, Node};
pub use supervisor::{ExitKind, LaunchPlan, NodeReport, Outcome, RunReport, SetupError, StopHandle, Supervisor};

/// Exit code: the graph is done.
pub const EXIT_OK: i32 = 0;
/// Exit code: a required node failed.
pub const EXIT_NODE_FAILED: i32 = 1;
/// Exit code: bad configuration or the run directory could not be set up; nothing ran.
pub const EXIT_CONFIG: i32 = 2;
/// Exit code: interrupted by SIGINT or SIGTERM.
pub const EXIT_INTERRUPTED: i32 = 130;
