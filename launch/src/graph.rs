//! The resolved graph: every default applied, `--set` overrides in, placeholders
//! substituted, executables found, start order computed. This is what runs, and what is
//! written to `{run_dir}/graph.toml` (itself a valid graph file).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use serde::Serialize;
use toml::Spanned;

use crate::config::{
    self, DEFAULT_GRACE_PERIOD_S, DEFAULT_NAMESPACE, DEFAULT_RESPAWN_DELAY_S, DEFAULT_RUN_DIR, RawGraphFile, RawNode,
    ZenohMode,
};
use crate::error::{ConfigError, Diagnostic, Origin, SourceFile};
use crate::overrides::{self, SET_SPAN_BASE, SetOverride};

/// A graph ready to launch.
#[derive(Debug, Clone, Serialize)]
pub struct Graph {
    /// Graph-wide settings.
    pub graph: GraphSettings,
    /// How nodes reach each other.
    pub zenoh: ZenohSettings,
    /// Nodes in file order.
    #[serde(rename = "node")]
    pub nodes: Vec<Node>,
    /// Indices into `nodes` in start order (file order refined by `start_after`).
    #[serde(skip)]
    pub start_order: Vec<usize>,
}

/// The resolved `[graph]` table.
#[derive(Debug, Clone, Serialize)]
pub struct GraphSettings {
    /// Graph name.
    pub name: String,
    /// Absolute run directory.
    pub run_dir: PathBuf,
    /// Default namespace of the nodes.
    pub namespace: String,
    /// Seconds between SIGINT and SIGKILL at shutdown.
    pub grace_period_s: f64,
}

/// The resolved `[zenoh]` table.
#[derive(Debug, Clone, Serialize)]
pub struct ZenohSettings {
    /// Session mode of every node.
    pub mode: ZenohMode,
    /// Extra endpoints every node connects to.
    pub connect: Vec<String>,
    /// Extra endpoints every node listens on.
    pub listen: Vec<String>,
    /// Zenoh multicast scouting.
    pub multicast_scouting: bool,
}

/// A resolved node. Field order matters for TOML output: plain values before tables.
#[derive(Debug, Clone, Serialize)]
pub struct Node {
    /// Unique name.
    pub name: String,
    /// The executable: an absolute path once resolved, else as written.
    pub executable: String,
    /// Effective namespace.
    pub namespace: String,
    /// Whether the graph fails when this node fails for good.
    pub required: bool,
    /// Whether this node exiting 0 ends the graph.
    pub ends_graph: bool,
    /// The world it belongs to in a graph of several worlds (`[graph] worlds`,
    /// `first_world`; `None` in a graph of one): the launcher wires peers of one world
    /// only to each other and makes the world's run folder `w{k}`. `graph.toml` holds the
    /// expanded nodes, each with its world.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub world: Option<u32>,
    /// Whether the common node flags are passed.
    pub pass_common_args: bool,
    /// Arguments after substitution (the common flags come after these).
    pub args: Vec<String>,
    /// Nodes started before this one.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub start_after: Vec<String>,
    /// Restart policy.
    pub respawn: Respawn,
    /// Topic suffix remaps.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub remaps: BTreeMap<String, String>,
    /// Extra environment, after substitution.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub env: BTreeMap<String, String>,
    /// The node's parameters.
    pub params: toml::Table,
}

/// Restart policy of a node.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Respawn {
    /// How many times a failed node is restarted.
    pub max_retries: u32,
    /// Seconds between the failure and the restart.
    pub delay_s: f64,
}

/// How [`load`] finds executables.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ExecutableLookup {
    /// Resolve every executable, or fail: bare names in these directories first, then
    /// on `PATH` when `search_path` is set.
    Resolve {
        /// Directories searched first (normally the one holding seg-launch).
        dirs: Vec<PathBuf>,
        /// Whether `PATH` is searched after `dirs`.
        search_path: bool,
    },
    /// Leave executables as written and do not check them (for validating graph files
    /// whose node binaries are not built yet).
    Skip,
}

impl ExecutableLookup {
    /// The lookup seg-launch uses: the directory of the running executable (and its
    /// parent when that is cargo's `deps/`, so tests find workspace binaries), then `PATH`.
    pub fn beside_current_exe() -> Self {
        let mut dirs = Vec::new();
        if let Ok(exe) = std::env::current_exe() {
            let own = exe.parent().map(Path::to_path_buf).unwrap_or_default();
            let profile = seg_common::bins::profile_dir_of(&exe);
            if own != profile {
                dirs.push(own);
            }
            dirs.push(profile);
        }
        Self::Resolve { dirs, search_path: true }
    }
}

/// Options of [`load`].
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// `--run-dir`: replaces `[graph] run_dir` (no placeholders substituted).
    pub run_dir: Option<PathBuf>,
    /// How executables are found.
    pub executables: ExecutableLookup,
    /// The time that `{timestamp}` in `run_dir` stands for.
    pub now: SystemTime,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { run_dir: None, executables: ExecutableLookup::beside_current_exe(), now: SystemTime::now() }
    }
}

/// Reads, overrides, validates and resolves a graph file. Every problem found comes
/// back at once in the [`ConfigError`], each with file, line:column and key (or the
/// `--set` argument).
pub fn load(path: &Path, sets: &[String], options: &LoadOptions) -> Result<Graph, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        ConfigError::single(Diagnostic {
            origin: Origin::File { path: path.to_path_buf(), line: None, column: None, snippet: None },
            key: None,
            message: format!("cannot read the graph file: {e}"),
        })
    })?;
    load_str(&SourceFile::new(path, text), sets, options)
}

/// [`load`] on text already in memory.
pub fn load_str(source: &SourceFile, sets: &[String], options: &LoadOptions) -> Result<Graph, ConfigError> {
    let mut raw = config::parse(source)?;
    let mut parsed = Vec::new();
    let mut errors = Vec::new();
    for s in sets {
        match SetOverride::parse(s) {
            Ok(o) => parsed.push(o),
            Err(d) => errors.push(d),
        }
    }
    if let Err(mut e) = overrides::apply(&mut raw, &parsed) {
        errors.append(&mut e);
    }
    if !errors.is_empty() {
        return Err(ConfigError { diagnostics: errors });
    }
    let fail = |span: Range<usize>, key: &str, message: String| {
        Err(Ctx { source, sets: &parsed, errors: Vec::new() }.fail(span, key, message))
    };
    let worlds = match &raw.graph.worlds {
        Some(w) if !(1..=config::MAX_WORLDS).contains(w.get_ref()) => {
            return fail(w.span(), "graph.worlds", format!("must be in 1..={}", config::MAX_WORLDS));
        }
        Some(w) => *w.get_ref(),
        None => 1,
    };
    let first = raw.graph.first_world.as_ref().map_or(0, |w| *w.get_ref());
    let end = first.saturating_add(worlds);
    let total = raw.graph.total_worlds.as_ref().map_or(end, |w| *w.get_ref());
    if let Some(t) = &raw.graph.total_worlds
        && total < end
    {
        return fail(
            t.span(),
            "graph.total_worlds",
            format!("{total} is fewer than this launcher's worlds {first}..{end} (first_world + worlds)"),
        );
    }
    let base = Ctx { source, sets: &parsed, errors: Vec::new() }.resolve(&raw, options)?;
    if worlds == 1 && total == 1 {
        return Ok(base);
    }
    expand_worlds(source, &parsed, &raw, options, base, WorldRange { first, count: worlds, total })
}

/// The worlds one launcher runs: `first .. first + count` of `total` over all hosts.
#[derive(Clone, Copy)]
struct WorldRange {
    first: u32,
    count: u32,
    total: u32,
}

/// The name of node `name` in world `k` of a graph of several worlds.
pub fn world_node_name(name: &str, k: u32) -> String {
    format!("{name}_w{k}")
}

/// The namespace of world `k`: `namespace` with its last segment `w0` replaced by `w{k}`
/// (`seg/w0` -> `seg/w3`), else `namespace/w{k}`.
pub fn world_namespace(namespace: &str, k: u32) -> String {
    match namespace.rsplit_once('/') {
        Some((prefix, "w0")) => format!("{prefix}/w{k}"),
        _ if namespace == "w0" => format!("w{k}"),
        _ => format!("{namespace}/w{k}"),
    }
}

/// `base` (the graph resolved once, as one world) run once per world `k` of `range`
/// (`first .. first + count`): world `k` resolved with its own namespace and run
/// directory `{run_dir}/w{k}` (so every placeholder, such as the recorder's output file,
/// is the world's), its nodes renamed `{name}_w{k}` (and `start_after` with them), each
/// node that ends the graph (the episode source) given the params `world = k` and
/// `worlds = total`. The graph is done when every world's `ends_graph` node has exited
/// 0. Start order: the base order, each node in every world before the next node.
fn expand_worlds(
    source: &SourceFile,
    sets: &[SetOverride],
    raw: &RawGraphFile,
    options: &LoadOptions,
    base: Graph,
    range: WorldRange,
) -> Result<Graph, ConfigError> {
    let span = [&raw.graph.worlds, &raw.graph.first_world, &raw.graph.total_worlds]
        .into_iter()
        .find_map(|w| w.as_ref().map(Spanned::span))
        .unwrap_or_default();
    let ctx = || Ctx { source, sets, errors: Vec::new() };
    if let Some(n) = raw.node.iter().map(Spanned::get_ref).find(|n| n.namespace.is_some()) {
        let name = n.name.get_ref();
        return Err(ctx().fail(
            n.name.span(),
            format!("node.{name}.namespace"),
            "a node of a graph of several worlds takes its world's namespace: remove its own",
        ));
    }
    let per_world = base.nodes.len();
    let world_ids: Vec<u32> = (range.first..range.first.saturating_add(range.count)).collect();
    let mut nodes = Vec::with_capacity(per_world * world_ids.len());
    for &k in &world_ids {
        let mut raw_k = raw.clone();
        raw_k.graph.namespace = Some(Spanned::new(span.clone(), world_namespace(&base.graph.namespace, k)));
        let options_k = LoadOptions { run_dir: Some(base.graph.run_dir.join(format!("w{k}"))), ..options.clone() };
        let world = ctx().resolve(&raw_k, &options_k)?;
        for mut n in world.nodes {
            if n.ends_graph {
                for (key, v) in [("world", k), ("worlds", range.total)] {
                    if n.params.contains_key(key) {
                        return Err(ctx().fail(
                            span.clone(),
                            format!("node.{}.params.{key}", n.name),
                            "set by the launcher for each world of a graph of several worlds: remove it",
                        ));
                    }
                    n.params.insert(key.to_owned(), toml::Value::Integer(i64::from(v)));
                }
            }
            n.name = world_node_name(&n.name, k);
            n.start_after = n.start_after.iter().map(|s| world_node_name(s, k)).collect();
            n.world = Some(k);
            nodes.push(n);
        }
    }
    let names: HashSet<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
    if names.len() != nodes.len() {
        return Err(ctx().fail(
            span,
            "graph.worlds",
            "the worlds' node names `{name}_w{k}` collide with a node's name",
        ));
    }
    let count = world_ids.len();
    let start_order = base.start_order.iter().flat_map(|&i| (0..count).map(move |k| k * per_world + i)).collect();
    Ok(Graph { nodes, start_order, ..base })
}

struct Ctx<'a> {
    source: &'a SourceFile,
    sets: &'a [SetOverride],
    errors: Vec<Diagnostic>,
}

impl Ctx<'_> {
    /// One error as the whole result.
    fn fail(mut self, span: Range<usize>, key: impl Into<String>, message: impl Into<String>) -> ConfigError {
        self.error(span, key, message);
        ConfigError { diagnostics: self.errors }
    }

    fn error(&mut self, span: Range<usize>, key: impl Into<String>, message: impl Into<String>) {
        let key = key.into();
        let d = if span.start >= SET_SPAN_BASE {
            let arg = self.sets.get(span.start - SET_SPAN_BASE).map(|s| s.arg.clone()).unwrap_or_default();
            Diagnostic { origin: Origin::CommandLine { arg }, key: Some(key), message: message.into() }
        } else {
            self.source.diagnostic(Some(span), Some(key), message)
        };
        self.errors.push(d);
    }

    fn resolve(mut self, raw: &RawGraphFile, options: &LoadOptions) -> Result<Graph, ConfigError> {
        // [graph]
        let name = raw.graph.name.get_ref().clone();
        if let Err(m) = check_name(&name, "graph name") {
            self.error(raw.graph.name.span(), "graph.name", m);
        }
        let namespace = match &raw.graph.namespace {
            Some(ns) => {
                if let Err(m) = check_namespace(ns.get_ref()) {
                    self.error(ns.span(), "graph.namespace", m);
                }
                ns.get_ref().clone()
            }
            None => DEFAULT_NAMESPACE.to_owned(),
        };
        let grace_period_s = match &raw.graph.grace_period_s {
            Some(g) => {
                if let Err(m) = check_seconds(*g.get_ref()) {
                    self.error(g.span(), "graph.grace_period_s", m);
                }
                *g.get_ref()
            }
            None => DEFAULT_GRACE_PERIOD_S,
        };
        let run_dir = self.run_dir(raw, &name, options);

        // [zenoh]
        let zenoh = self.zenoh(raw);

        // [[node]]
        if raw.node.is_empty() {
            self.errors.push(self.source.diagnostic(None, Some("node".into()), "the graph has no [[node]] entries"));
        }
        let mut first_seen: HashMap<String, Range<usize>> = HashMap::new();
        for node in &raw.node {
            let n = node.get_ref();
            let name = n.name.get_ref();
            if let Some(first) = first_seen.get(name) {
                let (line, column) = self.source.line_column(first.start);
                self.error(
                    n.name.span(),
                    format!("node.{name}.name"),
                    format!("duplicate node name `{name}` (first used at line {line}:{column})"),
                );
            } else {
                first_seen.insert(name.clone(), n.name.span());
            }
        }
        let nodes: Vec<Node> =
            raw.node.iter().map(|n| self.node(n, &run_dir, &name, &namespace, &options.executables)).collect();
        if !raw.node.is_empty() && !nodes.iter().any(|n| n.ends_graph || n.required) {
            self.errors.push(self.source.diagnostic(
                None,
                Some("node".into()),
                "nothing can end this graph: no node has `ends_graph = true` and none is `required`; \
                 mark the node whose exit means \"done\" with `ends_graph = true`",
            ));
        }
        let start_order = self.start_order(raw);

        if !self.errors.is_empty() {
            // `--set` problems first, then the file's in text order.
            self.errors.sort_by_key(|d| match &d.origin {
                Origin::CommandLine { .. } => (0, 0, 0),
                Origin::File { line, column, .. } => (1, line.unwrap_or(usize::MAX), column.unwrap_or(0)),
            });
            return Err(ConfigError { diagnostics: self.errors });
        }
        Ok(Graph { graph: GraphSettings { name, run_dir, namespace, grace_period_s }, zenoh, nodes, start_order })
    }

    fn run_dir(&mut self, raw: &RawGraphFile, name: &str, options: &LoadOptions) -> PathBuf {
        let dir = if let Some(dir) = &options.run_dir {
            dir.clone()
        } else {
            let (template, span) = match &raw.graph.run_dir {
                Some(d) => (d.get_ref().clone(), d.span()),
                None => (DEFAULT_RUN_DIR.to_owned(), raw.graph.name.span()),
            };
            let timestamp = utc_timestamp(options.now);
            match substitute(&template, &[("name", name), ("timestamp", &timestamp)]) {
                Ok(s) if s.trim().is_empty() => {
                    self.error(span, "graph.run_dir", "the run directory is empty");
                    PathBuf::new()
                }
                Ok(s) => PathBuf::from(s),
                Err(m) => {
                    self.error(span, "graph.run_dir", m);
                    PathBuf::new()
                }
            }
        };
        std::path::absolute(&dir).unwrap_or(dir)
    }

    fn zenoh(&mut self, raw: &RawGraphFile) -> ZenohSettings {
        let z = &raw.zenoh;
        let mut check = |list: &[Spanned<String>], what: &str| -> Vec<String> {
            for (i, e) in list.iter().enumerate() {
                if let Err(m) = check_endpoint(e.get_ref()) {
                    self.error(e.span(), format!("zenoh.{what}[{i}]"), m);
                }
            }
            list.iter().map(|e| e.get_ref().clone()).collect()
        };
        let connect = check(&z.connect, "connect");
        let listen = check(&z.listen, "listen");
        if z.mode == ZenohMode::Client {
            if connect.is_empty() {
                self.errors.push(self.source.diagnostic(
                    None,
                    Some("zenoh.connect".into()),
                    "mode = \"client\" needs at least one `connect` endpoint (the router, e.g. \"tcp/10.0.0.2:7447\")",
                ));
            }
            if let Some(first) = z.listen.first() {
                self.error(first.span(), "zenoh.listen", "clients do not listen: `listen` is for mode = \"peer\"");
            }
        }
        ZenohSettings { mode: z.mode, connect, listen, multicast_scouting: z.multicast_scouting }
    }

    fn node(
        &mut self,
        spanned: &Spanned<RawNode>,
        run_dir: &Path,
        graph_name: &str,
        graph_namespace: &str,
        lookup: &ExecutableLookup,
    ) -> Node {
        let n = spanned.get_ref();
        let name = n.name.get_ref().clone();
        let key = |k: &str| format!("node.{name}.{k}");
        if let Err(m) = check_name(&name, "node name") {
            self.error(n.name.span(), key("name"), m);
        } else if name == "graph" || name == "zenoh" {
            self.error(
                n.name.span(),
                key("name"),
                format!("`{name}` is reserved (--set {name}.key=... sets the [{name}] table)"),
            );
        }
        let namespace = match &n.namespace {
            Some(ns) => {
                if let Err(m) = check_namespace(ns.get_ref()) {
                    self.error(ns.span(), key("namespace"), m);
                }
                ns.get_ref().clone()
            }
            None => graph_namespace.to_owned(),
        };
        let run_dir_s = run_dir.display().to_string();
        let vars = [
            ("run_dir", run_dir_s.as_str()),
            ("name", graph_name),
            ("namespace", namespace.as_str()),
            ("node", name.as_str()),
        ];
        let args = n
            .args
            .iter()
            .enumerate()
            .map(|(i, a)| match substitute(a.get_ref(), &vars) {
                Ok(s) => s,
                Err(m) => {
                    self.error(a.span(), format!("node.{name}.args[{i}]"), m);
                    a.get_ref().clone()
                }
            })
            .collect();
        let mut env = BTreeMap::new();
        if let Some(e) = &n.env {
            for (k, v) in e.get_ref() {
                if k.is_empty() || k.contains(['=', '\0']) {
                    self.error(
                        e.span(),
                        format!("node.{name}.env.{k}"),
                        "an environment variable name must be non-empty, without `=`",
                    );
                }
                match substitute(v, &vars) {
                    Ok(s) => {
                        env.insert(k.clone(), s);
                    }
                    Err(m) => self.error(e.span(), format!("node.{name}.env.{k}"), m),
                }
            }
        }
        let mut params = n.params.clone();
        let mut bad = Vec::new();
        substitute_params(&mut params, &vars, &format!("node.{name}.params"), &mut bad);
        for (key, m) in bad {
            self.error(n.name.span(), key, m);
        }
        let remaps = n.remaps.as_ref().map(|r| r.get_ref().clone()).unwrap_or_default();
        if let Some(r) = &n.remaps {
            for (from, to) in r.get_ref() {
                if from.is_empty() || from.contains('=') || to.is_empty() {
                    self.error(
                        r.span(),
                        format!("node.{name}.remaps.{from}"),
                        "a remap needs a non-empty FROM (without `=`) and a non-empty TO",
                    );
                }
            }
        }
        if !n.pass_common_args {
            if !n.params.is_empty() {
                self.error(
                    n.name.span(),
                    key("params"),
                    "params are given but pass_common_args = false: the node would never see them",
                );
            }
            if n.remaps.as_ref().is_some_and(|r| !r.get_ref().is_empty()) {
                self.error(
                    n.name.span(),
                    key("remaps"),
                    "remaps are given but pass_common_args = false: the node would never see them",
                );
            }
        }
        let delay_s = match &n.respawn.delay_s {
            Some(d) => {
                if let Err(m) = check_seconds(*d.get_ref()) {
                    self.error(d.span(), key("respawn.delay_s"), m);
                }
                *d.get_ref()
            }
            None => DEFAULT_RESPAWN_DELAY_S,
        };
        let executable = self.executable(n, &name, lookup);
        Node {
            name,
            executable,
            namespace,
            required: n.required,
            ends_graph: n.ends_graph,
            pass_common_args: n.pass_common_args,
            args,
            start_after: n.start_after.iter().map(|s| s.get_ref().clone()).collect(),
            respawn: Respawn { max_retries: n.respawn.max_retries, delay_s },
            remaps,
            env,
            params,
            world: n.world,
        }
    }

    fn executable(&mut self, n: &RawNode, name: &str, lookup: &ExecutableLookup) -> String {
        let exe = n.executable.get_ref();
        let key = format!("node.{name}.executable");
        if exe.trim().is_empty() {
            self.error(n.executable.span(), key, "the executable is empty");
            return exe.clone();
        }
        let ExecutableLookup::Resolve { dirs, search_path } = lookup else {
            return exe.clone();
        };
        match find_executable(exe, dirs, *search_path) {
            Ok(p) => p.display().to_string(),
            Err(m) => {
                self.error(n.executable.span(), key, m);
                exe.clone()
            }
        }
    }

    /// File order, refined so that every node comes after its `start_after` nodes.
    fn start_order(&mut self, raw: &RawGraphFile) -> Vec<usize> {
        let index: HashMap<&str, usize> =
            raw.node.iter().enumerate().map(|(i, n)| (n.get_ref().name.get_ref().as_str(), i)).collect();
        let mut deps: Vec<Vec<usize>> = vec![Vec::new(); raw.node.len()];
        let mut ok = true;
        for (i, node) in raw.node.iter().enumerate() {
            let n = node.get_ref();
            let name = n.name.get_ref();
            let mut seen = HashSet::new();
            for (j, after) in n.start_after.iter().enumerate() {
                let key = format!("node.{name}.start_after[{j}]");
                let target = after.get_ref().as_str();
                if target == name {
                    self.error(after.span(), key, "a node cannot start after itself");
                    ok = false;
                } else if !seen.insert(target) {
                    self.error(after.span(), key, format!("`{target}` is listed twice"));
                } else if let Some(&t) = index.get(target) {
                    deps[i].push(t);
                } else {
                    let names: Vec<&str> = index.keys().copied().collect();
                    let mut names = names;
                    names.sort_unstable();
                    self.error(after.span(), key, format!("no node named `{target}` (nodes: {})", names.join(", ")));
                    ok = false;
                }
            }
        }
        if !ok {
            return (0..raw.node.len()).collect();
        }
        let mut placed = vec![false; raw.node.len()];
        let mut order = Vec::with_capacity(raw.node.len());
        while order.len() < raw.node.len() {
            let next = (0..raw.node.len()).find(|&i| !placed[i] && deps[i].iter().all(|&d| placed[d]));
            if let Some(i) = next {
                placed[i] = true;
                order.push(i);
                continue;
            }
            // No node can go next: the unplaced ones hold a cycle. Name it.
            let start = (0..raw.node.len()).find(|&i| !placed[i]).unwrap_or(0);
            let cycle = find_cycle(&deps, &placed, start);
            let names: Vec<&str> = cycle.iter().map(|&i| raw.node[i].get_ref().name.get_ref().as_str()).collect();
            let first = &raw.node[cycle[0]].get_ref();
            let span = first.start_after.first().map_or_else(|| first.name.span(), Spanned::span);
            self.error(
                span,
                format!("node.{}.start_after", names[0]),
                format!("start_after has a cycle: {}", names.join(" -> ")),
            );
            return (0..raw.node.len()).collect();
        }
        order
    }
}

/// Follows unplaced dependencies from `start` until a node repeats; returns the cycle
/// with its first node repeated at the end (`a -> b -> a`).
fn find_cycle(deps: &[Vec<usize>], placed: &[bool], start: usize) -> Vec<usize> {
    let mut path = vec![start];
    let mut at = start;
    loop {
        let Some(&next) = deps[at].iter().find(|&&d| !placed[d]) else {
            return path;
        };
        if let Some(pos) = path.iter().position(|&p| p == next) {
            let mut cycle = path[pos..].to_vec();
            cycle.push(next);
            return cycle;
        }
        path.push(next);
        at = next;
    }
}

/// [`substitute`] in every string of a node's params (nested tables and arrays too);
/// `(key, message)` of each that fails goes to `errors`.
fn substitute_params(table: &mut toml::Table, vars: &[(&str, &str)], key: &str, errors: &mut Vec<(String, String)>) {
    fn value(v: &mut toml::Value, vars: &[(&str, &str)], key: &str, errors: &mut Vec<(String, String)>) {
        match v {
            toml::Value::String(s) => match substitute(s, vars) {
                Ok(done) => *s = done,
                Err(m) => errors.push((key.to_owned(), m)),
            },
            toml::Value::Array(items) => {
                for (i, item) in items.iter_mut().enumerate() {
                    value(item, vars, &format!("{key}[{i}]"), errors);
                }
            }
            toml::Value::Table(t) => substitute_params(t, vars, key, errors),
            _ => {}
        }
    }
    for (k, v) in table.iter_mut() {
        value(v, vars, &format!("{key}.{k}"), errors);
    }
}

/// Replaces `{var}` placeholders; an unknown `{word}` is an error (typo protection), and
/// so is a result that still holds a placeholder. Braces around anything that is not a
/// lowercase word are left alone.
pub fn substitute(template: &str, vars: &[(&str, &str)]) -> Result<String, String> {
    let mut out = String::with_capacity(template.len());
    let mut rest = template;
    while let Some((start, word, end)) = next_placeholder(rest) {
        let Some((_, v)) = vars.iter().find(|(k, _)| *k == word) else {
            let known: Vec<String> = vars.iter().map(|(k, _)| format!("{{{k}}}")).collect();
            return Err(format!("unknown placeholder `{{{word}}}` (known here: {})", known.join(", ")));
        };
        out.push_str(&rest[..start]);
        out.push_str(v);
        rest = &rest[end..];
    }
    out.push_str(rest);
    // `{run_dir}/graph.toml` must load again as the same graph: a value that still holds
    // a placeholder after substitution (`{{node}}` becomes `{sim}`) would be substituted
    // again. Placeholders have no escape, so such a value is refused.
    if let Some((start, word, end)) = next_placeholder(&out) {
        return Err(format!(
            "`{template}` becomes `{out}`, which holds `{{{word}}}` (bytes {start}..{end}) and would be substituted again \
             when the graph loads from graph.toml; placeholders have no escape"
        ));
    }
    Ok(out)
}

/// The first `{word}` of `s` (a lowercase word, `_` allowed): its start, the word and
/// the end after its `}`.
fn next_placeholder(s: &str) -> Option<(usize, &str, usize)> {
    let mut from = 0;
    while let Some(open) = s[from..].find('{').map(|i| from + i) {
        let after = &s[open + 1..];
        let n = after.find(|c: char| !(c.is_ascii_lowercase() || c == '_')).unwrap_or(after.len());
        if n > 0 && after[n..].starts_with('}') {
            return Some((open, &after[..n], open + n + 2));
        }
        from = open + 1;
    }
    None
}

fn check_name(name: &str, what: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err(format!("the {what} is empty"));
    }
    if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-')) {
        return Err(format!(
            "the {what} `{name}` has `{c}`: use letters, digits, `_` and `-` (it names files and --set targets)"
        ));
    }
    Ok(())
}

fn check_namespace(ns: &str) -> Result<(), String> {
    if ns.is_empty() {
        return Err("the namespace is empty".into());
    }
    if ns.starts_with('/') || ns.ends_with('/') || ns.contains("//") {
        return Err(format!(
            "the namespace `{ns}` must be `/`-separated non-empty chunks, without a leading or trailing `/`"
        ));
    }
    if let Some(c) = ns.chars().find(|c| c.is_whitespace() || matches!(c, '*' | '$' | '?' | '#')) {
        return Err(format!("the namespace `{ns}` has `{c}`, which zenoh key expressions reserve"));
    }
    Ok(())
}

fn check_seconds(s: f64) -> Result<(), String> {
    if (0.0..=86_400.0).contains(&s) { Ok(()) } else { Err(format!("expected seconds in 0..=86400, got {s}")) }
}

fn check_endpoint(e: &str) -> Result<(), String> {
    let ok = e.split_once('/').is_some_and(|(proto, addr)| {
        !proto.is_empty()
            && proto.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
            && !addr.is_empty()
            && !addr.contains(char::is_whitespace)
    });
    if ok {
        Ok(())
    } else {
        Err(format!("`{e}` is not a zenoh endpoint: expected PROTOCOL/ADDRESS, e.g. \"tcp/10.0.0.2:7447\""))
    }
}

/// Finds an executable: a value with a `/` is a path (relative to the working
/// directory); a bare name is looked for in `dirs`, then on `PATH`.
pub fn find_executable(exe: &str, dirs: &[PathBuf], search_path: bool) -> Result<PathBuf, String> {
    if exe.contains('/') {
        let p = PathBuf::from(exe);
        return if is_executable(&p) {
            Ok(std::path::absolute(&p).unwrap_or(p))
        } else if p.exists() {
            Err(format!("`{exe}` is not an executable file"))
        } else {
            Err(format!("`{exe}` does not exist"))
        };
    }
    let mut searched: Vec<PathBuf> = dirs.to_vec();
    if let Some(path) = std::env::var_os("PATH").filter(|_| search_path) {
        searched.extend(std::env::split_paths(&path));
    }
    for dir in &searched {
        let candidate = dir.join(exe);
        if is_executable(&candidate) {
            return Ok(candidate);
        }
    }
    let beside: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    Err(format!(
        "executable `{exe}` not found next to seg-launch ({}){}; is it built? (`cargo build --workspace` puts every workspace binary next to seg-launch)",
        if beside.is_empty() { "unknown directory".to_owned() } else { beside.join(", ") },
        if search_path { " nor on PATH" } else { "" }
    ))
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// `YYYYMMDDTHHMMSSZ` in UTC (no time-zone database needed).
pub fn utc_timestamp(t: SystemTime) -> String {
    let secs = t.duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!("{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z", rem / 3600, (rem / 60) % 60, rem % 60)
}

/// Proleptic Gregorian date from days since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

impl Graph {
    /// The effective graph as a graph file (what `{run_dir}/graph.toml` holds).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// The node with this name.
    pub fn node(&self, name: &str) -> Option<&Node> {
        self.nodes.iter().find(|n| n.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn timestamps_are_utc_dates() {
        assert_eq!(utc_timestamp(SystemTime::UNIX_EPOCH), "19700101T000000Z");
        let t = SystemTime::UNIX_EPOCH + Duration::from_secs(1_709_210_096); // 2024-02-29 12:34:56
        assert_eq!(utc_timestamp(t), "20240229T123456Z");
    }

    #[test]
    fn substitution() {
        let vars = [("run_dir", "/r"), ("node", "sim")];
        assert_eq!(substitute("{run_dir}/{node}.mcap", &vars).unwrap(), "/r/sim.mcap");
        assert_eq!(substitute("{\"a\": 1} {} {X}", &vars).unwrap(), "{\"a\": 1} {} {X}");
        assert!(substitute("{rundir}", &vars).unwrap_err().contains("{rundir}"));
        // A value that is a placeholder after substitution would be substituted again
        // when graph.toml loads: refused.
        let e = substitute("a{{node}}", &vars).unwrap_err();
        assert!(e.contains("`a{sim}`") && e.contains("`{sim}`") && e.contains("no escape"), "{e}");
        let e = substitute("{run_dir}", &[("run_dir", "/r/{x}")]).unwrap_err();
        assert!(e.contains("`{x}`"), "{e}");
        assert_eq!(substitute("{{\"a\": {{}}}} {n_}", &[("n_", "v")]).unwrap(), "{{\"a\": {{}}}} v");
    }

    #[test]
    fn cycles_are_named() {
        let deps = vec![vec![1], vec![2], vec![0]];
        assert_eq!(find_cycle(&deps, &[false; 3], 0), vec![0, 1, 2, 0]);
    }
}
