//! Does watching slow the lock-step graph? Ticks per second of the same episodes through
//! the graph (sim, lidar, ego expert, OV expert on loopback) without and with the
//! `seg-viewer` process logging everything to an `.rrd` file, alternating A B A B ... in
//! one run. Prints the figures.
//!
//!     cargo build --release -p seg-viewer --bins --examples -p seg-sim -p seg-lidar-node -p seg-expert-node -p seg-recorder -p seg-launch
//!     target/release/examples/viewer_bench [EPISODES_PER_CELL] [ROUNDS] [--rays] [--nice N] [--viewer EXE]
//!
//! Episodes: types i/ii/iii x S15/S16 x `EPISODES_PER_CELL` (default 1), seed 1,
//! epsilon 0.2. Time: the sim's own (first START to last END, readiness excluded). With
//! the viewer, the sim lists `viewer` among its participants (so the viewer sees every
//! tick) and the run ends with the viewer flushing its file, outside the timed span.
//! The viewer runs with `--nice N` (default 19, as in `launch/demo.toml`; 0: normal
//! priority). `--viewer EXE`: another `seg-viewer` build (e.g. of an older commit), to
//! compare two on the same machine in one session. Each round also prints the viewer's
//! CPU time (and its zenoh threads' part), read from `/proc` before it stops; the last
//! round's threads are listed by name.

#![allow(clippy::unwrap_used)]

use anyhow::Context;
use seg_e2e_tests::{Graph, GraphSpec, Proc, node_binaries, read_run_summary, temp_dir};
use std::time::Duration;

/// One viewer thread: (name, CPU seconds, voluntary and involuntary context switches).
type ThreadStat = (String, f64, u64, u64);

/// One run: ticks, the sim's wall seconds, `.rrd` bytes, the viewer's threads.
fn run(
    viewer: Option<&std::path::Path>,
    rays: bool,
    nice: i32,
    per_cell: u32,
    round: u32,
) -> anyhow::Result<(u64, f64, u64, Vec<ThreadStat>)> {
    let bins = node_binaries()?;
    let dir = temp_dir(&format!("viewer-bench-{round}-{}", viewer.is_some()))?;
    let summary_path = dir.join("summary.json");
    let mut sets = vec![
        "task_types=[\"i\", \"ii\", \"iii\"]".to_owned(),
        "slots=[15, 16]".to_owned(),
        format!("episodes_per_cell={per_cell}"),
        "seed=1".to_owned(),
        format!("summary_path={:?}", summary_path.display().to_string()),
    ];
    if viewer.is_some() {
        sets.push("participants=[\"viewer\"]".to_owned());
    }
    let spec = GraphSpec { namespace: "vbench/w0".into(), sim_sets: sets, epsilon: 0.2, with_nodes: true };
    let mut graph = Graph::start(&bins, &spec, &dir)?;
    let rrd = dir.join("bench.rrd");
    let mut viewer_proc = match viewer {
        Some(exe) => {
            let mut args: Vec<String> =
                vec!["node".into(), "--save".into(), rrd.display().to_string(), "--nice".into(), nice.to_string()];
            args.extend(
                ["--namespace", "vbench/w0", "--listen", "tcp/127.0.0.1:0", "--connect", graph.endpoint.as_str()]
                    .map(str::to_owned),
            );
            args.extend(["--announce-after".to_owned(), "sim,lidar,ego_expert,ov_expert".to_owned()]);
            if rays {
                args.extend(["--set".to_owned(), "rays=true".to_owned()]);
            }
            Some(Proc::spawn("viewer", exe, &args, &dir)?)
        }
        None => None,
    };
    let status = graph.finish(Duration::from_mins(30))?;
    anyhow::ensure!(status.success(), "the sim failed:\n{}", graph.sim.log_text());
    let mut rrd_bytes = 0;
    let mut threads_seen = Vec::new();
    if let Some(p) = viewer_proc.as_mut() {
        // Its threads' CPU time and wake-ups, read before it stops.
        threads_seen = threads(p.child.id()).unwrap_or_default();
        let st = p.interrupt(Duration::from_mins(1))?.context("the viewer did not stop")?;
        anyhow::ensure!(st.success(), "the viewer failed:\n{}", p.log_text());
        rrd_bytes = std::fs::metadata(&rrd)?.len();
    }
    let summary = read_run_summary(&summary_path)?;
    let (ticks, wall_s) = (summary.ticks, summary.wall_s);
    let _ = std::fs::remove_dir_all(&dir);
    Ok((ticks, wall_s, rrd_bytes, threads_seen))
}

/// The threads of `pid` (Linux `/proc`).
fn threads(pid: u32) -> Option<Vec<ThreadStat>> {
    let tick = 100.0; // USER_HZ
    let mut out = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).ok()?.flatten() {
        let stat = std::fs::read_to_string(t.path().join("stat")).ok()?;
        let status = std::fs::read_to_string(t.path().join("status")).ok()?;
        let comm = stat[stat.find('(')? + 1..stat.rfind(')')?].to_owned();
        let f: Vec<&str> = stat[stat.rfind(')')? + 2..].split(' ').collect();
        let cpu = (f[11].parse::<f64>().ok()? + f[12].parse::<f64>().ok()?) / tick;
        let field = |k: &str| {
            status.lines().find_map(|l| l.strip_prefix(k)).and_then(|v| v.trim().parse::<u64>().ok()).unwrap_or(0)
        };
        out.push((comm, cpu, field("voluntary_ctxt_switches:"), field("nonvoluntary_ctxt_switches:")));
    }
    Some(out)
}

/// zenoh's runtime threads (receive, transmit, network, accept, application pools).
fn is_zenoh(name: &str) -> bool {
    ["rx-", "tx-", "net-", "acc-", "app-"].iter().any(|p| name.starts_with(p))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mut rays, mut nice, mut nums) = (false, 19, Vec::new());
    let mut viewer_exe: Option<std::path::PathBuf> = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--rays" => rays = true,
            "--nice" => nice = it.next().context("--nice N")?.parse().context("--nice N")?,
            "--viewer" => viewer_exe = Some(std::path::PathBuf::from(it.next().context("--viewer EXE")?)),
            _ => nums.push(a),
        }
    }
    let per_cell: u32 = nums.first().map(|a| a.parse()).transpose().context("EPISODES_PER_CELL")?.unwrap_or(1);
    let rounds: u32 = nums.get(1).map(|a| a.parse()).transpose().context("ROUNDS")?.unwrap_or(2);
    let bins = node_binaries()?;
    let viewer = viewer_exe.unwrap_or_else(|| bins.sim.with_file_name("seg-viewer"));
    anyhow::ensure!(
        viewer.exists(),
        "{} is missing: cargo build -p seg-viewer --bins (same profile as this benchmark)",
        viewer.display()
    );
    let (mut without, mut with) = (Vec::new(), Vec::new());
    let mut ticks = 0;
    let mut rrd = 0;
    let mut last_threads = Vec::new();
    for round in 0..rounds {
        let (t, s, _, _) = run(None, rays, nice, per_cell, round)?;
        println!("  round {round}: without viewer {t} ticks in {s:.3} s = {:.0} ticks/s", t as f64 / s);
        without.push(t as f64 / s);
        let (t2, s2, bytes, th) = run(Some(&viewer), rays, nice, per_cell, round)?;
        anyhow::ensure!(t == t2, "tick counts differ: {t} vs {t2}");
        let cpu = |pick: &dyn Fn(&str) -> bool| th.iter().filter(|x| pick(&x.0)).map(|x| x.1).sum::<f64>();
        let zenoh = cpu(&is_zenoh);
        let total = cpu(&|_| true);
        println!(
            "  round {round}: with viewer    {t2} ticks in {s2:.3} s = {:.0} ticks/s (rrd {bytes} B; viewer CPU {total:.2} s, zenoh's threads {zenoh:.2} s)",
            t2 as f64 / s2
        );
        last_threads = th;
        with.push(t2 as f64 / s2);
        ticks = t;
        rrd = bytes;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (a, b) = (mean(&without), mean(&with));
    // Each round's slowdown against the run just before it (the machine's speed drifts
    // between rounds by more than the effect): the median and the spread.
    let mut paired: Vec<f64> = without.iter().zip(&with).map(|(a, b)| 100.0 * (1.0 - b / a)).collect();
    paired.sort_by(f64::total_cmp);
    let median = if paired.len() % 2 == 1 {
        paired[paired.len() / 2]
    } else {
        0.5 * (paired[paired.len() / 2 - 1] + paired[paired.len() / 2])
    };
    let profile = if cfg!(debug_assertions) { "debug" } else { "release" };
    let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    println!(
        "viewer_bench: {} episodes ({per_cell} per cell, types i/ii/iii x S15/S16, epsilon 0.2), {ticks} ticks, {rounds} rounds; {profile} build, {cpus} CPUs{}",
        6 * per_cell,
        if rays { ", rays on" } else { "" }
    );
    println!("  viewer --nice {nice}; its threads in the last round (by name):");
    let mut by: std::collections::BTreeMap<String, (f64, u64, u64, u32)> = std::collections::BTreeMap::new();
    for (comm, cpu, vol, invol) in last_threads {
        // Numbered pool threads (`rx-0`, `rx-1`) together.
        let name = comm.trim_end_matches(|c: char| c.is_ascii_digit()).trim_end_matches('-').to_owned();
        let e = by.entry(name).or_default();
        *e = (e.0 + cpu, e.1 + vol, e.2 + invol, e.3 + 1);
    }
    for (name, (cpu, vol, invol, n)) in by.into_iter().filter(|e| e.1.0 > 0.0) {
        println!("    {name:18} x{n}: {cpu:6.2} s CPU, {vol:6} voluntary + {invol:6} involuntary switches");
    }
    println!("  lock-step graph without viewer : {a:8.0} ticks/s (mean)");
    println!(
        "  lock-step graph with viewer    : {b:8.0} ticks/s (mean), rrd {:.1} kB per tick",
        rrd as f64 / ticks as f64 / 1e3
    );
    println!("  slowdown (of the means)        : {:8.1} %", 100.0 * (1.0 - b / a));
    println!(
        "  slowdown per round            : median {median:.1} %, range {:.1} .. {:.1} %",
        paired.first().copied().unwrap_or(f64::NAN),
        paired.last().copied().unwrap_or(f64::NAN)
    );
    Ok(())
}
