//! `seg-sim`: the simulator's command line. See `seg-sim --help`.

use anyhow::Context;
use clap::{Parser, Subcommand};
use seg_lidar::{Lidar, LidarConfig};
use seg_world::{Env, EnvConfig, Scenario, TaskType};
use std::path::PathBuf;

/// The SEG-Parking simulator: a 2D top-down parking lot with two driven cars.
#[derive(Debug, Parser)]
#[command(name = "seg-sim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Draw a scenario's initial state (lot, slots, parked cars, EV/OV with start regions
    /// and targets, the EV's lidar) as a PNG.
    Render(RenderArgs),
}

#[derive(Debug, clap::Args)]
struct RenderArgs {
    /// Task type: i (no OV), ii (OV yields to the EV), iii (OV goes first).
    #[arg(long = "type", value_name = "i|ii|iii")]
    task_type: TaskType,
    /// The EV's target slot, 1..=32.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=32))]
    slot: u8,
    /// Scenario seed: the same seed gives the same scenario.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
    /// Resolution, pixels per metre.
    #[arg(long, default_value_t = 20.0)]
    px_per_m: f32,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Render(a) => render(&a),
    }
}

fn render(a: &RenderArgs) -> anyhow::Result<()> {
    let cfg = EnvConfig::default();
    let scenario = Scenario::generate(&cfg, a.seed, a.task_type, a.slot)
        .with_context(|| format!("generating scenario type {} slot S{} seed {}", a.task_type, a.slot, a.seed))?;
    let env = Env::with_scenario(cfg, &scenario)?;
    let lidar = Lidar::new(LidarConfig::default())?;
    let scan = seg_sim::scene::scan_env(&lidar, &env);
    let view = seg_sim::scene::draw_scenario(&env, &scan, a.px_per_m)?;
    view.save_png(&a.out)?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}
