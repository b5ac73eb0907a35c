//! The collect graph's own node loops in one process, on seg-node's in-memory bus
//! instead of zenoh (issue 16, item 2): `seg_sim::node::run`, the lidar's, both
//! experts' and the recorder's `run`, each on its thread with a `Node::in_memory` of one
//! shared `MemoryBus`, with the params of `launch/collect.toml` and the seeds of
//! `recordings/sample.mcap` (2 episodes per type at S15). The recording they write
//! equals the one the zenoh graph wrote, tick for tick: the nodes' logic, their lock-step
//! loops, the readiness and the recorder's acknowledgement do not depend on the
//! transport. It also prints the graph's rate on this bus beside zenoh's (`graph_bench`),
//! a figure, not a check.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_bag::Bag;
use seg_e2e_tests::recorded::{EgoTicks, sample_recording};
use seg_e2e_tests::temp_dir;
use seg_sim::node::SimParams;
use seg_world::TaskType;
use std::time::Duration;

#[test]
fn the_collect_graph_on_the_memory_bus_records_what_zenoh_recorded() {
    seg_node::testing::with_timeout(Duration::from_secs(90), || {
        let dir = temp_dir("memory-graph").unwrap();
        let out = dir.join("collect.mcap");
        let params = SimParams {
            task_types: TaskType::ALL.to_vec(),
            slots: vec![15],
            episodes_per_cell: 2,
            seed: 1,
            ..SimParams::default()
        };
        let (summary, report) = seg_e2e_tests::memory::collect("seg/w0", &params, 0.2, Some(&out)).unwrap();
        eprintln!("recorder: {}", report.unwrap_or_default());
        eprintln!(
            "the collect graph on the memory bus: {} episodes, {} ticks in {:.2} s ({:.0} ticks/s, one process)",
            summary.episodes.len(),
            summary.ticks,
            summary.wall_s,
            summary.ticks as f64 / summary.wall_s
        );
        assert_eq!(summary.episodes.len(), 6);
        let ours = EgoTicks::of(&[&Bag::open(&out).unwrap()], None).unwrap();
        let zenoh = EgoTicks::of(&[&sample_recording().unwrap()], None).unwrap();
        assert_eq!(ours.states.len(), 1626, "the sample's ticks");
        ours.assert_equal(&zenoh, "the zenoh graph (recordings/sample.mcap)");
        let _ = std::fs::remove_dir_all(&dir);
    });
}
