//! Lock-step ticks per second through the node graph against the in-process rollout
//! loop, in the same run and the same build profile. Prints the figures.
//!
//!     cargo run --release -p seg-e2e-tests --bin graph_bench -- [EPISODES_PER_CELL] [EPSILON] [--no-launch]
//!
//! Episodes: task types i, ii, iii x slots S15, S16 x `EPISODES_PER_CELL` (default 2),
//! seed 1, the EV's epsilon `EPSILON` (default 0.2, the dataset's). Three measurements
//! of the same episodes:
//!
//! 1. the harness graph: sim + lidar + ego expert + OV expert processes on loopback, the
//!    others connected to the sim (gossip meshes them), no recorder;
//! 2. `seg-launch launch/collect.toml --set sim.episodes_per_cell=N --set
//!    ego_expert.epsilon=E`: the dataset graph as shipped, the same four plus the MCAP
//!    recorder (five processes, full mesh); also the launcher's whole wall time (process
//!    start, readiness, MCAP finalisation included) and the MCAP's size;
//! 3. `seg_eval::rollout::run_expert_episode` on one thread;
//! 4. the same nodes' own loops in one process on seg-node's in-memory bus
//!    (`seg_e2e_tests::memory::collect`), without and with the recorder: the graph
//!    without the transport's cost.
//!
//! The graphs' time is the sim's own (first START to last END, readiness excluded). The
//! graphs also cast a 360-beam scan per tick, which the in-process loop does not.

use anyhow::Context;
use seg_e2e_tests::{Graph, GraphSpec, Proc, node_binaries, read_run_summary, temp_dir};
use seg_eval::rollout::{RolloutConfig, episode_specs, run_expert_episode};
use seg_world::TaskType;
use std::path::Path;
use std::time::{Duration, Instant};

fn main() -> anyhow::Result<()> {
    let mut positional = Vec::new();
    let mut with_launch = true;
    for a in std::env::args().skip(1) {
        if a == "--no-launch" {
            with_launch = false;
        } else {
            positional.push(a);
        }
    }
    let per_cell: u32 = positional.first().map(|a| a.parse()).transpose().context("EPISODES_PER_CELL")?.unwrap_or(2);
    let epsilon: f64 = positional.get(1).map(|a| a.parse()).transpose().context("EPSILON")?.unwrap_or(0.2);
    let slots = [15u8, 16];
    let bins = node_binaries()?;
    let dir = temp_dir("bench")?;

    // 1. The harness graph.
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
    drop(graph);
    let summary = read_run_summary(&summary_path)?;
    let (graph_ticks, graph_s) = (summary.ticks, summary.wall_s);

    // 2. The shipped dataset graph through the launcher, with the recorder.
    let launched = if with_launch {
        let run_dir = dir.join("collect");
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().context("repo root")?.to_path_buf();
        let args: Vec<String> = vec![
            repo.join("launch/collect.toml").display().to_string(),
            "--set".into(),
            format!("sim.episodes_per_cell={per_cell}"),
            "--set".into(),
            format!("ego_expert.epsilon={epsilon}"),
            "--run-dir".into(),
            run_dir.display().to_string(),
        ];
        let t0 = Instant::now();
        let mut launch = Proc::spawn("seg-launch", &bins.launch, &args, &dir)?;
        let status = launch.wait_timeout(Duration::from_mins(30))?;
        let total_s = t0.elapsed().as_secs_f64();
        anyhow::ensure!(status.is_some_and(|s| s.success()), "seg-launch: {status:?}\n{}", launch.log_text());
        // collect.toml's sim writes its summary into the run directory.
        let summary = read_run_summary(&run_dir.join("summary.json"))?;
        let (ticks, secs) = (summary.ticks, summary.wall_s);
        anyhow::ensure!(
            ticks == graph_ticks,
            "tick counts differ: harness graph {graph_ticks}, launched graph {ticks}"
        );
        let mcap_bytes = std::fs::metadata(run_dir.join("collect.mcap")).map_or(0, |m| m.len());
        Some((secs, total_s, mcap_bytes))
    } else {
        None
    };

    // 3. In-process.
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

    // 4. The nodes' loops on the memory bus, without and with the recorder.
    let sim = seg_sim::node::SimParams {
        task_types: TaskType::ALL.to_vec(),
        slots: slots.to_vec(),
        episodes_per_cell: per_cell,
        seed: 1,
        ..seg_sim::node::SimParams::default()
    };
    let (bare, _) = seg_e2e_tests::memory::collect("bench/mem", &sim, epsilon, None)?;
    let (recorded, _) = seg_e2e_tests::memory::collect("bench/mem", &sim, epsilon, Some(&dir.join("memory.mcap")))?;
    anyhow::ensure!(
        bare.ticks == graph_ticks && recorded.ticks == graph_ticks,
        "tick counts differ: graph {graph_ticks}, memory bus {} / {}",
        bare.ticks,
        recorded.ticks
    );

    let profile = if cfg!(debug_assertions) { "debug" } else { "release" };
    let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    println!(
        "graph_bench: {} episodes ({per_cell} per cell, types i/ii/iii x S15/S16, epsilon {epsilon}), {ticks} ticks; {profile} build, {cpus} CPUs",
        specs.len()
    );
    println!(
        "  graph, lock-step, 4 processes (no recorder)        : {graph_s:8.3} s  {:8.0} ticks/s",
        graph_ticks as f64 / graph_s
    );
    if let Some((secs, total_s, bytes)) = launched {
        println!(
            "  seg-launch collect.toml, 5 processes (+ recorder)  : {secs:8.3} s  {:8.0} ticks/s",
            ticks as f64 / secs
        );
        println!(
            "    whole launch (start, readiness, MCAP finalised)  : {total_s:8.3} s  MCAP {:.2} MB",
            bytes as f64 / 1e6
        );
    }
    println!(
        "  in-process rollout, 1 thread                       : {in_s:8.3} s  {:8.0} ticks/s",
        ticks as f64 / in_s
    );
    println!(
        "  the 4 nodes on the memory bus, 1 process           : {:8.3} s  {:8.0} ticks/s",
        bare.wall_s,
        ticks as f64 / bare.wall_s
    );
    println!(
        "  the 5 nodes on the memory bus (+ recorder)         : {:8.3} s  {:8.0} ticks/s",
        recorded.wall_s,
        ticks as f64 / recorded.wall_s
    );
    println!("  graph (4 processes) / in-process time              : {:8.2}x", graph_s / in_s);
    println!("  graph (4 processes) / memory bus (4 nodes) time    : {:8.2}x", graph_s / bare.wall_s);
    Ok(())
}
