//! The shared node crate of the SEG-Parking graph (DESIGN.md §6): what every node
//! process needs around its own logic.
//!
//! - [`CommonArgs`]: the common command line (namespace, zenoh config/mode/endpoints,
//!   params file and `--set` overrides, remaps, log level), flattened into each node's
//!   clap args; [`CommonArgs::zenoh_config`] with the embedded default (peer on
//!   loopback, multicast scouting off, no router).
//! - [`Node`]: the session plus namespace, remaps, liveliness token
//!   (`{ns}/alive/{role}`), shutdown token and per-topic counters; typed
//!   [`Publisher`]/[`Subscriber`] over the seg-msgs codec (malformed payloads are counted
//!   and dropped, never fatal); [`RawSubscriber`] for recording.
//! - [`Shutdown`]: SIGINT/SIGTERM -> a token that ends every subscriber's wait (an event
//!   in its queue, no polling).
//! - [`load_params`]: TOML file + `--set` overrides -> the node's serde params.
//! - [`reactive`]: the runtime of the reactive nodes, on tokio: one event stream per
//!   node (episodes, the states of its car, its other inputs, its shutdown) and the node
//!   as a [`Reactive`] handler (`on_start`, `wants`, `on_tick`) that the
//!   [`Reactor`] serves.
//! - [`lockstep`]: tick stamps, the per-tick [`Gather`] with its timeout error, and the
//!   recorder acknowledgement ([`AckServer`], [`wait_for_ack`]).
//! - [`convert`]: seg-world <-> seg-msgs, exact (every `f64` unchanged).
//! - [`memory`]: an in-memory transport ([`MemoryBus`], `Node::in_memory`) for running
//!   the nodes' own loops together in one process (tests, benchmarks); the binaries
//!   always use zenoh.
//! - [`init_tracing`].
//!
//! The reactive nodes' loop runs on tokio ([`reactive`]); the rest is synchronous
//! (zenoh's `Wait` API, with zenoh's own runtime threads underneath): the sim, the
//! recorder and the viewer block on one queue each, their shutdown an event in it.

pub mod args;
/// World <-> message conversions ([`seg_convert`], re-exported for the nodes).
pub use seg_convert as convert;
pub mod error;
pub mod lockstep;
pub mod logging;
pub mod memory;
pub mod node;
/// Params files and `--set` overrides ([`seg_common::params`]).
pub use seg_common::params;
pub mod pubsub;
pub mod reactive;
pub mod shutdown;
pub mod testing;

pub use args::{CommonArgs, DEFAULT_NAMESPACE, Mode, NodeArgs, embedded_default};
pub use error::NodeError;
pub use lockstep::{AckServer, Gather, RECORDER_ACK_TOPIC, query_ack, tick_stamp, wait_for_ack};
pub use logging::init_tracing;
pub use memory::MemoryBus;
pub use node::{ALIVE_SEGMENT, Node, Presence, Queryable, open_session, parse_remaps};
pub use params::{apply_set, load_params};
pub use pubsub::{
    MALFORMED_WARN_INTERVAL, Publisher, RawEvent, RawSample, RawSubscriber, Stamped, Subscriber, TopicStats,
};
pub use reactive::{Answer, InputId, Reactive, Reactor, ReactorStats, Tick, Want};
pub use shutdown::Shutdown;

/// A `tcp/127.0.0.1:PORT` endpoint on a port the OS says is free now (bind to `:0`, read
/// the port, release it). For tests and benchmarks that need a fixed listener address;
/// another process could take the port in between, which on loopback is rare.
pub fn free_tcp_endpoint() -> Result<String, NodeError> {
    let listener =
        std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| NodeError::zenoh("finding a free loopback port", e))?;
    let port = listener.local_addr().map_err(|e| NodeError::zenoh("finding a free loopback port", e))?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}
