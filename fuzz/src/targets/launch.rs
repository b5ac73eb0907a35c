//! The launch file parser and validator: `seg_launch::graph::load_str` (parse, defaults,
//! placeholders, every check) on the input as a graph file, executables not looked up.
//! Seeds: `launch/*.toml` and `examples/python/replay.toml`; the dictionary adds their
//! key names to the TOML tokens.
//!
//! Oracle (what seg-launch promises about `{run_dir}/graph.toml`: "it is itself a graph
//! file"): a graph that loads is written with `Graph::to_toml`, which must succeed; that
//! text must load again to the same `to_toml` text; every node's params file text
//! (`toml::to_string` of its params, what the node reads) must parse back to the same
//! table; and every node's zenoh config must be a comment line and JSON.

use super::{Env, Target};
use crate::engine::{InputKind, Outcome, TEXT_TOKENS, identifiers};
use seg_launch::error::SourceFile;
use seg_launch::graph::load_str;
use seg_launch::{ConfigError, ExecutableLookup, Graph, LoadOptions};
use std::time::{Duration, SystemTime};

/// The graph files used as seeds.
pub const SEED_FILES: &[&str] = &[
    "launch/collect.toml",
    "launch/demo.toml",
    "launch/demo-policy.toml",
    "launch/eval.toml",
    "examples/python/replay.toml",
];

/// How the targets load graphs: executables as written, a fixed clock.
pub fn options() -> LoadOptions {
    LoadOptions {
        run_dir: None,
        executables: ExecutableLookup::Skip,
        now: SystemTime::UNIX_EPOCH + Duration::from_secs(1_700_000_000),
    }
}

fn seeds(env: &Env) -> Result<Vec<Vec<u8>>, String> {
    let mut out: Vec<Vec<u8>> = SEED_FILES.iter().map(|f| env.read(f)).collect::<Result<_, _>>()?;
    // A small graph with every key of the format.
    out.push(
        b"[graph]\nname = \"g\"\nrun_dir = \"/tmp/{name}-{timestamp}\"\nnamespace = \"seg/w1\"\ngrace_period_s = 2.5\n\n\
          [zenoh]\nmode = \"client\"\nconnect = [\"tcp/10.0.0.2:7447\"]\nmulticast_scouting = false\n\n\
          [[node]]\nname = \"a\"\nexecutable = \"/bin/true\"\nargs = [\"{run_dir}/x\", \"{node}\", \"{namespace}\"]\n\
          namespace = \"seg/w2\"\nrequired = false\nends_graph = true\npass_common_args = true\nstart_after = [\"b\"]\n\
          remaps = { \"ego/cmd\" = \"ego/cmd_raw\" }\nenv = { RUST_LOG = \"info\", DIR = \"{run_dir}\" }\n\
          respawn = { max_retries = 2, delay_s = 0.5 }\n[node.params]\nx = 1\ny = [1.5, \"s\"]\n[node.params.t]\nz = true\n\n\
          [[node]]\nname = \"b\"\nexecutable = \"b\"\npass_common_args = false\n"
            .to_vec(),
    );
    Ok(out)
}

/// TOML tokens, placeholders, and the key names of the seed files.
pub fn dict(env: &Env) -> Vec<Vec<u8>> {
    let mut d: Vec<Vec<u8>> = TEXT_TOKENS.iter().map(|t| t.as_bytes().to_vec()).collect();
    for w in [
        "[graph]",
        "[zenoh]",
        "[[node]]",
        "[node.params]",
        "[node.respawn]",
        "[node.env]",
        "[node.remaps]",
        "peer",
        "client",
        "tcp/127.0.0.1:7447",
        "graph",
        "zenoh",
    ] {
        d.push(w.as_bytes().to_vec());
    }
    for f in SEED_FILES {
        if let Ok(text) = env.read_text(f) {
            d.extend(identifiers(&text).into_iter().map(String::into_bytes));
        }
    }
    d.sort();
    d.dedup();
    d
}

/// Records each diagnostic's message as a feature.
pub fn diagnostics(out: &mut Outcome, e: &ConfigError) {
    out.count("diagnostics", e.diagnostics.len());
    for d in &e.diagnostics {
        out.add(&d.message);
        let _ = std::hint::black_box(d.to_string());
    }
}

/// The oracle on a graph that loaded (see the module docs).
pub fn check_graph(g: &Graph, out: &mut Outcome) -> Result<(), String> {
    out.count("nodes", g.nodes.len());
    let text = g.to_toml().map_err(|e| format!("graph.toml cannot be written: {e}"))?;
    let again = load_str(&SourceFile::new("graph.toml", text.clone()), &[], &options())
        .map_err(|e| format!("graph.toml does not load again:\n{e}\n--- graph.toml:\n{text}"))?;
    let text2 = again.to_toml().map_err(|e| format!("graph.toml of graph.toml cannot be written: {e}"))?;
    if text2 != text {
        return Err(format!("graph.toml loads as another graph:\n--- first:\n{text}\n--- second:\n{text2}"));
    }
    let ports: Vec<Option<u16>> = (0..g.nodes.len()).map(|i| Some(20_000 + i as u16)).collect();
    for (i, n) in g.nodes.iter().enumerate() {
        let params =
            toml::to_string(&n.params).map_err(|e| format!("node {}: params cannot be written: {e}", n.name))?;
        let back: toml::Table = toml::from_str(&params)
            .map_err(|e| format!("node {}: the params file does not parse: {e}\n{params}", n.name))?;
        let again =
            toml::to_string(&back).map_err(|e| format!("node {}: params cannot be written again: {e}", n.name))?;
        if again != params {
            return Err(format!("node {}: the params file reads as other params:\n{params}\n---\n{again}", n.name));
        }
        let zenoh = seg_launch::zenoh::node_config_text(g, i, &ports);
        let (first, body) = zenoh.split_once('\n').unwrap_or((&zenoh, ""));
        if !first.starts_with("// ") {
            return Err(format!("node {}: the zenoh config does not start with a comment line:\n{zenoh}", n.name));
        }
        serde_json::from_str::<serde_json::Value>(body)
            .map_err(|e| format!("node {}: the zenoh config is not JSON after its comment: {e}\n{zenoh}", n.name))?;
    }
    Ok(())
}

fn run(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    let text = String::from_utf8_lossy(data);
    match load_str(&SourceFile::new("fuzz.toml", text.into_owned()), &[], &options()) {
        Ok(g) => {
            out.add("loaded");
            check_graph(&g, out)
        }
        Err(e) => {
            diagnostics(out, &e);
            Ok(())
        }
    }
}

/// The launch target.
pub static TARGETS: [Target; 1] = [Target {
    name: "launch",
    about: "seg_launch::graph::load_str (parse + validate); oracle: graph.toml loads again to the same graph; \
            seeds: launch/*.toml",
    kind: InputKind::Text,
    hidden: false,
    max_len: 16 * 1024,
    seeds,
    dict,
    run,
    mutate: None,
}];
