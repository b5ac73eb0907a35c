//! Where the recording goes, and the viewer layout sent with it.

use crate::entities as ent;
use anyhow::Context;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, TextLogView, TimeSeriesView, Vertical,
};
use rerun::sink::{FileSink, FileSinkOptions};
use rerun::{RecordingStream, RecordingStreamBuilder};
use std::path::PathBuf;

/// Application id of every seg-parking recording (the viewer keys blueprints by it).
pub const APP_ID: &str = "seg_parking";

/// A rerun sink.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Sink {
    /// Start a viewer process (`rerun` on `PATH`, or `executable`) and stream to it.
    Spawn {
        /// The viewer executable (`None`: `rerun` from `PATH`).
        executable: Option<String>,
    },
    /// Stream to a running viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    Connect(String),
    /// Write an `.rrd` file, with the footer's index of every chunk (rerun's default:
    /// random access in the viewer). The SDK keeps that index in memory until the file is
    /// closed, ~4 kB per chunk: about 0.45 MiB per 1,000 ticks of the graph.
    Save(PathBuf),
    /// Write an `.rrd` file without the footer's chunk index, for long runs: memory stays
    /// flat. The file is a valid recording (`rerun FILE.rrd` opens it);
    /// `rerun rrd optimize` adds the index afterwards.
    SaveUnindexed(PathBuf),
}

/// The sink flags (flatten into a clap command): at most one of `--spawn`,
/// `--connect-rerun URL`, `--save FILE.rrd`, `--save-unindexed FILE.rrd` (`--connect` is
/// zenoh's, from seg-node's `CommonArgs`).
#[derive(Clone, Debug, Default, clap::Args)]
#[group(id = "sink", required = false, multiple = false)]
pub struct SinkArgs {
    /// Start a rerun viewer (`rerun` from PATH, or --rerun-exe) and stream to it.
    #[arg(long, group = "sink")]
    pub spawn: bool,
    /// Stream to a running rerun viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    #[arg(long, value_name = "URL", group = "sink")]
    pub connect_rerun: Option<String>,
    /// Write the recording to an .rrd file (open it with `rerun FILE.rrd`).
    #[arg(long, value_name = "FILE.rrd", group = "sink")]
    pub save: Option<PathBuf>,
    /// Write an .rrd file without its footer's chunk index: memory stays flat on long
    /// runs (--save keeps ~4 kB per chunk until the file closes); `rerun rrd optimize
    /// FILE.rrd` adds the index afterwards.
    #[arg(long, value_name = "FILE.rrd", group = "sink")]
    pub save_unindexed: Option<PathBuf>,
    /// The viewer executable for --spawn (default: `rerun` on PATH).
    #[arg(long, value_name = "PATH", requires = "spawn")]
    pub rerun_exe: Option<String>,
}

impl SinkArgs {
    /// The chosen sink, if one was given.
    pub fn sink(&self) -> Option<Sink> {
        if let Some(url) = &self.connect_rerun {
            Some(Sink::Connect(url.clone()))
        } else if let Some(p) = &self.save {
            Some(Sink::Save(p.clone()))
        } else if let Some(p) = &self.save_unindexed {
            Some(Sink::SaveUnindexed(p.clone()))
        } else if self.spawn {
            Some(Sink::Spawn { executable: self.rerun_exe.clone() })
        } else {
            None
        }
    }

    /// The chosen sink, or an error naming the flags (`what`: the command).
    pub fn require(&self, what: &str) -> anyhow::Result<Sink> {
        self.sink().ok_or_else(|| {
            anyhow::anyhow!(
                "{what} needs a rerun sink: one of --spawn, --connect-rerun URL, --save FILE.rrd, --save-unindexed FILE.rrd"
            )
        })
    }
}

/// The layout: the lot top-down on the left (everything under `world/`), the EV's state,
/// its command and the reward terms as time series and the episode log on the right.
pub fn blueprint() -> Blueprint {
    Blueprint::new(
        Horizontal::new([
            Spatial2DView::new("Lot (north up)").with_origin("world").into(),
            Vertical::new([
                TimeSeriesView::new("EV state").with_origin("plots/ev").into(),
                TimeSeriesView::new("OV").with_origin("plots/ov").into(),
                TimeSeriesView::new("EV command (normalised)").with_origin("plots/cmd").into(),
                TimeSeriesView::new("Reward terms").with_origin("plots/reward").into(),
                TextLogView::new("Episodes").with_origin(ent::EPISODES_LOG).into(),
            ])
            .with_row_shares([3.0, 1.5, 2.0, 2.0, 1.5])
            .into(),
        ])
        .with_column_shares([3.0, 2.0]),
    )
    .with_auto_views(false)
}

/// Opens a recording stream on `sink` under application id [`APP_ID`] and sends the
/// [`blueprint`] (as the default, and active, layout).
pub fn open_stream(sink: &Sink, recording_name: &str) -> anyhow::Result<RecordingStream> {
    let builder = RecordingStreamBuilder::new(APP_ID).recording_name(recording_name);
    let rec = match sink {
        Sink::Spawn { executable } => {
            let opts = rerun::SpawnOptions { executable_path: executable.clone(), ..Default::default() };
            builder.spawn_opts(&opts).with_context(|| {
                format!(
                    "spawning the rerun viewer `{}` (install it: pip install rerun-sdk==0.36.3)",
                    executable.as_deref().unwrap_or("rerun")
                )
            })?
        }
        Sink::Connect(url) => builder
            .connect_grpc_opts(url.clone())
            .with_context(|| format!("connecting to the rerun viewer at {url}"))?,
        Sink::Save(path) | Sink::SaveUnindexed(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            // What `builder.save` does, with the footer chosen (rerun-io/rerun#12623).
            let created = || format!("creating {}", path.display());
            let write_footer = matches!(sink, Sink::Save(_));
            let file = FileSink::with_options(path, FileSinkOptions { write_footer }).with_context(created)?;
            let rec = builder.buffered().with_context(created)?;
            rec.set_sink(Box::new(file));
            rec
        }
    };
    blueprint()
        .send(&rec, BlueprintActivation { make_active: true, make_default: true })
        .context("sending the viewer blueprint")?;
    Ok(rec)
}
