//! The learned-policy graph as real processes: `seg-policy eval --graph` runs the
//! evaluation episodes through `launch/eval.toml` (sim, lidar, the policy node, the OV
//! expert, the recorder under seg-launch) and gives exactly the in-process
//! evaluation's episodes (outcomes, tick counts, every executed action) and tables.
//! The policy is a randomly initialised one (`seg-policy init`, fixed seed): the
//! machinery is what is tested, not the driving.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_e2e_tests::{Proc, node_binaries, temp_dir};
use std::path::Path;
use std::time::Duration;

fn run(bin: &Path, name: &str, args: &[String], dir: &Path) -> String {
    let mut p = Proc::spawn(name, bin, args, dir).unwrap();
    let status = p.wait_timeout(Duration::from_mins(5)).unwrap();
    let log = p.log_text();
    assert!(status.is_some_and(|s| s.success()), "{name}: {status:?}\n{log}");
    log
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn graph_evaluation_equals_in_process_evaluation() {
    let bins = node_binaries().unwrap();
    let policy = bins.policy.clone();
    let dir = temp_dir("policy-graph").unwrap();
    let ck = dir.join("random.safetensors");
    let s = |v: &str| v.to_owned();
    run(&policy, "init", &[s("init"), s("--out"), ck.display().to_string(), s("--tiny"), s("--seed"), s("11")], &dir);
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let common = |out: &Path| -> Vec<String> {
        vec![
            s("eval"),
            s("--ckpt"),
            ck.display().to_string(),
            s("--split"),
            s("id"),
            s("--episodes-per-cell"),
            s("1"),
            s("--out"),
            out.display().to_string(),
            s("--quiet"),
        ]
    };
    let (inproc, graph) = (dir.join("inproc"), dir.join("graph"));
    run(&policy, "eval-inproc", &common(&inproc), &dir);
    let mut g = common(&graph);
    g.extend([
        s("--graph"),
        s("--graph-file"),
        repo.join("launch/eval.toml").display().to_string(),
        s("--run-dir"),
        dir.join("run").display().to_string(),
    ]);
    run(&policy, "eval-graph", &g, &dir);

    let (a, b) = (json(&inproc.join("episodes.json")), json(&graph.join("episodes.json")));
    let (a, b) = (a.as_array().unwrap(), b.as_array().unwrap());
    assert_eq!(a.len(), 6, "3 types x 2 slots of split id, 1 episode per cell");
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        let id = format!("type {} S{} seed {}", x["task_type"], x["slot"], x["seed"]);
        assert_eq!(x["ticks"], y["ticks"], "{id}: ticks");
        assert_eq!(x["result"]["outcome"], y["result"]["outcome"], "{id}: outcome");
        assert_eq!(x["ev_actions"], y["ev_actions"], "{id}: executed actions");
        assert_eq!(x, y, "{id}");
        assert!(x["ticks"].as_u64().unwrap() > 0);
    }
    assert_eq!(json(&inproc.join("eval-id.json")), json(&graph.join("eval-id.json")), "tables");
    // The policy node logged its inference-time summary at shutdown.
    let log = std::fs::read_to_string(dir.join("run/logs/policy.log")).unwrap();
    assert!(log.contains("policy inference:") && log.contains("p50"), "{log}");
}
