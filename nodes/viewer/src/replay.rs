//! `seg-viewer replay FILE|DIR`: a recording converted into rerun without running the
//! stack, the same picture as [`crate::node`] watching the live graph. `seg-bag play
//! FILE --rerun ...` runs this command (seg-bag itself does not link rerun).

use crate::{SceneLogger, SinkArgs, ViewerOptions, open_stream};
use anyhow::Context;
use seg_bag::{Bag, BagError, writer::MALFORMED_PREFIX};
use seg_node::Shutdown;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What [`to_rerun`] logged.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ReplayReport {
    /// Messages read from the recording (the `/_malformed/...` channels excluded).
    pub messages: u64,
    /// Messages logged to rerun.
    pub logged: u64,
    /// Messages that did not decode as their topic's type (dropped).
    pub malformed: u64,
    /// Messages on topics the viewer does not show.
    pub ignored: u64,
    /// Whether shutdown ended it.
    pub interrupted: bool,
}

/// Converts `bag` into rerun through `logger` (which has its sink and static lot
/// already): every topic but `/_malformed/...`, file by file in log-time order, as fast
/// as possible. A message that does not decode is counted, warned about (the first
/// ten) and skipped; an unreadable file part is an error naming the file.
pub fn to_rerun(bag: &Bag, logger: &mut SceneLogger, shutdown: &Shutdown) -> Result<ReplayReport, BagError> {
    let mut report = ReplayReport::default();
    let mut warned = 0u32;
    for m in bag.messages() {
        let m = m?;
        if m.topic().starts_with(MALFORMED_PREFIX) {
            continue;
        }
        if shutdown.is_triggered() {
            report.interrupted = true;
            break;
        }
        report.messages += 1;
        if let Err(e) = logger.handle(m.topic(), &m.data)
            && warned < 10
        {
            tracing::warn!("{}: {e}", m.file.display());
            warned += 1;
        }
    }
    let stats = logger.stats();
    report.logged = stats.total_logged();
    report.malformed = stats.malformed.values().sum();
    report.ignored = stats.ignored.values().sum();
    Ok(report)
}

/// `seg-viewer replay` command-line args.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording: an MCAP file, or a run folder of them.
    #[arg(value_name = "FILE|DIR")]
    pub path: PathBuf,
    /// Draw every lidar ray, not only the hits.
    #[arg(long)]
    pub rays: bool,
    #[command(flatten)]
    pub sink: SinkArgs,
    /// Log filter (e.g. `info`, `seg_viewer=debug`); default `info`, or `RUST_LOG`.
    #[arg(long)]
    pub log_level: Option<String>,
}

/// Entry of `seg-viewer replay`.
pub fn main(a: &ReplayArgs) -> anyhow::Result<()> {
    seg_node::init_tracing(a.log_level.as_deref());
    let sink = a.sink.require("seg-viewer replay")?;
    let bag = Bag::open(&a.path)?;
    let name = a.path.file_name().map_or_else(|| a.path.display().to_string(), |n| n.to_string_lossy().into_owned());
    let rec = open_stream(&sink, &name)?;
    let mut logger = SceneLogger::new(rec, ViewerOptions { rays: a.rays, ..ViewerOptions::default() })?;
    logger.log_static()?;
    let started = Instant::now();
    let report = to_rerun(&bag, &mut logger, &Shutdown::on_signals())?;
    logger.flush(Duration::from_secs(30)).context("flushing the rerun recording")?;
    tracing::info!(
        "logged {} of {} messages to rerun in {:.2} s ({} malformed dropped, {} not shown{}); {}",
        report.logged,
        report.messages,
        started.elapsed().as_secs_f64(),
        report.malformed,
        report.ignored,
        if report.interrupted { ", interrupted" } else { "" },
        logger.stats().summary()
    );
    // Dropping the stream finishes the sink (the .rrd file's footer).
    drop(logger);
    Ok(())
}
