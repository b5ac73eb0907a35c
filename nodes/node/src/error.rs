//! The errors of the node crate: one enum, each variant naming what went wrong and where.

use std::path::PathBuf;
use std::time::Duration;

/// Errors of the shared node layer (session, config, params, lock-step).
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The zenoh configuration file could not be read or parsed.
    #[error("zenoh config {path}: {message}")]
    ZenohConfigFile {
        /// The file given with `--zenoh-config`.
        path: PathBuf,
        /// What zenoh said.
        message: String,
    },
    /// A command-line zenoh setting (`--mode`, `--listen`, `--connect`) was rejected.
    #[error("zenoh setting {key}: {message}")]
    ZenohSetting {
        /// The zenoh config key.
        key: String,
        /// What zenoh said.
        message: String,
    },
    /// Any other zenoh failure (opening the session, declaring a resource, publishing).
    #[error("zenoh: {context}: {message}")]
    Zenoh {
        /// What the node was doing.
        context: String,
        /// What zenoh said.
        message: String,
    },
    /// A `--remap FROM=TO` or `--set key=value` argument that does not have that form.
    #[error("bad argument {arg}: {message}")]
    BadArgument {
        /// The argument as given.
        arg: String,
        /// What is wrong with it.
        message: String,
    },
    /// The params file could not be read.
    #[error("params file {path}: {source}")]
    ParamsRead {
        /// The file given with `--params`.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The params (file and `--set` overrides) do not fit the node's params type.
    #[error("params ({origin}): {message}")]
    Params {
        /// `file PATH`, `--set key=value`, or `defaults`.
        origin: String,
        /// The parser's message (it names the key, and the line for a file).
        message: String,
    },
    /// A message could not be encoded for publishing.
    #[error("encoding a {type_name} for {topic}: {message}")]
    Encode {
        /// Key expression.
        topic: String,
        /// ROS 2 type name.
        type_name: &'static str,
        /// What the codec said.
        message: String,
    },
    /// A lock-step wait ran out of time: a required per-tick message did not come.
    #[error(
        "lock-step timeout: no message on `{topic}` for {what} within {timeout:?} \
         (expected from node `{producer}`: is it running and connected?)"
    )]
    Timeout {
        /// The key expression waited on.
        topic: String,
        /// The node expected to publish it.
        producer: String,
        /// What was waited for, e.g. `tick 12 of episode 3 (stamp 1.300000000 s)`.
        what: String,
        /// How long the node waited.
        timeout: Duration,
    },
    /// Required participants did not announce themselves (liveliness) in time.
    #[error(
        "participants not up within {timeout:?}: missing liveliness token(s) {missing:?} \
         under `{namespace}/alive/` (start those nodes, check --namespace and the zenoh endpoints)"
    )]
    NotReady {
        /// The namespace.
        namespace: String,
        /// Roles whose token was not seen.
        missing: Vec<String>,
        /// How long the node waited.
        timeout: Duration,
    },
    /// `--announce-after` roles did not come up in time: the node did not announce.
    #[error(
        "not announcing `{role}`: liveliness token(s) {missing:?} (--announce-after) not up under \
         `{namespace}/alive/` within {timeout:?} (start those nodes, check --namespace and the zenoh endpoints)"
    )]
    NotReadyToAnnounce {
        /// This node's role.
        role: String,
        /// The namespace.
        namespace: String,
        /// Roles whose token was not seen.
        missing: Vec<String>,
        /// How long the node waited.
        timeout: Duration,
    },
    /// `--announce-after` roles are up but did not answer on `{ns}/ready/{role}`, so
    /// they may not yet know this node's subscriptions: the node did not announce.
    #[error(
        "not announcing `{role}`: {missing:?} (--announce-after) have their tokens up but did not answer \
         on `{namespace}/ready/ROLE` within {timeout:?} (nodes of an older version? a link that is not up?)"
    )]
    NoReadyAnswer {
        /// This node's role.
        role: String,
        /// The namespace.
        namespace: String,
        /// Roles that did not answer.
        missing: Vec<String>,
        /// How long the node waited in all.
        timeout: Duration,
    },
    /// The subscriber's channel closed (the session was closed under it).
    #[error("subscription to `{topic}` closed")]
    Closed {
        /// Key expression.
        topic: String,
    },
    /// A file the node writes (a run summary) could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The world of an episode could not be built (its scenario is not usable).
    #[error("{context}: {source}")]
    World {
        /// Which episode, or what was being built.
        context: String,
        /// What the world library said.
        source: seg_world::SimError,
    },
    /// A driver (an expert, a learned policy) could not be built or started.
    #[error("{context}: {message}")]
    Driver {
        /// Which driver and what it was doing.
        context: String,
        /// What the driver's library said (with its causes).
        message: String,
    },
    /// A message or config value that is well-formed but not usable.
    #[error("invalid input: {0}")]
    Invalid(String),
    /// The node's tokio runtime could not be started.
    #[error("starting the node's tokio runtime: {source}")]
    Runtime {
        /// The cause.
        source: std::io::Error,
    },
    /// A message without a world value (`seg_convert`).
    #[error("invalid input: {0}")]
    Convert(#[from] seg_convert::ConvertError),
    /// Shutdown was requested (SIGINT/SIGTERM) while waiting.
    #[error("shutdown requested")]
    Shutdown,
}

impl From<seg_common::params::ParamsError> for NodeError {
    fn from(e: seg_common::params::ParamsError) -> Self {
        use seg_common::params::ParamsError as P;
        match e {
            P::Read { path, source } => NodeError::ParamsRead { path, source },
            P::Parse { origin, message } => NodeError::Params { origin, message },
            P::BadSet { arg, message } => NodeError::BadArgument { arg, message },
        }
    }
}

impl NodeError {
    /// Wraps a zenoh error with what the node was doing.
    pub fn zenoh(context: impl Into<String>, err: impl std::fmt::Display) -> Self {
        NodeError::Zenoh { context: context.into(), message: err.to_string() }
    }
}
