//! Lock-step ticks per second through the node graph (sim + lidar + ego expert + OV
//! expert processes on loopback) against the in-process rollout loop, in the same run
//! and the same build profile. Prints the figures.
//!
//!     cargo run --release -p seg-e2e-tests --bin graph_bench -- [EPISODES_PER_CELL] [EPSILON]
//!
//! Episodes: task types i, ii, iii x slots S15, S16 x `EPISODES_PER_CELL` (default 2),
//! seed 1, the EV's epsilon `EPSILON` (default 0.2, the dataset's). The graph's time is
//! the sim's own (first START to last END, readiness excluded); the in-process time is
//! `seg_sim::rollout::run_expert_episode` on one thread over the same episodes. The
//! graph also casts a 360-beam scan per tick, which the in-process loop does not.

use anyhow::Context;
use seg_e2e_tests::{Graph, GraphSpec, node_binaries, temp_dir};
use seg_sim::rollout::{RolloutConfig, episode_specs, run_expert_episode};
use seg_world::TaskType;
use std::time::{Duration, Instant};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let per_cell: u32 = args.next().map(|a| a.parse()).transpose().context("EPISODES_PER_CELL")?.unwrap_or(2);
    let epsilon: f64 = args.next().map(|a| a.parse()).transpose().context("EPSILON")?.unwrap_or(0.2);
    let slots = [15u8, 16];
    let bins = node_binaries()?;
    let dir = temp_dir("bench")?;
    let summary_path = dir.join("summary.json");
    let spec = GraphSpec {
        namespace: "bench/w0".into(),
        sim_sets: vec![
            "task_types=[\"i\", \"ii\", \"iii\"]".into(),
            "slots=[15, 16]".into(),
            format!("episodes_per_cell={per_cell}"),
            "seed=1".into(),
            format!("summary_path={:?}", summary_path.display().to_string()),
        ],
        epsilon,
        with_nodes: true,
    };
    let mut graph = Graph::start(&bins, &spec, &dir)?;
    let status = graph.finish(Duration::from_mins(30))?;
    anyhow::ensure!(status.success(), "the sim failed:\n{}", graph.sim.log_text());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary_path)?)?;
    let graph_ticks = summary["ticks"].as_u64().context("summary ticks")?;
    let graph_s = summary["wall_s"].as_f64().context("summary wall_s")?;

    let mut cfg = RolloutConfig::default();
    cfg.expert.epsilon = epsilon;
    let specs = episode_specs(&TaskType::ALL, &slots, per_cell, 1);
    let t0 = Instant::now();
    let mut ticks = 0u64;
    for s in &specs {
        let rec = run_expert_episode(&cfg, *s, true)?;
        ticks += rec.ticks.len() as u64;
    }
    let in_s = t0.elapsed().as_secs_f64();
    anyhow::ensure!(ticks == graph_ticks, "tick counts differ: graph {graph_ticks}, in-process {ticks}");

    let profile = if cfg!(debug_assertions) { "debug" } else { "release" };
    let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    println!("graph_bench: {} episodes ({per_cell} per cell, types i/ii/iii x S15/S16, epsilon {epsilon}), {ticks} ticks; {profile} build, {cpus} CPUs", specs.len());
    println!("  graph, lock-step, 4 processes on loopback : {graph_s:8.3} s  {:8.0} ticks/s", graph_ticks as f64 / graph_s);
    println!("  in-process rollout, 1 thread             : {in_s:8.3} s  {:8.0} ticks/s", ticks as f64 / in_s);
    println!("  graph / in-process time                  : {:8.2}x", graph_s / in_s);
    Ok(())
}
