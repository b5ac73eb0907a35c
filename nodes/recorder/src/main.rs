//! `seg-bag`: record, inspect, recover and replay SEG-Parking MCAP recordings.
//!
//! ```text
//! seg-bag record --out FILE.mcap [--graph FILE] [node args: --namespace, --zenoh-config, --params, ...]
//! seg-bag info FILE|DIR [--json]
//! seg-bag recover IN OUT [--force] [--json]
//! seg-bag play FILE|DIR [--rate X] [--topics T...] [--loop] [node args]
//! seg-bag play FILE|DIR --rerun (--spawn | --connect-rerun URL | --save FILE.rrd | --save-unindexed FILE.rrd) [--rays]
//! ```
//!
//! `play --rerun` runs `seg-viewer replay` (the `seg-viewer` binary beside this one, or
//! on `PATH`, or `$SEG_VIEWER`), so that seg-bag does not link the rerun SDK.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use seg_bag::{Bag, BagInfo, recover};
use seg_node::{CommonArgs, Node, Shutdown, init_tracing, load_params};
use seg_recorder::play::{PlayOptions, play};
use seg_recorder::record::{ROLE, RecordConfig, RecorderParams, run};

#[derive(Parser, Debug)]
#[command(name = "seg-bag", version, about = "Record, inspect, recover and replay SEG-Parking MCAP recordings")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The recorder node: every topic of the namespace into one MCAP file, finalised on
    /// SIGINT/SIGTERM.
    Record(RecordArgs),
    /// Topics, types, counts, sim-time span, episodes and their outcomes.
    Info(InfoArgs),
    /// Rewrite the readable part of a truncated or unfinalised file as a valid MCAP.
    Recover(RecoverArgs),
    /// Republish a recording into zenoh in sim-time order.
    Play(PlayArgs),
}

#[derive(Args, Debug)]
struct RecordArgs {
    /// The MCAP file to write (its folder is created if needed).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Graph file to store in the metadata (default: `graph.toml` beside `--out`, when
    /// there is one: the launcher writes it into the run directory).
    #[arg(long, value_name = "FILE")]
    graph: Option<PathBuf>,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Args, Debug)]
struct InfoArgs {
    /// An MCAP file, or a folder of them.
    path: PathBuf,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct RecoverArgs {
    /// The damaged file.
    input: PathBuf,
    /// The file to write.
    output: PathBuf,
    /// Overwrite OUTPUT if it exists.
    #[arg(long)]
    force: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct PlayArgs {
    /// An MCAP file, or a folder of them.
    path: PathBuf,
    /// Speed factor on sim time (0 = as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Only these topics (e.g. `/ego/state /ego/scan`); default: all but `/_malformed/...`.
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    topics: Vec<String>,
    /// Start over at the end, until Ctrl-C.
    #[arg(long = "loop")]
    repeat: bool,
    /// Convert into rerun instead of publishing into zenoh, as fast as possible, with a
    /// sink: --spawn, --connect-rerun URL, --save FILE.rrd or --save-unindexed FILE.rrd.
    /// Runs `seg-viewer replay`.
    #[arg(long, conflicts_with_all = ["rate", "topics", "repeat"])]
    rerun: bool,
    /// With --rerun: start a rerun viewer (`rerun` from PATH, or --rerun-exe).
    #[arg(long, requires = "rerun", group = "sink")]
    spawn: bool,
    /// With --rerun: stream to a running viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    #[arg(long, value_name = "URL", requires = "rerun", group = "sink")]
    connect_rerun: Option<String>,
    /// With --rerun: write an .rrd file (open it with `rerun FILE.rrd`).
    #[arg(long, value_name = "FILE.rrd", requires = "rerun", group = "sink")]
    save: Option<PathBuf>,
    /// With --rerun: write an .rrd file without its footer's chunk index (flat memory on
    /// long recordings; `rerun rrd optimize` adds the index afterwards).
    #[arg(long, value_name = "FILE.rrd", requires = "rerun", group = "sink")]
    save_unindexed: Option<PathBuf>,
    /// With --spawn: the viewer executable (default: `rerun` on PATH).
    #[arg(long, value_name = "PATH", requires = "spawn")]
    rerun_exe: Option<String>,
    /// With --rerun: draw every lidar ray, not only the hits.
    #[arg(long, requires = "rerun")]
    rays: bool,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    let cli = Cli::parse();
    let log_level = match &cli.command {
        Command::Record(a) => a.common.log_level.clone(),
        Command::Play(a) => a.common.log_level.clone(),
        Command::Info(_) | Command::Recover(_) => None,
    };
    init_tracing(log_level.as_deref());
    let result = match cli.command {
        Command::Record(a) => record(&a),
        Command::Info(a) => info(&a),
        Command::Recover(a) => recover_cmd(&a),
        Command::Play(a) => play_cmd(&a),
    };
    if let Err(e) = result {
        eprintln!("seg-bag: error: {e:#}");
        std::process::exit(1);
    }
}

fn text_record(path: &Path) -> Result<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(BTreeMap::from([("path".to_owned(), path.display().to_string()), ("toml".to_owned(), text)]))
}

fn record(a: &RecordArgs) -> Result<()> {
    let params: RecorderParams = load_params(a.common.params.as_deref(), &a.common.set)?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let started_ms = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis());
    let args: Vec<String> = std::env::args().collect();
    let mut recorder_meta = BTreeMap::from([
        ("tool".to_owned(), format!("seg-bag {}", env!("CARGO_PKG_VERSION"))),
        ("namespace".to_owned(), a.common.namespace().to_owned()),
        ("out".to_owned(), a.out.display().to_string()),
        ("args".to_owned(), serde_json::to_string(&args)?),
        ("started_unix_ms".to_owned(), started_ms.to_string()),
        ("params".to_owned(), serde_json::to_string(&params)?),
        (
            "zenoh_config".to_owned(),
            a.common.zenoh_config.as_ref().map_or_else(|| "embedded default".to_owned(), |p| p.display().to_string()),
        ),
    ]);
    if let Some(p) = &a.common.params {
        recorder_meta.insert("params_file".to_owned(), p.display().to_string());
    }
    let mut metadata = vec![("seg.recorder".to_owned(), recorder_meta)];
    let graph = a.graph.clone().or_else(|| {
        let beside = a.out.parent().unwrap_or_else(|| Path::new(".")).join("graph.toml");
        beside.is_file().then_some(beside)
    });
    if let Some(graph) = &graph {
        metadata.push(("seg.graph".to_owned(), text_record(graph)?));
    }
    if let Some(zenoh) = &a.common.zenoh_config {
        let mut m = text_record(zenoh)?;
        if let Some(text) = m.remove("toml") {
            m.insert("json5".to_owned(), text);
        }
        metadata.push(("seg.zenoh".to_owned(), m));
    }
    let config = RecordConfig { out: a.out.clone(), params, metadata };
    let node = Node::open(ROLE, &a.common, Shutdown::on_signals())?;
    let report = run(&config, node)?;
    if report.malformed() > 0 {
        tracing::warn!("{} payloads did not decode as their topic's type", report.malformed());
    }
    Ok(())
}

fn info(a: &InfoArgs) -> Result<()> {
    let bag = Bag::open(&a.path)?;
    let info = BagInfo::of(&bag)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        print!("{}", info.render_text());
    }
    Ok(())
}

fn recover_cmd(a: &RecoverArgs) -> Result<()> {
    if a.output.exists() {
        let same = std::fs::canonicalize(&a.input).ok() == std::fs::canonicalize(&a.output).ok();
        if same {
            bail!("OUT {} is the input file; write the recovered file elsewhere", a.output.display());
        }
        if !a.force {
            bail!("{} exists (use --force to overwrite it)", a.output.display());
        }
    }
    let report = recover(&a.input, &a.output)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("recovered {} -> {}", report.input.display(), report.output.display());
    println!(
        "  kept:  {} messages in {} complete chunks, {} metadata records, {} attachments",
        report.messages,
        report.chunks,
        report.metadata.len(),
        report.attachments
    );
    for (topic, n) in &report.per_topic {
        println!("         {topic:<28} {n:>9}");
    }
    if let Some((a, b)) = report.log_time_range {
        println!("  time:  {:.3} s .. {:.3} s (log time)", a as f64 * 1e-9, b as f64 * 1e-9);
    }
    println!("  read:  {} of {} bytes; {}", report.valid_len, report.input_len, report.end);
    if report.lost_bytes() > 0 {
        println!("  lost:  the last {} bytes (the incomplete record above: at most one chunk)", report.lost_bytes());
    } else {
        println!("  lost:  nothing");
    }
    for (offset, why) in &report.bad_chunks {
        println!("  lost:  the damaged chunk at byte {offset}: {why}");
    }
    if report.orphan_messages > 0 {
        println!("  lost:  {} messages of undefined channels", report.orphan_messages);
    }
    Ok(())
}

fn play_cmd(a: &PlayArgs) -> Result<()> {
    if !(a.rate >= 0.0 && a.rate.is_finite()) {
        bail!("--rate must be a finite number >= 0 (0 = as fast as possible), got {}", a.rate);
    }
    if a.rerun {
        return play_rerun(a);
    }
    let bag = Bag::open(&a.path)?;
    let options = PlayOptions {
        rate: a.rate,
        topics: a.topics.clone(),
        namespace: a.common.namespace().to_owned(),
        repeat: a.repeat,
    };
    let node = Node::open("player", &a.common, Shutdown::on_signals())?;
    // Node::open always opens a zenoh session (the in-memory bus is for tests).
    let session = node.session().context("seg-bag play publishes through zenoh")?;
    let report = play(&bag, session, &options, node.shutdown())?;
    tracing::info!(
        "published {} messages on {} keys in {:.2} s ({} passes{})",
        report.messages,
        report.per_key.len(),
        report.wall_s,
        report.passes,
        if report.interrupted { ", interrupted" } else { "" }
    );
    node.close();
    Ok(())
}

/// `play --rerun`: runs `seg-viewer replay` with the same file and sink flags.
fn play_rerun(a: &PlayArgs) -> Result<()> {
    if !(a.spawn || a.connect_rerun.is_some() || a.save.is_some() || a.save_unindexed.is_some()) {
        bail!(
            "seg-bag play --rerun needs a rerun sink: one of --spawn, --connect-rerun URL, --save FILE.rrd, --save-unindexed FILE.rrd"
        );
    }
    let viewer = viewer_exe();
    let mut cmd = std::process::Command::new(&viewer);
    cmd.arg("replay").arg(&a.path);
    if a.spawn {
        cmd.arg("--spawn");
    }
    if let Some(url) = &a.connect_rerun {
        cmd.args(["--connect-rerun", url]);
    }
    if let Some(p) = &a.save {
        cmd.arg("--save").arg(p);
    }
    if let Some(p) = &a.save_unindexed {
        cmd.arg("--save-unindexed").arg(p);
    }
    if let Some(exe) = &a.rerun_exe {
        cmd.args(["--rerun-exe", exe]);
    }
    if a.rays {
        cmd.arg("--rays");
    }
    if let Some(level) = &a.common.log_level {
        cmd.args(["--log-level", level]);
    }
    let status = cmd.status().map_err(|e| {
        anyhow::anyhow!(
            "seg-bag play --rerun runs `{} replay`, which could not start: {e} \
             (build it: cargo build -p seg-viewer; or set SEG_VIEWER to its path)",
            viewer.display()
        )
    })?;
    if !status.success() {
        bail!("`{} replay {}` failed ({status})", viewer.display(), a.path.display());
    }
    Ok(())
}

/// The `seg-viewer` executable: `$SEG_VIEWER`, else the one beside this executable,
/// else `seg-viewer` from `PATH`.
fn viewer_exe() -> PathBuf {
    if let Some(p) = std::env::var_os("SEG_VIEWER") {
        return PathBuf::from(p);
    }
    seg_common::bins::sibling_binary("seg-viewer").unwrap_or_else(|_| PathBuf::from("seg-viewer"))
}
