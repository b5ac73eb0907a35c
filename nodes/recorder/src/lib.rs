//! The recorder node and the `seg-bag` tool (DESIGN.md §6, "Recorder"): what of the
//! MCAP recordings needs zenoh. The files themselves (writer, reader, recover, info)
//! are `seg-bag`'s (`bag/`), which has no transport.
//!
//! - [`record`]: the recorder node (`seg-bag record`): every topic of a namespace into
//!   one MCAP file, chunks flushed as they close, finalised on SIGINT/SIGTERM, episode
//!   acknowledgements for the lock-step sim.
//! - [`play`]: republishes a recording into zenoh in sim-time order (`seg-bag play`).

pub mod play;
pub mod record;

/// A failure of the recorder or of `play`: the file's, or the node layer's.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Writing or reading the MCAP file.
    #[error(transparent)]
    Bag(#[from] seg_bag::BagError),
    /// The node layer (zenoh session, subscribers, params).
    #[error(transparent)]
    Node(Box<seg_node::NodeError>),
}

impl From<seg_node::NodeError> for RecordError {
    fn from(e: seg_node::NodeError) -> Self {
        RecordError::Node(Box::new(e))
    }
}
