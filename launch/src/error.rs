//! Configuration errors that say where the mistake is: file, line:column and key, or the
//! `--set` argument that caused it.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Where a configuration problem was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// A place in a graph file.
    File {
        /// The graph file as it was named on the command line.
        path: PathBuf,
        /// 1-based line, when the problem has a place in the text.
        line: Option<usize>,
        /// 1-based column (in characters), with `line`.
        column: Option<usize>,
        /// The offending source line with a caret marker under the span, when known.
        snippet: Option<String>,
    },
    /// A `--set` argument on the command line.
    CommandLine {
        /// The argument as given, e.g. `sim.episodes_per_cell=1`.
        arg: String,
    },
}

/// One configuration problem.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Diagnostic {
    /// Where it is.
    pub origin: Origin,
    /// The dotted key it concerns, e.g. `node.sim.respawn.max_retries`, when known.
    pub key: Option<String>,
    /// What is wrong, in words.
    pub message: String,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let key = self.key.as_ref().map(|k| format!("key `{k}`: ")).unwrap_or_default();
        match &self.origin {
            Origin::File { path, line, column, snippet } => {
                write!(f, "{}", path.display())?;
                if let (Some(line), Some(column)) = (line, column) {
                    write!(f, ":{line}:{column}")?;
                }
                write!(f, ": {key}{}", self.message)?;
                if let Some(snippet) = snippet {
                    write!(f, "\n{snippet}")?;
                }
                Ok(())
            }
            Origin::CommandLine { arg } => write!(f, "--set {arg}: {key}{}", self.message),
        }
    }
}

/// A graph that cannot be launched as written: one or more [`Diagnostic`]s. Nothing has
/// been started when this is returned.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    /// Every problem found, in file order where the file gave them.
    pub diagnostics: Vec<Diagnostic>,
}

impl ConfigError {
    /// An error with a single diagnostic.
    pub fn single(diagnostic: Diagnostic) -> Self {
        Self { diagnostics: vec![diagnostic] }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.diagnostics.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "error: {d}")?;
        }
        Ok(())
    }
}

/// The text of a graph file, for turning byte spans into line:column, snippets and
/// dotted key paths.
#[derive(Debug, Clone)]
pub struct SourceFile {
    path: PathBuf,
    text: String,
}

impl SourceFile {
    /// Wraps a file's path (as the user named it) and its text.
    pub fn new(path: impl Into<PathBuf>, text: impl Into<String>) -> Self {
        Self { path: path.into(), text: text.into() }
    }

    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// A diagnostic at `span` (byte offsets into the text), or about the whole file when
    /// `span` is `None`.
    pub fn diagnostic(
        &self,
        span: Option<Range<usize>>,
        key: Option<String>,
        message: impl Into<String>,
    ) -> Diagnostic {
        let (line, column, snippet) = match span {
            Some(span) => {
                let (line, column) = self.line_column(span.start);
                (Some(line), Some(column), Some(self.snippet(&span)))
            }
            None => (None, None, None),
        };
        Diagnostic {
            origin: Origin::File { path: self.path.clone(), line, column, snippet },
            key,
            message: message.into(),
        }
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_column(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let before = &self.text[..floor_char_boundary(&self.text, offset)];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        (line, column)
    }

    /// The source line holding `span.start`, with carets under the span.
    fn snippet(&self, span: &Range<usize>) -> String {
        let (line, column) = self.line_column(span.start);
        let content = self.text.split('\n').nth(line - 1).unwrap_or("");
        let content = content.trim_end_matches('\r');
        let start = floor_char_boundary(&self.text, span.start.min(self.text.len()));
        let end = floor_char_boundary(&self.text, span.end.min(self.text.len())).max(start);
        let width = self.text[start..end].split('\n').next().map_or(0, |s| s.chars().count()).max(1);
        let gutter = line.to_string().len();
        let pad = " ".repeat(gutter);
        format!("{pad} |\n{line} | {content}\n{pad} | {}{}", " ".repeat(column - 1), "^".repeat(width))
    }

    /// The dotted key path of the innermost key or value at byte `offset`, e.g.
    /// `node.sim.respawn.max_retries` (array-of-table entries are named by their `name`
    /// key when they have one, else by their 0-based index). `None` when the file does
    /// not parse as TOML.
    pub fn key_path_at(&self, offset: usize) -> Option<String> {
        let root = toml::de::DeTable::parse(&self.text).ok()?;
        let mut path = Vec::new();
        walk_table(root.get_ref(), offset, &mut path);
        if path.is_empty() { None } else { Some(path.join(".")) }
    }
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

type DeItem<'a> = (&'a toml::Spanned<std::borrow::Cow<'a, str>>, &'a toml::Spanned<toml::de::DeValue<'a>>);

/// Descends into the entry of `table` that holds `offset`.
fn walk_table(table: &toml::de::DeTable<'_>, offset: usize, path: &mut Vec<String>) {
    let contains = |r: &Range<usize>| r.start <= offset && offset < r.end.max(r.start + 1);
    // An entry whose key or value span holds the offset wins; otherwise the table-like
    // entry (a `[header]` or `[[header]]`) that starts last before the offset, since
    // its body follows its header in the text.
    let direct = table.iter().find(|(k, v)| contains(&k.span()) || contains(&v.span()));
    let chosen: Option<DeItem<'_>> = direct.or_else(|| {
        table
            .iter()
            .filter(|(_, v)| v.get_ref().is_table() || v.get_ref().is_array())
            .filter(|(k, v)| k.span().start.min(v.span().start) <= offset)
            .max_by_key(|(k, v)| k.span().start.min(v.span().start))
    });
    let Some((key, value)) = chosen else {
        return;
    };
    path.push(key.get_ref().to_string());
    walk_value(value, offset, path);
}

fn walk_value(value: &toml::Spanned<toml::de::DeValue<'_>>, offset: usize, path: &mut Vec<String>) {
    match value.get_ref() {
        toml::de::DeValue::Table(t) => walk_table(t, offset, path),
        toml::de::DeValue::Array(items) => {
            // Inline arrays: the element whose span holds the offset. Arrays of tables:
            // the element whose header starts last before the offset.
            let holding = items.iter().enumerate().find(|(_, e)| e.span().start <= offset && offset < e.span().end);
            let chosen = holding.or_else(|| {
                items
                    .iter()
                    .enumerate()
                    .filter(|(_, e)| e.get_ref().is_table() && e.span().start <= offset)
                    .max_by_key(|(_, e)| e.span().start)
            });
            let Some((i, element)) = chosen else {
                return;
            };
            let name = element
                .get_ref()
                .as_table()
                .and_then(|t| t.get("name"))
                .and_then(|n| n.get_ref().as_str())
                .filter(|n| !n.is_empty() && !n.contains(['.', ' ']));
            if let Some(last) = path.last_mut() {
                match name {
                    Some(n) => {
                        path.push(n.to_owned());
                    }
                    None => *last = format!("{last}[{i}]"),
                }
            }
            if let toml::de::DeValue::Table(t) = element.get_ref() {
                walk_table(t, offset, path);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_and_snippet() {
        let src = SourceFile::new("g.toml", "[graph]\nname = \"é\"\nx = 1\n");
        assert_eq!(src.line_column(0), (1, 1));
        assert_eq!(src.line_column(8), (2, 1));
        let x = src.text().find("x =").unwrap();
        assert_eq!(src.line_column(x), (3, 1));
        let d = src.diagnostic(Some(x..x + 1), Some("graph.x".into()), "bad");
        let text = d.to_string();
        assert!(text.starts_with("g.toml:3:1: key `graph.x`: bad"), "{text}");
        assert!(text.contains("3 | x = 1"), "{text}");
    }

    #[test]
    fn key_paths_name_array_entries() {
        let text = "[graph]\nname = \"g\"\n[[node]]\nname = \"a\"\n[node.respawn]\nmax_retries = 3\n[[node]]\nexecutable = \"x\"\nargs = [\"a\", \"b\"]\n";
        let src = SourceFile::new("g.toml", text);
        let at = |needle: &str| src.key_path_at(text.find(needle).unwrap());
        assert_eq!(at("name = \"g\"").as_deref(), Some("graph.name"));
        assert_eq!(at("max_retries").as_deref(), Some("node.a.respawn.max_retries"));
        assert_eq!(at("executable").as_deref(), Some("node[1].executable"));
        assert_eq!(at("\"b\"").as_deref(), Some("node[1].args[1]"));
    }
}
