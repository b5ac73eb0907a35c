//! SEG-Parking's MCAP files (DESIGN.md §6, "Recorder"), without transport: the recorder
//! node and the `seg-bag` tool (`nodes/recorder`, crate `seg-recorder`) write and read
//! them with this crate, and so do the data set builder and the viewer's replay.
//!
//! - [`writer::BagWriter`]: writes MCAP files the way the recorder does (`ros2`
//!   profile, zstd chunks flushed as soon as they close, one channel per topic with its
//!   `ros2msg` schema, metadata records).
//! - [`reader::Bag`]: opens a file or a folder of files and iterates messages in
//!   log-time (= sim-time) order, raw or decoded as a seg-msgs type; reads unfinalised
//!   files up to their last complete chunk, with a warning.
//! - [`recover::recover`]: rewrites the readable part of a truncated file as a valid
//!   MCAP.
//! - [`info::BagInfo`]: what `seg-bag info` shows (topics, counts, sim-time span,
//!   episodes and their outcomes).
//! - [`types`]: the seg-msgs types, their schemas and where their stamps are.
//!
//! File layout (see the README): channel topic = the zenoh key with the namespace
//! removed (`seg/w0/ego/state` -> `/ego/state`); message encoding `cdr`; schema
//! encoding `ros2msg`, schema name = ROS 2 type name; log time = publish time = the
//! message's sim-time stamp in nanoseconds.

pub mod error;
pub mod info;
mod lengths;
pub mod reader;
pub mod recover;
pub mod scan;
pub mod synth;
pub mod types;
pub mod writer;

pub use error::BagError;
pub use info::BagInfo;
pub use reader::{Bag, BagFile, BagMessage, ChannelInfo, FileState, Messages, Stamped, TopicSummary, Typed};
pub use recover::{RecoverReport, recover};
pub use writer::{BagWriter, ChannelId, ChannelKind, WriteSummary, WriterOptions};
