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

/// `launch/collect-dagger.toml`: the policy drives every tick (`ego/cmd` from the policy
/// node), the expert only labels (`ego/expert` on every tick, no noise, its own answer),
/// and the data set builder takes the recording as it takes `collect.toml`'s: every
/// episode, the executed actions the policy's.
#[test]
fn a_dagger_collection_is_driven_by_the_policy_and_labelled_by_the_expert() {
    use seg_msgs::{ControlCommand, ExpertAction};
    let bins = node_binaries().unwrap();
    let dir = temp_dir("dagger").unwrap();
    let ck = dir.join("random.safetensors");
    let s = |v: &str| v.to_owned();
    run(
        &bins.policy,
        "init",
        &[s("init"), s("--out"), ck.display().to_string(), s("--tiny"), s("--seed"), s("5")],
        &dir,
    );
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let run_dir = dir.join("run");
    let args = [
        repo.join("launch/collect-dagger.toml").display().to_string(),
        s("--set"),
        format!("policy.ckpt={:?}", ck.display().to_string()),
        s("--set"),
        s("sim.episodes_per_cell=1"),
        s("--set"),
        s(r#"sim.task_types=["i","iii"]"#),
        s("--set"),
        s("sim.slots=[15]"),
        s("--run-dir"),
        run_dir.display().to_string(),
    ];
    run(&bins.launch, "seg-launch", &args, &dir);
    let log = std::fs::read_to_string(run_dir.join("logs/ego_expert.log")).unwrap();
    assert!(log.contains("0 commands and"), "the labelling expert published commands:\n{log}");

    let bag = seg_bag::Bag::open(run_dir.join("collect.mcap")).unwrap();
    let cmds = bag.read_all::<ControlCommand>("/ego/cmd").unwrap();
    let labels = bag.read_all::<ExpertAction>("/ego/expert").unwrap();
    assert!(!cmds.is_empty());
    assert_eq!(cmds.len(), labels.len(), "one label per executed tick");
    let mut differ = 0;
    for (c, x) in cmds.iter().zip(&labels) {
        let (c, x) = (&c.msg, &x.msg);
        assert_eq!((c.episode, c.tick), (x.episode, x.tick));
        assert_eq!(c.source, ControlCommand::SOURCE_POLICY, "episode {} tick {}", c.episode, c.tick);
        assert!(!x.noise && x.executed == x.expert_action, "episode {} tick {}: a noisy label", x.episode, x.tick);
        differ += usize::from([c.accel, c.steer, c.gear] != x.expert_action);
    }
    // A random policy and the expert disagree somewhere (else the test shows nothing).
    assert!(differ > 0, "the policy's actions equal the expert's on all {} ticks", cmds.len());

    let ds = dir.join("dagger.safetensors");
    let train = seg_e2e_tests::workspace_binary("seg-train").unwrap();
    let mcap = run_dir.join("collect.mcap").display().to_string();
    run(&train, "dataset", &[s("dataset"), mcap, s("--out"), ds.display().to_string(), s("--strict")], &dir);
    let info = run(&train, "info", &[s("dataset"), s("--info"), ds.display().to_string(), s("--json")], &dir);
    let summary: serde_json::Value = serde_json::from_str(info.trim()).unwrap_or_else(|e| panic!("{e}: {info}"));
    let summary = &summary["seg_dataset"];
    assert_eq!(summary["episodes"], 2, "{summary}");
    assert_eq!(summary["transitions"], cmds.len(), "{summary}");
}
