//! Node output: every line a node writes goes to the terminal prefixed with `[name]`
//! (a stable colour per node on a stream that is a tty) and, unprefixed, to the node's
//! log file.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};

/// ANSI colours for node prefixes, picked by node index (file order), so a graph's
/// nodes keep their colours from run to run.
const PALETTE: [&str; 6] = ["36", "33", "35", "32", "34", "31"];

/// A node's `[name]` tag on the console, padded, with its colour.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Prefix {
    tag: String,
    pad: String,
    colour: &'static str,
}

impl Prefix {
    /// The prefix without colour, e.g. `"[sim]   "`.
    pub fn plain(&self) -> String {
        format!("{}{}", self.tag, self.pad)
    }

    /// The prefix with its ANSI colour around the tag.
    pub fn coloured(&self) -> String {
        format!("\x1b[{}m{}\x1b[0m{}", self.colour, self.tag, self.pad)
    }
}

/// Where node lines go on the terminal side.
pub struct Console {
    out: Mutex<Box<dyn Write + Send>>,
    err: Mutex<Box<dyn Write + Send>>,
    colour_out: bool,
    colour_err: bool,
}

impl std::fmt::Debug for Console {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Console")
            .field("colour_out", &self.colour_out)
            .field("colour_err", &self.colour_err)
            .finish_non_exhaustive()
    }
}

impl Console {
    /// Node stdout lines go to `out`, stderr lines to `err`; prefixes coloured on the
    /// streams whose flag is set.
    pub fn new(out: Box<dyn Write + Send>, err: Box<dyn Write + Send>, colour_out: bool, colour_err: bool) -> Self {
        Self { out: Mutex::new(out), err: Mutex::new(err), colour_out, colour_err }
    }

    /// The process's stdout and stderr; colours on each stream that is a terminal
    /// (while `NO_COLOR` is unset): a log file or a pipe gets plain text.
    pub fn terminal() -> Self {
        Self::new(
            Box::new(io::stdout()),
            Box::new(io::stderr()),
            seg_common::logging::ansi_for(&io::stdout()),
            seg_common::logging::ansi_for(&io::stderr()),
        )
    }

    /// The `[name]` prefix of a node, padded to `width`, with its stable colour.
    pub fn prefix(&self, name: &str, index: usize, width: usize) -> Prefix {
        let tag = format!("[{name}]");
        let pad = " ".repeat(width.saturating_sub(tag.len()));
        Prefix { tag, pad, colour: PALETTE[index % PALETTE.len()] }
    }

    fn write_line(&self, stream: Stream, prefix: &Prefix, line: &str) {
        let (sink, colour) = match stream {
            Stream::Stdout => (&self.out, self.colour_out),
            Stream::Stderr => (&self.err, self.colour_err),
        };
        let prefix = if colour { prefix.coloured() } else { prefix.plain() };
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
    prefix: Prefix,
    file: Mutex<Option<File>>,
}

impl NodeLog {
    /// Creates (truncates) the log file at `path`.
    pub fn create(path: &Path, prefix: Prefix) -> io::Result<Self> {
        let file = File::create(path)?;
        Ok(Self { path: path.to_path_buf(), prefix, file: Mutex::new(Some(file)) })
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
            tracing::error!("cannot write {}: {e}; its lines go to the terminal only", self.path.display());
            *guard = None;
        }
    }

    /// Writes a launcher note (`--- seg-launch: ...`) to the log file.
    pub fn note(&self, note: &str) {
        self.write(&format!("--- seg-launch: {note}"));
    }
}

/// Copies `reader` line by line to the console (prefixed) and the log file until EOF.
/// Bytes that are not UTF-8 are replaced, a trailing `\r` is dropped. The supervisor runs
/// one per node stream as a task of its runtime.
pub async fn pump(reader: impl AsyncRead + Unpin, stream: Stream, log: &NodeLog, console: &Console) {
    let mut reader = BufReader::new(reader);
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match reader.read_until(b'\n', &mut buf).await {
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
        self.0.lock().unwrap_or_else(PoisonError::into_inner).extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs [`pump`] over `bytes` to the end, on a runtime of its own.
    fn pump_all(bytes: &[u8], stream: Stream, log: &NodeLog, console: &Console) {
        let rt = tokio::runtime::Builder::new_current_thread().build().unwrap();
        rt.block_on(pump(bytes, stream, log, console));
    }

    #[test]
    fn lines_are_prefixed_and_logged() {
        let dir = tempfile::tempdir().unwrap();
        let out = SharedBuffer::default();
        let console = Console::new(Box::new(out.clone()), Box::new(io::sink()), false, false);
        let prefix = console.prefix("sim", 0, 8);
        assert_eq!(prefix.plain(), "[sim]   ");
        let log = NodeLog::create(&dir.path().join("sim.log"), prefix).unwrap();
        pump_all(&b"one\r\ntwo\n\xffthree"[..], Stream::Stdout, &log, &console);
        assert_eq!(out.contents(), "[sim]    one\n[sim]    two\n[sim]    \u{fffd}three\n");
        let logged = std::fs::read_to_string(dir.path().join("sim.log")).unwrap();
        assert_eq!(logged, "one\ntwo\n\u{fffd}three\n");
    }

    #[test]
    fn colours_are_stable_per_index() {
        let console = Console::new(Box::new(io::sink()), Box::new(io::sink()), true, true);
        assert_eq!(console.prefix("a", 1, 0), console.prefix("a", 1, 0));
        assert!(console.prefix("a", 1, 0).coloured().starts_with("\x1b[33m[a]"));
    }

    /// A terminal on stdout and a file on stderr: the stderr lines stay plain.
    #[test]
    fn only_the_streams_that_are_terminals_get_colours() {
        let dir = tempfile::tempdir().unwrap();
        let (out, err) = (SharedBuffer::default(), SharedBuffer::default());
        let console = Console::new(Box::new(out.clone()), Box::new(err.clone()), true, false);
        let log = NodeLog::create(&dir.path().join("a.log"), console.prefix("a", 1, 0)).unwrap();
        pump_all(&b"to stdout\n"[..], Stream::Stdout, &log, &console);
        pump_all(&b"to stderr\n"[..], Stream::Stderr, &log, &console);
        assert_eq!(out.contents(), "\x1b[33m[a]\x1b[0m to stdout\n");
        assert_eq!(err.contents(), "[a] to stderr\n");
        let logged = std::fs::read_to_string(dir.path().join("a.log")).unwrap();
        assert!(!logged.contains('\x1b'), "{logged:?}");
    }
}
