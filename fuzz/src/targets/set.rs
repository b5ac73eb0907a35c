//! `--set` parsing: each line of the input is one `--set` argument, fed to every place
//! that takes them: `seg_common::params::{parse_value, apply_set}` (the stack's one
//! rule), the trainer's `TrainConfig::resolve` (`seg-train fit --set`), the data set
//! builder's `DatasetConfig::load` (`seg-train dataset --set`, through
//! `seg_common::params::load_params` as the nodes use it), and the launcher's
//! `SetOverride::parse` and `load_str(launch/collect.toml, sets)`.
//!
//! Oracles: a value that parses, rendered as TOML (`Value::to_string`), parses to the
//! same value; a trainer or data set config that resolves, written as TOML and read
//! back as a file, gives the same TOML; a graph that loads with the overrides passes
//! the launch target's graph.toml oracle.
//!
//! Seeds: every key of the trainer's and the data set builder's default configs as
//! `key=value` lines, the launcher's collect graph params as `NODE.key=value`, and the
//! `--set` examples of the READMEs.

use super::{Env, Target};
use crate::engine::{InputKind, Outcome, TEXT_TOKENS, identifiers};
use seg_launch::error::SourceFile;
use seg_train::TrainConfig;
use seg_train::dataset::DatasetConfig;
use std::sync::OnceLock;

/// Most `--set` lines one input is cut to.
const MAX_SETS: usize = 12;

/// `key=value` lines of a table, dotted keys for nested tables.
fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<String>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(t) if !t.is_empty() => flatten(&key, t, out),
            v => out.push(format!("{key}={v}")),
        }
    }
}

fn table_of<T: serde::Serialize>(v: &T) -> Result<toml::Table, String> {
    match toml::Value::try_from(v).map_err(|e| e.to_string())? {
        toml::Value::Table(t) => Ok(t),
        _ => Err("not a table".into()),
    }
}

fn seeds(env: &Env) -> Result<Vec<Vec<u8>>, String> {
    let mut lines = Vec::new();
    flatten("", &table_of(&TrainConfig::default())?, &mut lines);
    let train = lines.len();
    flatten("", &table_of(&DatasetConfig::default())?, &mut lines);
    let graph = super::launch::options();
    let collect = seg_launch::graph::load_str(
        &SourceFile::new("launch/collect.toml", env.read_text("launch/collect.toml")?),
        &[],
        &graph,
    )
    .map_err(|e| e.to_string())?;
    let launch_from = lines.len();
    for n in &collect.nodes {
        flatten(&n.name, &n.params, &mut lines);
    }
    // Seeds of a few lines each: neighbours share a table, so values interact.
    let mut out: Vec<Vec<u8>> = Vec::new();
    for (i, chunk) in lines[..train].chunks(3).enumerate() {
        if i % 2 == 0 {
            out.push(chunk.join("\n").into_bytes());
        }
    }
    for chunk in lines[train..launch_from].chunks(4) {
        out.push(chunk.join("\n").into_bytes());
    }
    for chunk in lines[launch_from..].chunks(2) {
        out.push(chunk.join("\n").into_bytes());
    }
    for s in [
        "sim.episodes_per_cell=1\nsim.slots=[15]",
        "graph.grace_period_s=2\nzenoh.mode=client\nzenoh.connect=tcp/10.0.0.2:7447",
        "zenoh.listen=[\"tcp/0.0.0.0:0\"]\nzenoh.multicast_scouting=true\ngraph.namespace=seg/w1",
        "cql.alpha=0.5\nnet.d_model=32\ndevice=cpu",
        "recorder.out=\nsim.mode=lockstep\nsim.summary_path=/tmp/run/s.json",
        "sampling.setoff_share=0.5\nrl.gamma=0.99\nnet.actor_hidden=[64, 64]",
        "env.reward.c_goal=10\nk=4\nreplay_tolerance=1e-6",
        "sim.task_types=[\"i\", \"ii\"]\nsim.x={ a = 1 }",
    ] {
        out.push(s.as_bytes().to_vec());
    }
    Ok(out)
}

fn dict(env: &Env) -> Vec<Vec<u8>> {
    let mut d: Vec<Vec<u8>> = TEXT_TOKENS.iter().map(|t| t.as_bytes().to_vec()).collect();
    for w in ["graph.", "zenoh.", "sim.", "=", "==", "lockstep", "/tmp/run", "tcp/10.0.0.2:7447", "cuda:0", "~"] {
        d.push(w.as_bytes().to_vec());
    }
    if let Ok(seeds) = seeds(env) {
        for s in seeds {
            d.extend(identifiers(&String::from_utf8_lossy(&s)).into_iter().map(String::into_bytes));
        }
    }
    d.sort();
    d.dedup();
    d
}

/// Equality of TOML values where NaN equals NaN (floats by bits otherwise).
fn same(a: &toml::Value, b: &toml::Value) -> bool {
    use toml::Value as V;
    match (a, b) {
        (V::Float(x), V::Float(y)) => x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
        (V::Array(x), V::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q)),
        (V::Table(x), V::Table(y)) => x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w))),
        (a, b) => a == b,
    }
}

/// Records an error with the `--set` arguments it quotes taken out (they would make
/// every input a new outcome): each argument, its key and its value, in backticks or
/// after `--set `, longest first.
fn scrubbed(out: &mut Outcome, what: &str, e: &dyn std::fmt::Display, sets: &[String]) {
    let mut parts: Vec<&str> = Vec::new();
    for s in sets {
        parts.push(s);
        if let Some((k, v)) = s.split_once('=') {
            parts.extend([k, k.trim(), v, v.trim()]);
        }
    }
    parts.retain(|p| !p.is_empty());
    parts.sort_by_key(|p| std::cmp::Reverse(p.len()));
    parts.dedup();
    let mut text = format!("{what}: {e}");
    for p in &parts {
        text = text.replace(&format!("--set {p}"), "--set ARG").replace(&format!("`{p}`"), "`V`");
    }
    out.add(&text);
}

/// The value oracle of one `--set` argument, and the parsers of one argument.
fn check_value(arg: &str, out: &mut Outcome) -> Result<(), String> {
    let raw = arg.split_once('=').map(|(_, v)| v);
    let quoted = [arg.to_owned()];
    match raw.map(|r| (r, seg_common::params::parse_value(r.trim()))) {
        None => out.add("no ="),
        Some((raw, Ok(v))) => {
            out.add(&format!("value {}", v.type_str()));
            let rendered = v.to_string();
            let back = seg_common::params::parse_value(&rendered)
                .map_err(|e| format!("`{raw}` parses as {v:?}, rendered `{rendered}`, which does not parse: {e}"))?;
            if !same(&v, &back) {
                return Err(format!("`{raw}` parses as {v:?}; rendered `{rendered}` parses as {back:?}"));
            }
        }
        Some((_, Err(e))) => scrubbed(out, "value", &e, &quoted),
    }
    let mut t = toml::Table::new();
    if let Err(e) = seg_common::params::apply_set(&mut t, arg) {
        scrubbed(out, "apply_set", &e, &quoted);
    }
    match seg_launch::overrides::SetOverride::parse(arg) {
        Ok(s) => out.count("launch key depth", s.key.len()),
        Err(d) => scrubbed(out, "launch", &d.message, &quoted),
    }
    Ok(())
}

fn check_train(sets: &[String], out: &mut Outcome) -> Result<(), String> {
    match TrainConfig::resolve(None, sets) {
        Ok(cfg) => {
            out.add("train config");
            let text = cfg.to_toml().map_err(|e| format!("a resolved trainer config cannot be written: {e}"))?;
            let back = TrainConfig::resolve(Some(("config.toml", &text)), &[])
                .map_err(|e| format!("a resolved trainer config, written, does not resolve: {e}\n{text}"))?;
            let again = back.to_toml().map_err(|e| e.to_string())?;
            if again != text {
                return Err(format!("a trainer config reads back as another:\n{text}\n---\n{again}"));
            }
        }
        Err(e) => scrubbed(out, "train", &e, sets),
    }
    Ok(())
}

fn check_dataset(sets: &[String], out: &mut Outcome) -> Result<(), String> {
    match DatasetConfig::load(None, sets) {
        Ok(cfg) => {
            out.add("dataset config");
            let text = toml::to_string(&cfg).map_err(|e| format!("a data set config cannot be written: {e}"))?;
            let back: DatasetConfig = toml::from_str(&text)
                .map_err(|e| format!("a data set config, written, does not read back: {e}\n{text}"))?;
            back.validate().map_err(|e| format!("a data set config, written and read back, is invalid: {e}"))?;
            let again = toml::to_string(&back).map_err(|e| e.to_string())?;
            if again != text {
                return Err(format!("a data set config reads back as another:\n{text}\n---\n{again}"));
            }
        }
        Err(e) => scrubbed(out, "dataset", &e, sets),
    }
    Ok(())
}

fn check_launch(sets: &[String], out: &mut Outcome) -> Result<(), String> {
    static COLLECT: OnceLock<Option<SourceFile>> = OnceLock::new();
    let Some(source) = COLLECT.get_or_init(|| {
        let env = Env::default();
        env.read_text("launch/collect.toml").ok().map(|t| SourceFile::new("launch/collect.toml", t))
    }) else {
        return Err("launch/collect.toml cannot be read".into());
    };
    match seg_launch::graph::load_str(source, sets, &super::launch::options()) {
        Ok(g) => {
            out.add("graph loaded");
            super::launch::check_graph(&g, out)
        }
        Err(e) => {
            super::launch::diagnostics(out, &e);
            Ok(())
        }
    }
}

fn run(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    let text = String::from_utf8_lossy(data);
    let sets: Vec<String> = text.split('\n').take(MAX_SETS).map(str::to_owned).collect();
    for s in &sets {
        check_value(s, out)?;
    }
    check_train(&sets, out)?;
    check_dataset(&sets, out)?;
    check_launch(&sets, out)
}

/// The `--set` target.
pub static TARGETS: [Target; 1] = [Target {
    name: "set",
    about: "--set lines into parse_value, apply_set, TrainConfig::resolve, DatasetConfig::load, the launcher; \
            oracles: value and config round trips",
    kind: InputKind::Text,
    hidden: false,
    max_len: 4096,
    seeds,
    dict,
    run,
    mutate: None,
}];
