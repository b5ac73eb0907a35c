//! The collect graph's own node loops in one process on seg-node's in-memory bus
//! ([`seg_node::MemoryBus`]) instead of zenoh: `seg_sim::node::run`, the lidar's, both
//! experts' and (optionally) the recorder's `run`, each on its thread with a
//! `Node::in_memory` of one bus, with `launch/collect.toml`'s params. For
//! `tests/memory_graph.rs` (its recording equals the zenoh graph's) and `graph_bench`
//! (the graph's rate without the transport's cost).

use seg_expert_node::ExpertNodeParams;
use seg_lidar_node::LidarNodeParams;
use seg_node::{MemoryBus, Node, Shutdown};
use seg_recorder::record::{RecordConfig, RecorderParams};
use seg_sim::node::{RunSummary, SimParams};
use seg_world::Agent;
use std::path::Path;

/// Runs the sim with `sim` (in this thread), the lidar, the ego expert with `epsilon`,
/// the OV expert and, with `record = Some(file)`, the recorder writing `file`, all on
/// one memory bus in namespace `namespace`; stops the others once the sim has ended.
/// Returns the sim's summary and the recorder's one-line report.
pub fn collect(
    namespace: &str,
    sim: &SimParams,
    epsilon: f64,
    record: Option<&Path>,
) -> anyhow::Result<(RunSummary, Option<String>)> {
    let bus = MemoryBus::new();
    let stop = Shutdown::new();
    let node = |role: &str| Node::in_memory(role, namespace, &bus, stop.clone());
    // The recorder first, as the launcher starts it: it subscribes before the others
    // announce, so it hears everything.
    let recorder = record.map(|out| {
        let (n, out) = (node("recorder"), out.to_path_buf());
        let config = RecordConfig { out, params: RecorderParams::default(), metadata: Vec::new() };
        std::thread::spawn(move || seg_recorder::record::run(&config, n).map(|r| r.summary()))
    });
    let lidar = {
        let n = node("lidar");
        std::thread::spawn(move || seg_lidar_node::run(&LidarNodeParams::default(), n).map(|_| ()))
    };
    let experts: Vec<_> = [(Agent::Ego, epsilon), (Agent::Ov, 0.0)]
        .into_iter()
        .map(|(agent, epsilon)| {
            let n = node(if agent == Agent::Ego { "ego_expert" } else { "ov_expert" });
            let params = ExpertNodeParams { epsilon, ..ExpertNodeParams::default() };
            std::thread::spawn(move || seg_expert_node::run(agent, &params, n).map(|_| ()))
        })
        .collect();
    // Without a recorder the sim waits for no recorder's token or acknowledgement.
    let sim = if record.is_some() { sim.clone() } else { SimParams { recorder: String::new(), ..sim.clone() } };
    let summary = seg_sim::node::run(&sim, node("sim"));
    stop.trigger();
    let joined = |h: std::thread::JoinHandle<Result<(), seg_node::NodeError>>, what: &str| -> anyhow::Result<()> {
        h.join().map_err(|_| anyhow::anyhow!("the {what} thread panicked"))?.map_err(|e| anyhow::anyhow!("{what}: {e}"))
    };
    joined(lidar, "lidar")?;
    for e in experts {
        joined(e, "expert")?;
    }
    let report = match recorder {
        Some(h) => Some(h.join().map_err(|_| anyhow::anyhow!("the recorder thread panicked"))??),
        None => None,
    };
    Ok((summary?, report))
}
