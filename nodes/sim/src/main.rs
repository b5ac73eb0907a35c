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
    /// Run closed-loop episodes in-process and print the paper's metrics table
    /// (method x task type).
    Rollout(RolloutArgs),
    /// Run the simulator node of the zenoh graph (lock-step or free-running; see
    /// nodes/node/README.md). Params: `--params FILE`, `--set key=value`.
    Node(seg_sim::node::NodeArgs),
}

#[derive(Debug, clap::Args)]
struct RolloutArgs {
    /// Who drives the EV (only the expert for now; learned policies come with the
    /// trainer's `seg-train eval`).
    #[arg(long, default_value = "expert", value_parser = ["expert"])]
    driver: String,
    /// Task types, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "i,ii,iii")]
    types: Vec<TaskType>,
    /// Target slots of the EV, comma separated (e.g. 15,16; 1-32 for all).
    #[arg(long, value_delimiter = ',', default_value = "15,16", value_parser = parse_slots)]
    slots: Vec<Vec<u8>>,
    /// Episodes per (task type, slot) cell.
    #[arg(long, default_value_t = 4)]
    episodes_per_cell: u32,
    /// Behaviour noise: probability per tick of a uniform random grid action (paper eq. 3).
    #[arg(long, default_value_t = 0.0)]
    epsilon: f64,
    /// Base seed; each episode's seed is derived from it, the cell and the episode index.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print exactly one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Also print one row per slot.
    #[arg(long)]
    by_slot: bool,
    /// Write a top-view PNG per episode (trajectory coloured by speed, planned paths).
    #[arg(long)]
    render_dir: Option<PathBuf>,
    /// Worker threads (episodes are independent; results do not depend on this).
    #[arg(long, default_value_t = std::thread::available_parallelism().map_or(1, std::num::NonZero::get))]
    jobs: usize,
    /// An override of the EV expert's settings, `KEY=VALUE` with the nested keys of
    /// `seg_expert::ExpertConfig` (e.g. `tracker.profile.decel_mps2=0.8`; as the expert
    /// node's `config.` params). Repeatable. The OV's expert keeps the defaults.
    #[arg(long = "expert-set", value_name = "KEY=VALUE")]
    expert_sets: Vec<String>,
}

/// Parses `15`, `15,16` items and `a-b` ranges.
fn parse_slots(s: &str) -> Result<Vec<u8>, String> {
    let one = |t: &str| -> Result<u8, String> {
        let v: u8 = t.trim().parse().map_err(|_| format!("not a slot number: {t:?}"))?;
        if (1..=32).contains(&v) { Ok(v) } else { Err(format!("slot {v} is not in 1..=32")) }
    };
    match s.split_once('-') {
        Some((a, b)) => {
            let (a, b) = (one(a)?, one(b)?);
            if a > b {
                return Err(format!("empty slot range {s:?}"));
            }
            Ok((a..=b).collect())
        }
        None => Ok(vec![one(s)?]),
    }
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
        Command::Render(a) => {
            seg_node::init_tracing(None);
            render(&a)
        }
        Command::Rollout(a) => {
            seg_node::init_tracing(None);
            rollout(&a)
        }
        Command::Node(a) => seg_sim::node::main(&a),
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

fn rollout(a: &RolloutArgs) -> anyhow::Result<()> {
    use seg_sim::report::{Table, TableRow};
    use seg_sim::rollout::{RolloutConfig, episode_specs, run_many};
    use seg_world::MetricsRow;

    let slots: Vec<u8> = a.slots.iter().flatten().copied().collect();
    anyhow::ensure!(!a.types.is_empty(), "--types is empty");
    anyhow::ensure!(a.episodes_per_cell > 0, "--episodes-per-cell must be > 0");
    anyhow::ensure!((0.0..=1.0).contains(&a.epsilon), "--epsilon must be in [0, 1], got {}", a.epsilon);
    let mut cfg = RolloutConfig::default();
    cfg.expert.epsilon = a.epsilon;
    let mut overrides = toml::Table::new();
    for set in &a.expert_sets {
        seg_common::params::apply_set(&mut overrides, set).with_context(|| format!("--expert-set {set}"))?;
    }
    cfg.expert = cfg.expert.with_overrides(&overrides).context("--expert-set")?;
    let specs = episode_specs(&a.types, &slots, a.episodes_per_cell, a.seed);
    let total = specs.len();
    let started = std::time::Instant::now();
    let progress = |n: usize, r: &seg_sim::rollout::EpisodeRecord| {
        eprintln!(
            "[{n:>4}/{total}] type {:<3} S{:<2} seed {:>20}  {:<14} {:>5.1} s",
            r.spec.task_type,
            r.spec.slot,
            r.spec.seed,
            r.result.outcome.as_str(),
            r.result.duration_s
        );
    };
    let records = run_many(&cfg, &specs, a.render_dir.is_some(), a.jobs, &progress)?;
    eprintln!("{total} episodes in {:.1} s", started.elapsed().as_secs_f64());

    if let Some(dir) = &a.render_dir {
        seg_sim::scene::render_episodes(dir, None, &cfg.env, &records)?;
        eprintln!("pictures in {}", dir.display());
    }

    let mut rows = Vec::new();
    for &t in &a.types {
        let res: Vec<_> = records.iter().filter(|r| r.spec.task_type == t).map(|r| r.result.clone()).collect();
        rows.push(TableRow { method: a.driver.clone(), task_type: t, metrics: MetricsRow::from_episodes(&res) });
    }
    if a.by_slot {
        for &t in &a.types {
            for &s in &slots {
                let res: Vec<_> = records
                    .iter()
                    .filter(|r| r.spec.task_type == t && r.spec.slot == s)
                    .map(|r| r.result.clone())
                    .collect();
                rows.push(TableRow {
                    method: format!("{} S{s}", a.driver),
                    task_type: t,
                    metrics: MetricsRow::from_episodes(&res),
                });
            }
        }
    }
    let table = Table { split: Table::split_name(&slots), rows };
    if a.json {
        println!("{}", serde_json::to_string(&table)?);
    } else {
        print!("{}", table.to_markdown());
    }
    Ok(())
}
