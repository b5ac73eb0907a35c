//! The command line every node shares ([`CommonArgs`], flattened into each node's clap
//! args) and the embedded default zenoh configuration built from it.

use crate::error::NodeError;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// The default namespace (DESIGN.md §5).
pub const DEFAULT_NAMESPACE: &str = "seg/w0";

/// The zenoh mode of a node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Peer (the embedded default): talks directly to the other nodes.
    Peer,
    /// Client: connects to one router (zenohd) and talks through it.
    Client,
    /// Router: routes for the peers and clients connected to it (one per graph at most).
    Router,
}

impl Mode {
    /// The zenoh config value.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// Options every node takes. Flatten it into a node's own clap struct:
///
/// ```
/// #[derive(clap::Parser)]
/// struct Cli {
///     #[command(flatten)]
///     common: seg_node::CommonArgs,
/// }
/// ```
///
/// Zenoh settings: `--zenoh-config FILE` (JSON5, e.g. written by the launcher) is the
/// base; without it the embedded default is used (peer mode, multicast scouting off,
/// listen on `tcp/127.0.0.1:0` — an OS-chosen loopback port). `--mode`, `--listen` and
/// `--connect` override the base. With multicast off, nodes find each other only through
/// endpoints: give one node a fixed `--listen tcp/127.0.0.1:PORT` and the others
/// `--connect tcp/127.0.0.1:PORT`; gossip scouting (on) then lets them connect to each
/// other directly.
#[derive(Args, Clone, Debug, Default, PartialEq)]
pub struct CommonArgs {
    /// Namespace of every key expression of this graph (several worlds run side by side
    /// under different namespaces).
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// Zenoh configuration file (JSON5). Without it: the embedded default.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode (overrides the config file).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoint to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable; replaces the
    /// config's list).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable; replaces the
    /// config's list).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// TOML file of this node's params (a table; unknown keys are errors).
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Param override `key=value` (value parsed as TOML, else taken as a string;
    /// dotted keys reach into tables). Repeatable; applied after `--params`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Topic remap `FROM=TO`, names relative to the namespace (e.g.
    /// `ego/cmd=ego/cmd_raw`); a TO starting with `/` is absolute. Repeatable.
    #[arg(long, value_name = "FROM=TO")]
    pub remap: Vec<String>,
    /// Log filter (tracing env-filter syntax, e.g. `info` or `seg_sim=debug`); else
    /// `RUST_LOG`, else `info`.
    #[arg(long, value_name = "FILTER")]
    pub log_level: Option<String>,
    /// Roles whose liveliness tokens this node must see before it announces its own
    /// (comma separated or repeated), e.g. the recorder after the sim, lidar and drivers:
    /// a token comes over the direct link to its node, so once it is seen this node
    /// receives that node's messages, and whoever waits for this node's token (the sim)
    /// starts only then.
    #[arg(long, value_name = "ROLE", value_delimiter = ',')]
    pub announce_after: Vec<String>,
    /// How long `--announce-after` waits, seconds (default 60).
    #[arg(long, value_name = "SECONDS")]
    pub announce_timeout_s: Option<f64>,
    /// Lower this node's CPU priority (Unix nice value, 0-19), set when the node opens,
    /// before its zenoh threads start: for observers (the recorder, the viewer), so that
    /// on a busy machine they never take CPU from the lock-step loop. Nothing is lost:
    /// delivery is reliable and blocking, so an observer that falls behind slows the
    /// publishers instead.
    #[arg(long, value_name = "N")]
    pub nice: Option<i32>,
}

/// The command line of a node that has only the common args (the lidar, the policy and
/// the sim nodes); the others flatten [`CommonArgs`] beside their own.
#[derive(Debug, Args)]
pub struct NodeArgs {
    #[command(flatten)]
    pub common: CommonArgs,
}

impl CommonArgs {
    /// The start of every node's `main`: logging at `--log-level`, then the params of
    /// type `P` from `--params` and `--set` (errors name the file and line, or the
    /// `--set`, and the key).
    pub fn init<P: serde::de::DeserializeOwned>(&self) -> Result<P, NodeError> {
        crate::init_tracing(self.log_level.as_deref());
        Ok(crate::load_params(self.params.as_deref(), &self.set)?)
    }

    /// The default of `--announce-timeout-s`.
    pub const DEFAULT_ANNOUNCE_TIMEOUT_S: f64 = 60.0;

    /// `--announce-timeout-s`, or its default; an error for a value that is not a
    /// positive finite number.
    pub fn announce_timeout(&self) -> Result<std::time::Duration, NodeError> {
        let s = self.announce_timeout_s.unwrap_or(Self::DEFAULT_ANNOUNCE_TIMEOUT_S);
        if s.is_finite() && s > 0.0 {
            Ok(std::time::Duration::from_secs_f64(s))
        } else {
            Err(NodeError::Invalid(format!("--announce-timeout-s must be a positive number of seconds, got {s}")))
        }
    }

    /// Applies `--nice` to the calling thread and the threads it starts from now on
    /// (Linux keeps a nice value per thread: call it first thing). No `--nice`: nothing.
    pub fn apply_nice(&self) -> Result<(), NodeError> {
        let Some(n) = self.nice else { return Ok(()) };
        if !(0..=19).contains(&n) {
            return Err(NodeError::BadArgument {
                arg: format!("--nice {n}"),
                message: "expected 0 (normal) to 19 (lowest)".to_owned(),
            });
        }
        rustix::process::setpriority_process(None, n)
            .map_err(|e| NodeError::BadArgument { arg: format!("--nice {n}"), message: format!("setpriority: {e}") })?;
        tracing::debug!(nice = n, "CPU priority lowered");
        Ok(())
    }

    /// Args for a node in `namespace` with the embedded default zenoh config and
    /// explicit endpoints (what tests and benchmarks use).
    pub fn with_endpoints(namespace: &str, listen: &[String], connect: &[String]) -> Self {
        CommonArgs {
            namespace: namespace.to_owned(),
            listen: listen.to_vec(),
            connect: connect.to_vec(),
            ..CommonArgs::default()
        }
    }

    /// The namespace without trailing slashes (an empty one is the default).
    pub fn namespace(&self) -> &str {
        let ns = self.namespace.trim_matches('/');
        if ns.is_empty() { DEFAULT_NAMESPACE } else { ns }
    }

    /// The zenoh configuration these args describe (see the type's docs).
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NodeError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| NodeError::ZenohConfigFile { path: path.clone(), message: e.to_string() })?,
            None => embedded_default()?,
        };
        if let Some(mode) = self.mode {
            insert(&mut config, "mode", &json_string(mode.as_str()))?;
        }
        if !self.listen.is_empty() {
            insert(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            insert(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        Ok(config)
    }
}

/// The embedded default: peer mode, loopback listener on an OS-chosen port, multicast
/// scouting off, gossip on (so peers that share one endpoint find each other),
/// timestamping off.
pub fn embedded_default() -> Result<zenoh::Config, NodeError> {
    let mut config = zenoh::Config::default();
    insert(&mut config, "mode", "\"peer\"")?;
    insert(&mut config, "listen/endpoints", "[\"tcp/127.0.0.1:0\"]")?;
    insert(&mut config, "scouting/multicast/enabled", "false")?;
    insert(&mut config, "scouting/gossip/enabled", "true")?;
    Ok(config)
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), NodeError> {
    config.insert_json5(key, value).map_err(|e| NodeError::ZenohSetting { key: key.to_owned(), message: e.to_string() })
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::Array(items.iter().map(|s| serde_json::Value::String(s.clone())).collect()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Cli {
        #[command(flatten)]
        common: CommonArgs,
    }

    /// `init` reads the params of the node's type from `--params` and `--set`, the
    /// `--set` last, and a bad `--set` is the node's typed error naming it.
    #[test]
    fn init_reads_the_params_file_then_the_sets() {
        #[derive(serde::Deserialize, Debug, PartialEq, Default)]
        #[serde(default, deny_unknown_fields)]
        struct P {
            a: i64,
            b: String,
        }
        let dir = std::env::temp_dir().join(format!("seg-node-init-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("p.toml");
        std::fs::write(&file, "a = 1\nb = \"file\"\n").unwrap();
        let path = file.display().to_string();
        let cli = Cli::parse_from(["x", "--params", &path, "--set", "a=7"]);
        assert_eq!(cli.common.init::<P>().unwrap(), P { a: 7, b: "file".into() });
        let cli = Cli::parse_from(["x", "--set", "a"]);
        let e = cli.common.init::<P>().unwrap_err();
        assert!(matches!(e, NodeError::BadArgument { .. }), "{e:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn defaults_and_repeatable_flags_parse() {
        let cli = Cli::parse_from(["x"]);
        assert_eq!(cli.common.namespace(), "seg/w0");
        let cli = Cli::parse_from([
            "x",
            "--namespace",
            "/seg/w1/",
            "--mode",
            "client",
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
            "--set",
            "a=1",
            "--set",
            "b.c=\"x\"",
            "--remap",
            "ego/cmd=ego/raw",
        ]);
        assert_eq!(cli.common.namespace(), "seg/w1");
        assert_eq!(cli.common.mode, Some(Mode::Client));
        assert_eq!(cli.common.connect.len(), 2);
        assert_eq!(cli.common.set, vec!["a=1", "b.c=\"x\""]);
    }

    #[test]
    fn config_overrides_apply() {
        let args = CommonArgs {
            mode: Some(Mode::Peer),
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..CommonArgs::default()
        };
        let config = args.zenoh_config().unwrap();
        let text = format!("{config}");
        assert!(text.contains("tcp/127.0.0.1:7447"), "{text}");
    }

    #[test]
    fn bad_endpoint_is_an_error_naming_the_key() {
        let args = CommonArgs { connect: vec!["nonsense".into()], ..CommonArgs::default() };
        let err = args.zenoh_config().unwrap_err().to_string();
        assert!(err.contains("connect/endpoints"), "{err}");
    }

    #[test]
    fn missing_config_file_names_the_path() {
        let args = CommonArgs { zenoh_config: Some("/nonexistent/z.json5".into()), ..CommonArgs::default() };
        let err = args.zenoh_config().unwrap_err().to_string();
        assert!(err.contains("/nonexistent/z.json5"), "{err}");
    }
}
