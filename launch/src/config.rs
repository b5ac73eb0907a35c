//! The graph file as written: serde structs with `deny_unknown_fields`, the values that
//! later checks need to point at kept with their spans. Defaults live in code (the
//! `DEFAULT_*` constants and the `Default` impls), documented in launch/README.md.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use toml::Spanned;

use crate::error::{ConfigError, SourceFile};

/// Default `[graph] namespace`: the key-expression prefix of every topic.
pub const DEFAULT_NAMESPACE: &str = "seg/w0";
/// Default `[graph] run_dir`, relative to the working directory of seg-launch.
pub const DEFAULT_RUN_DIR: &str = "recordings/{name}-{timestamp}";
/// Default `[graph] grace_period_s`: how long nodes get between SIGINT and SIGKILL.
pub const DEFAULT_GRACE_PERIOD_S: f64 = 5.0;
/// Default `respawn.delay_s`: wait before restarting a failed node.
pub const DEFAULT_RESPAWN_DELAY_S: f64 = 1.0;

/// A whole graph file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGraphFile {
    /// `[graph]`: name, run directory, namespace, shutdown grace.
    pub graph: RawGraph,
    /// `[zenoh]`: how the nodes find each other.
    #[serde(default)]
    pub zenoh: RawZenoh,
    /// `[[node]]` entries, in file order.
    #[serde(default)]
    pub node: Vec<Spanned<RawNode>>,
}

/// The `[graph]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGraph {
    /// Name of the graph, used in the default run directory (required).
    pub name: Spanned<String>,
    /// Run directory; `{name}` and `{timestamp}` are substituted. Default
    /// [`DEFAULT_RUN_DIR`].
    pub run_dir: Option<Spanned<String>>,
    /// Default namespace of every node. Default [`DEFAULT_NAMESPACE`].
    pub namespace: Option<Spanned<String>>,
    /// Seconds between SIGINT and SIGKILL at shutdown. Default [`DEFAULT_GRACE_PERIOD_S`].
    pub grace_period_s: Option<Spanned<f64>>,
    /// Parallel worlds: the graph's nodes run this many times, world `k` under the
    /// namespace `seg/w{k}` (the graph namespace's last segment `w0` replaced, or
    /// `/w{k}` appended) with the run directory `{run_dir}/w{k}`. Default 1.
    pub worlds: Option<Spanned<u32>>,
    /// Several hosts sharing one episode list: the global index of this launcher's
    /// first world (its worlds are `first_world .. first_world + worlds`, named, keyed
    /// and numbered so). Default 0.
    pub first_world: Option<Spanned<u32>>,
    /// ... and the number of worlds over all hosts, which the episode list is shared out
    /// among (the sims' `worlds` param). Default `first_world + worlds`.
    pub total_worlds: Option<Spanned<u32>>,
}

/// The most parallel worlds one graph may run.
pub const MAX_WORLDS: u32 = 64;

/// Zenoh session mode of the nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// Nodes are peers: each listens on its own loopback port and connects to all others.
    #[default]
    Peer,
    /// Nodes are clients of a router given in `connect`.
    Client,
}

/// The `[zenoh]` table.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawZenoh {
    /// Session mode of every node. Default `peer`.
    #[serde(default)]
    pub mode: ZenohMode,
    /// Extra endpoints every node connects to, e.g. a zenohd router `tcp/10.0.0.2:7447`.
    #[serde(default)]
    pub connect: Vec<Spanned<String>>,
    /// Extra endpoints every node listens on (peer mode), e.g. `tcp/0.0.0.0:0`.
    #[serde(default)]
    pub listen: Vec<Spanned<String>>,
    /// Zenoh multicast scouting. Default `false`: the launcher wires the nodes itself.
    #[serde(default)]
    pub multicast_scouting: bool,
}

/// One `[[node]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNode {
    /// Unique name: log prefix, file names, `--set NAME.key=value` (required).
    pub name: Spanned<String>,
    /// Executable: a bare name (looked up next to seg-launch, then on PATH) or a path
    /// (required).
    pub executable: Spanned<String>,
    /// Arguments before the common node flags; `{run_dir}`, `{name}`, `{namespace}` and
    /// `{node}` are substituted.
    #[serde(default)]
    pub args: Vec<Spanned<String>>,
    /// The node's parameters, written to `{run_dir}/params/{node}.toml`; in string values
    /// the same placeholders as in `args` are substituted.
    #[serde(default)]
    pub params: toml::Table,
    /// Namespace for this node instead of the graph's.
    pub namespace: Option<Spanned<String>>,
    /// Topic suffix remaps FROM -> TO, passed as `--remap FROM=TO`.
    pub remaps: Option<Spanned<BTreeMap<String, String>>>,
    /// Extra environment variables; values get the same substitutions as `args`.
    pub env: Option<Spanned<BTreeMap<String, String>>>,
    /// What to do when the node fails.
    #[serde(default)]
    pub respawn: RawRespawn,
    /// Whether the graph fails when this node fails for good. Default `true`.
    #[serde(default = "yes")]
    pub required: bool,
    /// Whether this node exiting 0 ends the graph. Default `false`.
    #[serde(default)]
    pub ends_graph: bool,
    /// Nodes to start before this one.
    #[serde(default)]
    pub start_after: Vec<Spanned<String>>,
    /// Whether to pass `--namespace`, `--zenoh-config`, `--params` and `--remap`.
    /// Default `true`; `false` for executables that do not take the node CLI.
    #[serde(default = "yes")]
    pub pass_common_args: bool,
    /// The world this node belongs to, as `{run_dir}/graph.toml` of a graph of several
    /// worlds records it (peers are wired within their world). Unset in a graph of one
    /// world; `[graph] worlds` sets it for the nodes it makes.
    #[serde(default)]
    pub world: Option<u32>,
}

/// The `respawn` table of a node.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRespawn {
    /// How many times a failed node is restarted. Default 0.
    #[serde(default)]
    pub max_retries: u32,
    /// Seconds to wait before a restart. Default [`DEFAULT_RESPAWN_DELAY_S`].
    pub delay_s: Option<Spanned<f64>>,
}

fn yes() -> bool {
    true
}

/// Parses a graph file's text into the raw schema. Syntax errors, unknown keys, missing
/// keys and wrongly typed values come back with their file, line:column and key.
pub fn parse(source: &SourceFile) -> Result<RawGraphFile, ConfigError> {
    toml::from_str::<RawGraphFile>(source.text()).map_err(|e| {
        let span = e.span();
        let key = span.as_ref().and_then(|s| source.key_path_at(s.start));
        ConfigError::single(source.diagnostic(span, key, e.message().to_owned()))
    })
}
