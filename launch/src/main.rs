//! `seg-launch FILE.toml [--set node.key=value]... [--run-dir DIR] [--dry-run]`

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Parser;
use seg_launch::output::Console;
use seg_launch::{EXIT_CONFIG, LaunchPlan, LoadOptions, Supervisor, graph};
use signal_hook::consts::{SIGINT, SIGTERM};

/// Launch a node graph: validate FILE, start its nodes wired together over zenoh, stream
/// their logs, stop them together. Exit codes: 0 done, 1 a required node failed, 2 bad
/// config (nothing started), 130 interrupted.
#[derive(Debug, Parser)]
#[command(name = "seg-launch", version)]
struct Cli {
    /// The graph file (TOML).
    file: PathBuf,
    /// Override a value: NODE.param=value (the node's params), graph.key=value or
    /// zenoh.key=value. The value is TOML (a number, true/false, a quoted string, an
    /// array); bare words are strings. Repeatable.
    #[arg(long = "set", value_name = "TARGET.KEY=VALUE")]
    sets: Vec<String>,
    /// Run directory (instead of the graph's `run_dir`).
    #[arg(long, value_name = "DIR")]
    run_dir: Option<PathBuf>,
    /// Validate, print the resolved commands and exit without starting anything.
    #[arg(long)]
    dry_run: bool,
}

fn main() -> ExitCode {
    seg_common::logging::Logging { env_var: "SEG_LAUNCH_LOG", compact: true, ..Default::default() }.init();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("seg-launch: {e:#}");
            ExitCode::from(EXIT_CONFIG as u8)
        }
    }
}

/// Everything that fails before a node starts is an `Err` (exit 2); a run returns its
/// own exit code.
fn run(cli: &Cli) -> anyhow::Result<u8> {
    let options = LoadOptions { run_dir: cli.run_dir.clone(), ..LoadOptions::default() };
    let graph = graph::load(&cli.file, &cli.sets, &options)
        .map_err(|e| anyhow::anyhow!("{e}\nseg-launch: {} not started (bad config)", cli.file.display()))?;
    let plan = LaunchPlan::new(graph)?;
    if cli.dry_run {
        print!("{}", plan.describe());
        return Ok(0);
    }
    // Signals first, so a Ctrl-C during start-up is not lost.
    let mut signals =
        signal_hook::iterator::Signals::new([SIGINT, SIGTERM]).context("cannot install the SIGINT/SIGTERM handlers")?;
    plan.write_files()?;
    let run_dir = plan.graph.graph.run_dir.clone();
    let supervisor = Supervisor::new(plan, Arc::new(Console::terminal()))?;
    let stop = supervisor.stop_handle();
    std::thread::spawn(move || {
        for signal in signals.forever() {
            stop.interrupt(signal);
        }
    });
    tracing::info!("run dir {}", run_dir.display());
    let report = supervisor.run();
    eprint!("{report}");
    Ok(u8::try_from(report.exit_code()).unwrap_or(1))
}
