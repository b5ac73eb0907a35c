//! Params: a TOML table from `--params FILE`, then `--set key=value` overrides, into a
//! serde struct (which should use `#[serde(deny_unknown_fields)]` and
//! `#[serde(default)]`, so that defaults live in code and typos are errors). The one
//! `--set` rule of the nodes (`seg_node::load_params`), the data set builder and the
//! trainer (`seg-train fit --set`); the launcher's `--set TARGET.key=value` adds the
//! node name in front and keeps source spans for its diagnostics.

use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A params file that cannot be read or parsed, or an override that cannot be applied.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The file given with `--params` could not be read.
    #[error("params file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The params (file and overrides) do not deserialise.
    #[error("params ({origin}): {message}")]
    Parse {
        /// `file PATH`, `defaults`, `... with --set k=v`.
        origin: String,
        /// The parser's message (line, key).
        message: String,
    },
    /// A `--set` argument that is not `key=value`, or whose key cannot be set.
    #[error("bad argument {arg}: {message}")]
    BadSet {
        /// The argument as given (`--set k=v`).
        arg: String,
        /// What is wrong with it.
        message: String,
    },
}

/// Loads params of type `P`: the file's table (if any), with each `key=value` of `sets`
/// applied on top (dotted keys reach into tables; the value is parsed as TOML and, if
/// that fails, taken as a string, so `--set mode=lockstep` works). Errors name the file
/// (with the line) or the override, and the key.
pub fn load_params<P: DeserializeOwned>(file: Option<&Path>, sets: &[String]) -> Result<P, ParamsError> {
    let (mut table, origin) = match file {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|source| ParamsError::Read { path: path.to_owned(), source })?;
            let origin = format!("file {}", path.display());
            // Parse straight into P first when there is nothing to override: the error
            // then points at the file's own line.
            if sets.is_empty() {
                return toml::from_str::<P>(&text).map_err(|e| ParamsError::Parse { origin, message: e.to_string() });
            }
            let table = toml::from_str::<toml::Table>(&text)
                .map_err(|e| ParamsError::Parse { origin: origin.clone(), message: e.to_string() })?;
            (table, origin)
        }
        None => (toml::Table::new(), "defaults".to_owned()),
    };
    for set in sets {
        apply_set(&mut table, set)?;
    }
    let origin = if sets.is_empty() { origin } else { format!("{origin} with --set {}", sets.join(" --set ")) };
    P::deserialize(toml::Value::Table(table)).map_err(|e| ParamsError::Parse { origin, message: e.to_string() })
}

/// Merges the TOML tree `src` into `dst`, table by table (`src`'s values win): how a
/// config file, `--set`s and partial overrides go over defaults everywhere in the stack.
pub fn merge(dst: &mut toml::Value, src: toml::Value) {
    match (dst, src) {
        (toml::Value::Table(d), toml::Value::Table(s)) => {
            for (k, v) in s {
                match d.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        d.insert(k, v);
                    }
                }
            }
        }
        (d, s) => *d = s,
    }
}

/// Applies one `key=value` override to `table`.
pub fn apply_set(table: &mut toml::Table, set: &str) -> Result<(), ParamsError> {
    let bad = |message: &str| ParamsError::BadSet { arg: format!("--set {set}"), message: message.to_owned() };
    let (key, value) = set.split_once('=').ok_or_else(|| bad("expected key=value"))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(bad("empty key"));
    }
    let value = parse_value(value.trim()).map_err(|m| bad(&m))?;
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or(key);
    let mut current = table;
    for part in parts {
        let entry = current.entry(part.to_owned()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry.as_table_mut().ok_or_else(|| bad(&format!("`{part}` is not a table")))?;
    }
    current.insert(last.to_owned(), value);
    Ok(())
}

/// A `--set` value, the one rule of every `--set` in the stack (nodes, trainer, launcher):
/// a TOML value (`3`, `2.5`, `true`, `"text"`, `[1, 2]`, `{ a = 1 }`), or a bare word or
/// path that is not valid TOML (`lockstep`, `/tmp/run`, `tcp/10.0.0.2:7447`) taken as a
/// string; nothing (`recorder=`) is the empty string. Anything else (`[1, 2`, `two
/// words`) is an error that says to quote strings.
pub fn parse_value(text: &str) -> Result<toml::Value, String> {
    if text.is_empty() {
        return Ok(toml::Value::String(String::new()));
    }
    // A TOML value parses as the right-hand side of a key.
    match toml::from_str::<toml::Table>(&format!("v = {text}")) {
        Ok(mut t) if t.len() == 1 => Ok(t.remove("v").unwrap_or_else(|| toml::Value::String(text.to_owned()))),
        Ok(_) => Err(format!("the value `{text}` is more than one TOML value; quote strings, e.g. '\"text\"'")),
        Err(e) => {
            let bare = text.chars().next().is_some_and(|c| c.is_alphabetic() || matches!(c, '/' | '.' | '_' | '~'))
                && !text
                    .chars()
                    .any(|c| c.is_whitespace() || matches!(c, '"' | '\'' | '[' | ']' | '{' | '}' | ',' | '=' | '#'));
            if bare {
                Ok(toml::Value::String(text.to_owned()))
            } else {
                Err(format!(
                    "the value `{text}` is not a TOML value ({}); quote strings, e.g. '\"text\"'",
                    e.message().trim()
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields, default)]
    struct P {
        seed: u64,
        mode: String,
        slots: Vec<u8>,
        inner: Inner,
    }

    #[derive(Debug, Deserialize, PartialEq, Default)]
    #[serde(deny_unknown_fields, default)]
    struct Inner {
        timeout_s: f64,
    }

    impl Default for P {
        fn default() -> Self {
            P { seed: 7, mode: "lockstep".into(), slots: vec![15, 16], inner: Inner::default() }
        }
    }

    fn write(text: &str) -> tempfile_path::TempFile {
        tempfile_path::TempFile::new(text)
    }

    /// A tiny temp-file helper (no extra dependency).
    mod tempfile_path {
        pub struct TempFile(pub std::path::PathBuf);
        impl TempFile {
            pub fn new(text: &str) -> Self {
                static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
                let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let p = std::env::temp_dir().join(format!("seg-common-params-{}-{n}.toml", std::process::id()));
                std::fs::write(&p, text).unwrap();
                TempFile(p)
            }
        }
        impl Drop for TempFile {
            fn drop(&mut self) {
                let _ = std::fs::remove_file(&self.0);
            }
        }
    }

    #[test]
    fn defaults_file_and_overrides_combine() {
        assert_eq!(load_params::<P>(None, &[]).unwrap(), P::default());
        let f = write("seed = 3\n[inner]\ntimeout_s = 1.5\n");
        let p: P = load_params(Some(&f.0), &[]).unwrap();
        assert_eq!((p.seed, p.inner.timeout_s), (3, 1.5));
        let p: P =
            load_params(Some(&f.0), &["seed=9".into(), "mode=realtime".into(), "slots=[11, 12]".into()]).unwrap();
        assert_eq!((p.seed, p.mode.as_str(), p.slots), (9, "realtime", vec![11, 12]));
        let p: P = load_params(None, &["inner.timeout_s=2.0".into()]).unwrap();
        assert_eq!(p.inner.timeout_s, 2.0);
    }

    #[test]
    fn unknown_key_in_file_names_file_line_and_key() {
        let f = write("seed = 3\nsede = 4\n");
        let err = load_params::<P>(Some(&f.0), &[]).unwrap_err().to_string();
        assert!(err.contains(&f.0.display().to_string()), "{err}");
        assert!(err.contains("line 2"), "{err}");
        assert!(err.contains("sede"), "{err}");
    }

    #[test]
    fn unknown_or_bad_override_names_the_key() {
        let err = load_params::<P>(None, &["sede=4".into()]).unwrap_err().to_string();
        assert!(err.contains("sede") && err.contains("--set"), "{err}");
        let err = load_params::<P>(None, &["seed=-1".into()]).unwrap_err().to_string();
        assert!(err.contains("--set seed=-1"), "{err}");
        let err = load_params::<P>(None, &["noequals".into()]).unwrap_err().to_string();
        assert!(err.contains("key=value"), "{err}");
    }

    #[test]
    fn values_are_toml_or_bare_words() {
        let v = |t: &str| parse_value(t).unwrap();
        assert_eq!(v("3"), toml::Value::Integer(3));
        assert_eq!(v("2.5"), toml::Value::Float(2.5));
        assert_eq!(v("true"), toml::Value::Boolean(true));
        assert_eq!(v("\"two words\""), toml::Value::String("two words".into()));
        assert_eq!(v("[11, 12]"), toml::Value::Array(vec![toml::Value::Integer(11), toml::Value::Integer(12)]));
        for bare in ["lockstep", "/tmp/run", "tcp/10.0.0.2:7447", "save:/tmp/p.rrd", "cuda:0"] {
            assert_eq!(v(bare), toml::Value::String(bare.into()), "{bare}");
        }
        assert_eq!(v(""), toml::Value::String(String::new()));
        for bad in ["[1, 2", "two words", "1 2", "{ a = }"] {
            let e = parse_value(bad).unwrap_err();
            assert!(e.contains("quote strings"), "{bad}: {e}");
        }
        let err = load_params::<P>(None, &["slots=[11, 12".into()]).unwrap_err().to_string();
        assert!(err.contains("--set slots=[11, 12") && err.contains("quote strings"), "{err}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = load_params::<P>(Some(Path::new("/nonexistent/p.toml")), &[]).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/p.toml"), "{err}");
    }
}
