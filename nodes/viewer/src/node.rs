//! The viewer node (`seg-viewer node`): subscribes to the namespace's shown topics
//! ([`crate::SHOWN_TOPICS`]) and logs every message to rerun with [`SceneLogger`]
//! (issue 7). It publishes nothing and is never a required participant of the lock-step
//! protocol: it only listens, so it cannot hold the graph back (zenoh's callback queues
//! the samples; logging happens on the node's own thread, in bursts).

use crate::{LogStats, SceneLogger, Sink, SinkArgs, ViewerOptions, open_stream};
use seg_node::{Node, NodeError, RawEvent};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::{Duration, Instant};

/// A burst of at most this many samples is sent to rerun at once (see [`run`]).
const SMALL_BURST: usize = 24;

/// The viewer node's params (`--params FILE`, `--set key=value`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewerNodeParams {
    /// Liveliness role.
    pub role: String,
    /// Draw every lidar ray, not only the hits.
    pub rays: bool,
    /// The recording's name in the viewer.
    pub recording_name: String,
    /// Log progress every this many seconds (0 = never).
    pub progress_interval_s: f64,
    /// After the first sample of a burst, wait this long (ms) and then log everything
    /// queued (0: log each sample as it comes). Bounds the picture's delay; fewer wake-ups
    /// leave the CPU to the lock-step loop.
    pub coalesce_ms: f64,
    /// The sink when no sink flag is given (so that a graph file can `--set` it):
    /// `"spawn"`, `"save:FILE.rrd"`, `"save-unindexed:FILE.rrd"` (no footer index: flat
    /// memory on long runs) or `"connect:URL"`; `""`: a flag is required.
    pub sink: String,
    /// Write the closing counters (logged, malformed, not shown and lost messages per
    /// topic) here as JSON at shutdown; `""`: no file.
    pub summary_path: String,
}

impl ViewerNodeParams {
    /// The sink of the `sink` param.
    pub fn sink(&self) -> anyhow::Result<Option<Sink>> {
        let s = self.sink.trim();
        Ok(if s.is_empty() {
            None
        } else if s == "spawn" {
            Some(Sink::Spawn { executable: None })
        } else if let Some(p) = s.strip_prefix("save-unindexed:") {
            Some(Sink::SaveUnindexed(p.into()))
        } else if let Some(p) = s.strip_prefix("save:") {
            Some(Sink::Save(p.into()))
        } else if let Some(u) = s.strip_prefix("connect:") {
            Some(Sink::Connect(u.to_owned()))
        } else {
            anyhow::bail!(
                "param `sink`: expected \"spawn\", \"save:FILE.rrd\", \"save-unindexed:FILE.rrd\" or \"connect:URL\", got {s:?}"
            )
        })
    }
}

impl Default for ViewerNodeParams {
    fn default() -> Self {
        Self {
            role: "viewer".to_owned(),
            rays: false,
            recording_name: "seg-parking live".to_owned(),
            progress_interval_s: 10.0,
            coalesce_ms: 10.0,
            sink: String::new(),
            summary_path: String::new(),
        }
    }
}

/// `seg-viewer node` command-line args.
#[derive(Debug, clap::Args)]
pub struct NodeArgs {
    #[command(flatten)]
    pub sink: SinkArgs,
    #[command(flatten)]
    pub common: seg_node::CommonArgs,
}

/// Runs the viewer until shutdown: every sample of `{ns}/**` into `logger`. Returns the
/// number of messages logged. Malformed payloads are counted and dropped (a warning at
/// most once a second).
pub fn run(params: &ViewerNodeParams, mut node: Node, logger: &mut SceneLogger) -> Result<u64, NodeError> {
    // The shown topics only: every sample delivered costs its publisher (in the loop)
    // too, and the clock and the OV's command add nothing to the picture.
    let keys: Vec<String> = crate::SHOWN_TOPICS.iter().map(|t| format!("{}/{t}", node.namespace())).collect();
    let sub = node.raw_subscriber_many(&keys)?;
    let prefix = format!("{}/", node.namespace());
    // With `--announce-after ROLE,...` (seg-node), this waits until the viewer hears
    // every publisher: a sim that lists `viewer` among its participants then starts only
    // when the picture can be complete from the first tick.
    node.announce()?;
    let mut last_warn: Option<Instant> = None;
    let mut last_progress = Instant::now();
    let progress = Duration::from_secs_f64(params.progress_interval_s.max(0.0));
    let coalesce = Duration::from_secs_f64(params.coalesce_ms.max(0.0) / 1e3);
    let mut handle = |logger: &mut SceneLogger, s: seg_node::RawSample| {
        let topic = s.key.strip_prefix(&prefix).unwrap_or(&s.key);
        if let Err(e) = logger.handle(topic, &s.payload)
            && last_warn.is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
        {
            tracing::warn!("dropped: {e}");
            last_warn = Some(Instant::now());
        }
    };
    // One wait per event: a sample, the buffered rows' age limit, the next progress
    // line, or the shutdown; no polling interval.
    loop {
        let progress_at = (!progress.is_zero()).then(|| last_progress + progress);
        let wake = [logger.rows_due_at(), progress_at].into_iter().flatten().min();
        match sub.recv_until(wake)? {
            RawEvent::Stop => break,
            // The graph paused or stopped with rows buffered: show them.
            RawEvent::Timer => logger.send_buffered(),
            RawEvent::Sample(sample) => {
                handle(logger, sample);
                // Woken by one sample, let the rest of the tick (or of many ticks, when
                // the graph runs faster than real time) arrive, then log the lot: one
                // wake-up per `coalesce_ms` instead of one per sample, which on a small
                // machine costs the lock-step loop more than the logging itself.
                if !coalesce.is_zero() {
                    std::thread::sleep(coalesce);
                }
                let mut burst = 1;
                while let Some(s) = sub.try_recv() {
                    handle(logger, s);
                    burst += 1;
                }
                // About real time (a tick or two per burst): show it now. Faster: `handle`
                // sends the rows once they are due (`rows::MAX_DELAY`, `rows::MAX_ROWS`),
                // so that rerun gets fewer, bigger chunks (each chunk costs its encoder,
                // whatever its size); the timer sends what is left when the graph stops.
                if burst <= SMALL_BURST {
                    logger.send_buffered();
                }
            }
        }
        if !progress.is_zero() && last_progress.elapsed() >= progress {
            tracing::info!("{}", logger.stats().summary());
            last_progress = Instant::now();
        }
        if node.shutdown().is_triggered() {
            break;
        }
    }
    // Samples still on their way (a link behind the others, the viewer at a low
    // priority): take them until the namespace has been quiet for a moment.
    let quiet_until = Instant::now() + SHUTDOWN_DRAIN_MAX;
    while Instant::now() < quiet_until {
        match sub.recv_timeout(SHUTDOWN_QUIET)? {
            Some(s) => handle(logger, s),
            None => break,
        }
    }
    if let Err(e) = logger.flush(Duration::from_secs(10)) {
        tracing::warn!("rerun: flushing the recording: {e}");
    }
    let stats = logger.stats();
    if stats.total_lost() > 0 {
        tracing::warn!(
            "{} messages of per-tick topics never came (or never found their ego state)",
            stats.total_lost()
        );
    }
    tracing::info!("{}", stats.summary());
    if !params.summary_path.is_empty() {
        write_summary(Path::new(&params.summary_path), stats)?;
    }
    node.close();
    Ok(logger.stats().total_logged())
}

/// At shutdown, samples are still taken until none has come for this long ...
const SHUTDOWN_QUIET: Duration = Duration::from_millis(200);
/// ... for at most this long.
const SHUTDOWN_DRAIN_MAX: Duration = Duration::from_secs(3);

/// The closing counters as JSON (`summary_path`).
fn write_summary(path: &Path, stats: &LogStats) -> Result<(), NodeError> {
    let json = serde_json::json!({
        "logged": stats.logged,
        "malformed": stats.malformed,
        "not_shown": stats.ignored,
        "lost": stats.lost,
        "total_logged": stats.total_logged(),
        "total_lost": stats.total_lost(),
    });
    let text = serde_json::to_string_pretty(&json).unwrap_or_default();
    std::fs::write(path, text + "\n").map_err(|source| NodeError::Write { path: path.to_path_buf(), source })
}

/// Entry of `seg-viewer node`: tracing, params, rerun stream, session, [`run`].
pub fn main(args: &NodeArgs) -> anyhow::Result<()> {
    let params: ViewerNodeParams = args.common.init()?;
    let sink = match (args.sink.sink(), params.sink()?) {
        (Some(s), _) | (None, Some(s)) => s,
        (None, None) => args.sink.require("seg-viewer node (or param `sink`)")?,
    };
    // The session first: `Node::open` applies `--nice` before any thread starts, and the
    // rerun SDK's threads (started by `open_stream`) inherit it.
    let node = Node::open(&params.role, &args.common, seg_node::Shutdown::on_signals())?;
    let rec = open_stream(&sink, &params.recording_name)?;
    let mut logger = SceneLogger::new(rec, ViewerOptions { rays: params.rays, ..ViewerOptions::default() })?;
    logger.log_static()?;
    run(&params, node, &mut logger)?;
    // Dropping the stream finishes the sink (the .rrd file's footer).
    drop(logger);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A summary that cannot be written is an I/O error naming the file, not a string.
    #[test]
    fn an_unwritable_summary_names_its_path() {
        let path = Path::new("/nonexistent-dir/viewer-summary.json");
        match write_summary(path, &LogStats::default()) {
            Err(NodeError::Write { path: p, source }) => {
                assert_eq!(p, path);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("expected NodeError::Write, got {other:?}"),
        }
        let dir = tempfile::tempdir().unwrap();
        let ok = dir.path().join("s.json");
        write_summary(&ok, &LogStats::default()).unwrap();
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&ok).unwrap()).unwrap();
        assert_eq!(v["total_lost"], 0);
    }
}
