//! Node output: every line a node writes goes to the terminal prefixed with `[name]`
//! (a stable colour per node when the terminal is a tty) and, unprefixed, to the node's
//! log file.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

/// ANSI colours for node prefixes, picked by node index (file order), so a graph's
/// nodes keep their colours from run to run.
const PALETTE: [&str; 6] = ["36", "33", "35", "32", "34", "31"];

/// Where node lines go on the terminal side.
pub struct Console {
    out: Mutex<Box<dyn Write + Send>>,
    err: Mutex<Box<dyn Write + Send>>,
    color: bool,
}

impl std::fmt::Debug for Console {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Console")
            .field("color", &self.color)
            .finish_non_exhaustive()
    }
}

impl Console {
    /// Node stdout lines go to `out`, stderr lines to `err`.
    pub fn new(out: Box<dyn Write + Send>, err: Box<dyn Write + Send>, color: bool) -> Self {
        Self {
            out: Mutex::new(out),
            err: Mutex::new(err),
            color,
        }
    }

    /// The process's stdout and stderr; colours when stdout is a terminal and
    /// `NO_COLOR` is unset.
    pub fn terminal() -> Self {
        use std::io::IsTerminal;
        let color = io::stdout().is_terminal() && std::env::var_os("NO_COLOR").is_none();
        Self::new(Box::new(io::stdout()), Box::new(io::stderr()), color)
    }

    /// The `[name]` prefix of a node, padded to `width` and coloured if enabled.
    pub fn prefix(&self, name: &str, index: usize, width: usize) -> String {
        let tag = format!("[{name}]");
        let pad = " ".repeat(width.saturating_sub(tag.len()));
        if self.color {
            let c = PALETTE[index % PALETTE.len()];
            format!("\x1b[{c}m{tag}\x1b[0m{pad}")
        } else {
            format!("{tag}{pad}")
        }
    }

    fn write_line(&self, stream: Stream, prefix: &str, line: &str) {
        let sink = match stream {
            Stream::Stdout => &self.out,
            Stream::Stderr => &self.err,
        };
        let mut w = sink.lock().unwrap_or_else(PoisonError::into_inner);
        // A closed terminal must not stop the node: errors here are dropped on purpose,
        // the log file still gets the line.
        let _ = writeln!(w, "{prefix} {line}");
        let _ = w.flush();
    }
}

/// Which of a node's streams a line came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// The node's stdout.
    Stdout,
    /// The node's stderr.
    Stderr,
}

/// A node's log file plus its terminal prefix; shared by the node's stream readers and
/// the supervisor (which adds `--- seg-launch: ...` lines).
#[derive(Debug)]
pub struct NodeLog {
    path: PathBuf,
    prefix: String,
    file: Mutex<Option<File>>,
}

impl NodeLog {
    /// Creates (truncates) the log file at `path`.
    pub fn create(path: &Path, prefix: String) -> io::Result<Self> {
        let file = File::create(path)?;
        Ok(Self {
            path: path.to_path_buf(),
            prefix,
            file: Mutex::new(Some(file)),
        })
    }

    /// The log file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one line to the log file. A failed write disables the file (reported
    /// once through tracing) rather than disturbing the run.
    pub fn write(&self, line: &str) {
        let mut guard = self.file.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(Err(e)) = guard.as_mut().map(|f| writeln!(f, "{line}")) {
            tracing::error!(
                "cannot write {}: {e}; its lines go to the terminal only",
                self.path.display()
            );
            *guard = None;
        }
    }

    /// Writes a launcher note (`--- seg-launch: ...`) to the log file.
    pub fn note(&self, note: &str) {
        self.write(&format!("--- seg-launch: {note}"));
    }
}

/// Copies `reader` line by line to the console (prefixed) and the log file until EOF.
/// Bytes that are not UTF-8 are replaced, a trailing `\r` is dropped.
pub fn pump(reader: impl Read, stream: Stream, log: &NodeLog, console: &Console) {
    let mut reader = BufReader::new(reader);
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match reader.read_until(b'\n', &mut buf) {
            Ok(0) => break,
            Ok(_) => {
                while buf.last().is_some_and(|b| *b == b'\n' || *b == b'\r') {
                    buf.pop();
                }
                let line = String::from_utf8_lossy(&buf);
                console.write_line(stream, &log.prefix, &line);
                log.write(&line);
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => {
                log.note(&format!("reading the node's {stream:?} failed: {e}"));
                break;
            }
        }
    }
}

/// A `Write` into a shared buffer, for tests and in-process callers that want the
/// console output.
#[derive(Debug, Clone, Default)]
pub struct SharedBuffer(pub Arc<Mutex<Vec<u8>>>);

impl SharedBuffer {
    /// Everything written so far, as text.
    pub fn contents(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap_or_else(PoisonError::into_inner)).into_owned()
    }
}

impl Write for SharedBuffer {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_prefixed_and_logged() {
        let dir = tempfile::tempdir().unwrap();
        let out = SharedBuffer::default();
        let console = Console::new(Box::new(out.clone()), Box::new(io::sink()), false);
        let prefix = console.prefix("sim", 0, 8);
        assert_eq!(prefix, "[sim]   ");
        let log = NodeLog::create(&dir.path().join("sim.log"), prefix).unwrap();
        pump(
            &b"one\r\ntwo\n\xffthree"[..],
            Stream::Stdout,
            &log,
            &console,
        );
        assert_eq!(
            out.contents(),
            "[sim]    one\n[sim]    two\n[sim]    \u{fffd}three\n"
        );
        let logged = std::fs::read_to_string(dir.path().join("sim.log")).unwrap();
        assert_eq!(logged, "one\ntwo\n\u{fffd}three\n");
    }

    #[test]
    fn colours_are_stable_per_index() {
        let console = Console::new(Box::new(io::sink()), Box::new(io::sink()), true);
        assert_eq!(console.prefix("a", 1, 0), console.prefix("a", 1, 0));
        assert!(console.prefix("a", 1, 0).starts_with("\x1b[33m[a]"));
    }
}
