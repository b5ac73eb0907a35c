//! `--set TARGET.key=value` overrides, applied to the raw graph before validation.
//!
//! - `NODE.key=value` (also `NODE.table.key=value`) replaces a parameter of node `NODE`.
//!   The key must already be in that node's `params` (typos are errors, not new keys), and
//!   the new value must have the same TOML type (an integer may replace a float).
//! - `graph.key=value` replaces `name`, `run_dir`, `namespace` or `grace_period_s`.
//! - `zenoh.key=value` replaces `mode`, `connect`, `listen` or `multicast_scouting`.
//!
//! The value follows the one rule of every `--set` in the stack,
//! [`seg_common::params::parse_value`]: a TOML value (`1`, `2.5`, `true`, `"text"`,
//! `["i", "ii"]`, `{ a = 1 }`), or a bare word or path that is not valid TOML
//! (`lockstep`, `/tmp/run`, `tcp/10.0.0.2:7447`) taken as a string.

// `Diagnostic` is large, and these functions return it by value; they run once per
// `--set` argument, so the size costs nothing worth boxing for.
#![allow(clippy::result_large_err)]

use std::ops::Range;

use toml::{Spanned, Value};

use crate::config::{RawGraphFile, ZenohMode};
use crate::error::{Diagnostic, Origin};

/// Spans at or above this value stand for "given by `--set` number `span - BASE`" instead
/// of a place in the file. Real files are far smaller.
pub(crate) const SET_SPAN_BASE: usize = usize::MAX / 2;

/// One parsed `--set` argument.
#[derive(Debug, Clone, PartialEq)]
pub struct SetOverride {
    /// The argument as given.
    pub arg: String,
    /// `graph`, `zenoh` or a node name.
    pub target: String,
    /// The key path below the target (at least one element).
    pub key: Vec<String>,
    /// The new value.
    pub value: Value,
}

impl SetOverride {
    /// Parses `TARGET.key[.key...]=value`.
    pub fn parse(arg: &str) -> Result<Self, Diagnostic> {
        let err =
            |message: String| Diagnostic { origin: Origin::CommandLine { arg: arg.to_owned() }, key: None, message };
        let Some((lhs, raw_value)) = arg.split_once('=') else {
            return Err(err("expected TARGET.key=value (e.g. sim.episodes_per_cell=1)".into()));
        };
        let mut parts = lhs.trim().split('.').map(str::trim);
        let target = parts.next().unwrap_or_default().to_owned();
        let key: Vec<String> = parts.map(str::to_owned).collect();
        if target.is_empty() || key.is_empty() || key.iter().any(String::is_empty) {
            return Err(err(format!(
                "`{lhs}` is not TARGET.key: expected a node name, `graph` or `zenoh`, a dot, and a key"
            )));
        }
        let value = seg_common::params::parse_value(raw_value.trim()).map_err(err)?;
        Ok(Self { arg: arg.to_owned(), target, key, value })
    }

    fn diagnostic(&self, message: String) -> Diagnostic {
        Diagnostic {
            origin: Origin::CommandLine { arg: self.arg.clone() },
            key: Some(format!("{}.{}", self.target, self.key.join("."))),
            message,
        }
    }
}

/// Applies every override in order (a later one wins). Values that replace file values
/// carry a span of [`SET_SPAN_BASE`] + index, so later checks blame the `--set` argument.
pub fn apply(raw: &mut RawGraphFile, sets: &[SetOverride]) -> Result<(), Vec<Diagnostic>> {
    let mut errors = Vec::new();
    for (i, set) in sets.iter().enumerate() {
        let span = SET_SPAN_BASE + i..SET_SPAN_BASE + i + 1;
        let result = match set.target.as_str() {
            "graph" => apply_graph(raw, set, span),
            "zenoh" => apply_zenoh(raw, set, span),
            _ => apply_params(raw, set),
        };
        if let Err(d) = result {
            errors.push(d);
        }
    }
    if errors.is_empty() { Ok(()) } else { Err(errors) }
}

fn single_key<'a>(set: &'a SetOverride, known: &[&str]) -> Result<&'a str, Diagnostic> {
    match set.key.as_slice() {
        [k] if known.contains(&k.as_str()) => Ok(k),
        _ => Err(set.diagnostic(format!(
            "unknown key `{}` in [{}] (known: {})",
            set.key.join("."),
            set.target,
            known.join(", ")
        ))),
    }
}

fn want_string(set: &SetOverride, span: Range<usize>) -> Result<Spanned<String>, Diagnostic> {
    match &set.value {
        Value::String(s) => Ok(Spanned::new(span, s.clone())),
        other => Err(set.diagnostic(format!("expected a string, got {}", other.type_str()))),
    }
}

fn want_strings(set: &SetOverride, span: &Range<usize>) -> Result<Vec<Spanned<String>>, Diagnostic> {
    let items = match &set.value {
        Value::String(s) => return Ok(vec![Spanned::new(span.clone(), s.clone())]),
        Value::Array(items) => items,
        other => {
            return Err(set.diagnostic(format!("expected an array of strings, got {}", other.type_str())));
        }
    };
    items
        .iter()
        .map(|v| match v {
            Value::String(s) => Ok(Spanned::new(span.clone(), s.clone())),
            other => Err(set.diagnostic(format!("expected an array of strings, found {} in it", other.type_str()))),
        })
        .collect()
}

fn apply_graph(raw: &mut RawGraphFile, set: &SetOverride, span: Range<usize>) -> Result<(), Diagnostic> {
    let key =
        single_key(set, &["name", "run_dir", "namespace", "grace_period_s", "worlds", "first_world", "total_worlds"])?;
    let g = &mut raw.graph;
    match key {
        "name" => g.name = want_string(set, span)?,
        "run_dir" => g.run_dir = Some(want_string(set, span)?),
        "namespace" => g.namespace = Some(want_string(set, span)?),
        "worlds" | "first_world" | "total_worlds" => {
            let n = match &set.value {
                Value::Integer(i) => u32::try_from(*i)
                    .map_err(|_| set.diagnostic(format!("expected a world count or index, got {i}")))?,
                other => return Err(set.diagnostic(format!("expected an integer, got {}", other.type_str()))),
            };
            let field = match key {
                "worlds" => &mut g.worlds,
                "first_world" => &mut g.first_world,
                _ => &mut g.total_worlds,
            };
            *field = Some(Spanned::new(span, n));
        }
        _ => {
            let secs = match &set.value {
                Value::Float(f) => *f,
                Value::Integer(i) => *i as f64,
                other => {
                    return Err(set.diagnostic(format!("expected a number, got {}", other.type_str())));
                }
            };
            g.grace_period_s = Some(Spanned::new(span, secs));
        }
    }
    Ok(())
}

fn apply_zenoh(raw: &mut RawGraphFile, set: &SetOverride, span: Range<usize>) -> Result<(), Diagnostic> {
    let key = single_key(set, &["mode", "connect", "listen", "multicast_scouting"])?;
    let z = &mut raw.zenoh;
    match key {
        "mode" => {
            z.mode = match &set.value {
                Value::String(s) if s == "peer" => ZenohMode::Peer,
                Value::String(s) if s == "client" => ZenohMode::Client,
                _ => return Err(set.diagnostic("expected `peer` or `client`".into())),
            }
        }
        "connect" => z.connect = want_strings(set, &span)?,
        "listen" => z.listen = want_strings(set, &span)?,
        _ => {
            z.multicast_scouting = match &set.value {
                Value::Boolean(b) => *b,
                other => {
                    return Err(set.diagnostic(format!("expected true or false, got {}", other.type_str())));
                }
            }
        }
    }
    Ok(())
}

fn apply_params(raw: &mut RawGraphFile, set: &SetOverride) -> Result<(), Diagnostic> {
    let names: Vec<String> = raw.node.iter().map(|n| n.get_ref().name.get_ref().clone()).collect();
    let Some(node) = raw.node.iter_mut().find(|n| n.get_ref().name.get_ref() == &set.target) else {
        return Err(Diagnostic {
            key: None,
            ..set.diagnostic(format!(
                "no node named `{}` (nodes: {}; or `graph`, `zenoh`)",
                set.target,
                names.join(", ")
            ))
        });
    };
    let node = node.get_mut();
    let mut table = &mut node.params;
    let (last, parents) = set.key.split_last().ok_or_else(|| set.diagnostic("missing key".into()))?;
    for (depth, part) in parents.iter().enumerate() {
        let here = set.key[..=depth].join(".");
        match table.get(part) {
            Some(Value::Table(_)) => {}
            Some(other) => {
                return Err(set.diagnostic(format!(
                    "param `{here}` of node `{}` is {}, not a table",
                    set.target,
                    other.type_str()
                )));
            }
            None => {
                return Err(set.diagnostic(unknown_param(&set.target, &here, table)));
            }
        }
        let Some(Value::Table(t)) = table.get_mut(part) else {
            return Err(set.diagnostic("internal: param table vanished".into()));
        };
        table = t;
    }
    let Some(old) = table.get(last) else {
        return Err(set.diagnostic(unknown_param(&set.target, &set.key.join("."), table)));
    };
    let new = match (old, &set.value) {
        (Value::Float(_), Value::Integer(i)) => Value::Float(*i as f64),
        (old, new) if old.same_type(new) => new.clone(),
        (old, new) => {
            return Err(set.diagnostic(format!(
                "param `{}` of node `{}` is {} in the graph file, the new value is {}",
                set.key.join("."),
                set.target,
                old.type_str(),
                new.type_str()
            )));
        }
    };
    table.insert(last.clone(), new);
    Ok(())
}

fn unknown_param(node: &str, key: &str, table: &toml::Table) -> String {
    let known: Vec<&str> = table.keys().map(String::as_str).collect();
    format!(
        "node `{node}` has no param `{key}` in the graph file (its params here: {}); add it to the file to set it",
        if known.is_empty() { "none".to_owned() } else { known.join(", ") }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_values() {
        let s = SetOverride::parse("sim.episodes_per_cell=1").unwrap();
        assert_eq!(s.target, "sim");
        assert_eq!(s.key, vec!["episodes_per_cell"]);
        assert_eq!(s.value, Value::Integer(1));
        let s = SetOverride::parse("sim.task_types=[\"i\"]").unwrap();
        assert_eq!(s.value, Value::Array(vec![Value::String("i".into())]));
        let s = SetOverride::parse("sim.mode=lockstep").unwrap();
        assert_eq!(s.value, Value::String("lockstep".into()));
        let s = SetOverride::parse("zenoh.connect=tcp/10.0.0.2:7447").unwrap();
        assert_eq!(s.value, Value::String("tcp/10.0.0.2:7447".into()));
        let s = SetOverride::parse("a.b.c=\"x y\"").unwrap();
        assert_eq!(s.key, vec!["b", "c"]);
    }

    #[test]
    fn rejects_malformed() {
        for bad in ["sim", "sim=1", ".x=1", "sim.=1", "sim.x=[1,", "sim.x=1 2"] {
            let e = SetOverride::parse(bad).unwrap_err();
            assert!(matches!(e.origin, Origin::CommandLine { .. }), "{bad}");
        }
    }
}
