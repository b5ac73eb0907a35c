//! A node killed or stopped mid-run (issue 15, item 2; rows of the fault matrix):
//! SIGKILL of the sim, the recorder, or a peer the sim waits on (the lidar, the ego
//! expert or the OV expert) while `launch/collect.toml` runs, SIGSTOP of each peer, a
//! pause (SIGSTOP, then SIGCONT) of the recorder and of the sim, and
//! SIGKILL of the policy node or the viewer in `launch/demo-policy.toml`. The launcher names the node and the
//! signal and ends without waiting out its grace period; the sim, which may be waiting for the dead node's
//! message, stops on the launcher's SIGINT at once (exit status 130, not the grace period's
//! SIGKILL); the recorder finalises its file; the data set builder uses every complete
//! episode and drops only the cut one.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_bag::{Bag, BagInfo};
use seg_e2e_tests::recorded::{EgoTicks, sample_recording};
use seg_e2e_tests::{Proc, node_binaries, temp_dir, workspace_binary};
use std::time::{Duration, Instant};

/// The pid the launcher logged for `node` (`started `node` (pid N)`).
fn pid_of(log: &str, node: &str) -> Option<u32> {
    let tag = format!("started `{node}` (pid ");
    let rest = &log[log.find(&tag)? + tag.len()..];
    rest[..rest.find(')')?].parse().ok()
}

/// `launch/collect.toml` (4 episodes per cell, `extra` `--set`s) running until two
/// episodes are done. Returns the launcher, the test folder and the run folder.
fn collect_until_two_episodes(label: &str, extra: &[&str]) -> (Proc, std::path::PathBuf, std::path::PathBuf) {
    let extra: Vec<String> = extra.iter().map(|s| (*s).to_owned()).collect();
    launch_until_two_episodes("collect.toml", label, &|_| extra.clone())
}

/// `launch/GRAPH` (4 episodes per cell, the `--set`s `extra(test folder)` gives) running
/// until two episodes are done. Returns the launcher, the test folder and the run folder.
fn launch_until_two_episodes(
    graph: &str,
    label: &str,
    extra: &dyn Fn(&std::path::Path) -> Vec<String>,
) -> (Proc, std::path::PathBuf, std::path::PathBuf) {
    launch_per_cell_until_two_episodes(graph, label, 4, extra)
}

/// [`launch_until_two_episodes`] with `per_cell` episodes per cell. `graph` may also be
/// an absolute path.
fn launch_per_cell_until_two_episodes(
    graph: &str,
    label: &str,
    per_cell: u32,
    extra: &dyn Fn(&std::path::Path) -> Vec<String>,
) -> (Proc, std::path::PathBuf, std::path::PathBuf) {
    let bins = node_binaries().unwrap();
    let dir = temp_dir(&format!("faults-{label}")).unwrap();
    let run_dir = dir.join("run");
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let mut args: Vec<String> = vec![
        repo.join("launch").join(graph).display().to_string(),
        "--set".into(),
        format!("sim.episodes_per_cell={per_cell}"),
        "--run-dir".into(),
        run_dir.display().to_string(),
    ];
    for set in extra(&dir) {
        args.extend(["--set".to_owned(), set]);
    }
    let mut launch = Proc::spawn("seg-launch", &bins.launch, &args, &dir).unwrap();
    let sim_log = run_dir.join("logs/sim.log");
    let t0 = Instant::now();
    while std::fs::read_to_string(&sim_log).unwrap_or_default().matches(" after ").count() < 2 {
        assert!(t0.elapsed() < Duration::from_mins(3), "no two episodes within 3 min:\n{}", launch.log_text());
        assert!(matches!(launch.child.try_wait(), Ok(None)), "the graph ended early:\n{}", launch.log_text());
        std::thread::sleep(Duration::from_millis(100));
    }
    (launch, dir, run_dir)
}

/// Sends `signal` to `node`, waits at most `within` for the launcher to end, checks its
/// exit code and returns its log.
fn signal_and_wait(launch: &mut Proc, node: &str, signal: &str, within: Duration, code: i32) -> String {
    signal_node(launch, node, signal);
    let status = launch.wait_timeout(within).unwrap();
    let log = launch.log_text();
    let status = status.unwrap_or_else(|| panic!("seg-launch still running {within:?} after SIG{signal}:\n{log}"));
    assert_eq!(status.code(), Some(code), "seg-launch's exit status after SIG{signal} of {node}:\n{log}");
    log
}

/// Sends `signal` (`KILL`, `STOP`) to the launcher's node `node`.
fn signal_node(launch: &Proc, node: &str, signal: &str) {
    let pid = pid_of(&launch.log_text(), node).expect("the launcher logs every node's pid");
    assert!(
        std::process::Command::new("kill").args([&format!("-{signal}"), &pid.to_string()]).status().unwrap().success()
    );
}

/// SIGKILL of `node` after two episodes of `launch/collect.toml`: the launcher names
/// it and ends promptly, the sim stops on SIGINT. Returns the test and run folders.
fn kill_mid_collection(node: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let (mut launch, dir, run_dir) = collect_until_two_episodes(node, &[]);
    let sim_log = run_dir.join("logs/sim.log");
    let log = signal_and_wait(&mut launch, node, "KILL", Duration::from_secs(30), 1);
    assert!(log.contains(&format!("required node `{node}` failed: killed by SIGKILL")), "{log}");
    if node != "sim" {
        let sim = std::fs::read_to_string(&sim_log).unwrap();
        assert!(sim.contains("stopped by a signal before the last episode"), "{sim}");
        // Exit 130: the sim stopped on the launcher's SIGINT by itself, not by the SIGKILL
        // at the end of the grace period (which would read "killed by SIGKILL").
        assert!(sim.contains("exited: exit code 130"), "the sim did not stop on SIGINT by itself:\n{sim}");
    }
    (dir, run_dir)
}

/// `seg-train dataset FILE --json`: the build summary.
fn build_data_set(file: &std::path::Path, out: &std::path::Path) -> serde_json::Value {
    let train = workspace_binary("seg-train").unwrap();
    let o = std::process::Command::new(&train)
        .args(["dataset", &file.display().to_string(), "--json", "--no-progress", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["seg_dataset_build"].clone()
}

/// SIGKILL of a peer the sim waits on: the recording is finalised and only the cut
/// episode is lost.
fn kill_peer_mid_collection(node: &str) {
    let (dir, run_dir) = kill_mid_collection(node);
    // The recording: finalised, every complete episode in it, the cut one without END.
    let bag = Bag::open(run_dir.join("collect.mcap")).unwrap();
    let info = BagInfo::of(&bag).unwrap();
    assert!(info.files.iter().all(|f| f.finalised), "the recorder did not finalise: {:?}", info.files);
    let done: Vec<u32> = info.episodes.iter().filter(|e| e.outcome.is_some()).map(|e| e.episode).collect();
    let cut: Vec<u32> = info.episodes.iter().filter(|e| e.outcome.is_none()).map(|e| e.episode).collect();
    assert!(done.len() >= 2 && cut.len() == 1, "episodes done {done:?}, cut {cut:?}");
    // The data set builder uses every complete episode and drops the cut one.
    let b = &build_data_set(&run_dir.join("collect.mcap"), &dir.join("data.safetensors"));
    assert_eq!(b["episodes"].as_u64(), Some(done.len() as u64), "{b}");
    assert_eq!(b["dropped_per_reason"]["no_end"].as_u64(), Some(1), "{b}");
    assert_eq!(b["dropped"][0]["episode"].as_u64(), Some(u64::from(cut[0])), "{b}");
}

#[test]
fn a_killed_lidar_ends_the_graph_promptly_and_loses_only_the_cut_episode() {
    kill_peer_mid_collection("lidar");
}

#[test]
fn a_killed_ego_expert_ends_the_graph_promptly_and_loses_only_the_cut_episode() {
    kill_peer_mid_collection("ego_expert");
}

#[test]
fn a_killed_ov_expert_ends_the_graph_promptly_and_loses_only_the_cut_episode() {
    kill_peer_mid_collection("ov_expert");
}

/// SIGKILL of the sim, which every other node waits on: the launcher names it, every
/// other node stops on the launcher's SIGINT by itself (exit 0, no SIGKILL after the
/// grace period, although each was waiting for the sim's next state), the recorder
/// finalises its file, and the data set builder keeps every complete episode.
#[test]
fn a_killed_sim_ends_the_graph_and_every_other_node_stops_by_itself() {
    let (dir, run_dir) = kill_mid_collection("sim");
    for peer in ["lidar", "ego_expert", "ov_expert", "recorder"] {
        let text = std::fs::read_to_string(run_dir.join(format!("logs/{peer}.log"))).unwrap();
        assert!(text.contains("exited: exit code 0"), "{peer} did not stop on SIGINT by itself:\n{text}");
    }
    let bag = Bag::open(run_dir.join("collect.mcap")).unwrap();
    let info = BagInfo::of(&bag).unwrap();
    assert!(info.files.iter().all(|f| f.finalised), "the recorder did not finalise: {:?}", info.files);
    let done = info.episodes.iter().filter(|e| e.outcome.is_some()).count() as u64;
    assert!(done >= 2, "{:?}", info.episodes);
    let b = &build_data_set(&run_dir.join("collect.mcap"), &dir.join("data.safetensors"));
    assert_eq!(b["episodes"].as_u64(), Some(done), "{b}");
    let dropped = b["dropped"].as_array().unwrap();
    assert!(dropped.len() <= 1, "more than the cut episode lost: {b}");
}

/// SIGKILL of `node` (a peer the sim waits on) when its launch entry respawns it and the
/// sim may restart an episode (`sim.episode_restarts = 1`): the launcher starts a new
/// one, the sim ends the cut episode's attempt as ABORTED after its tick timeout and runs
/// the episode again from its START once the new node is alive; the graph completes
/// (exit 0) and loses nothing. The graph and seeds are those of `recordings/sample.mcap`
/// (2 episodes per type at S15; the kill comes in episode 2, type ii, with an OV), and
/// every episode's ego states and commands, the restarted one's too, equal the sample's
/// tick for tick; the data set builder uses all 6 episodes.
fn respawned_peer_gets_its_episode_restarted(node: &str) {
    use seg_msgs::EpisodeEvent;
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let text = std::fs::read_to_string(repo.join("launch/collect.toml")).unwrap();
    let entry = format!("[[node]]\nname = \"{node}\"\n");
    let patched = text.replacen(&entry, &format!("{entry}respawn = {{ max_retries = 1, delay_s = 0.2 }}\n"), 1);
    assert_ne!(patched, text, "launch/collect.toml has no {node} entry to patch");
    let graph_dir = temp_dir(&format!("faults-respawn-graph-{node}")).unwrap();
    let graph = graph_dir.join("collect-respawn.toml");
    std::fs::write(&graph, patched).unwrap();
    let extra = |_: &std::path::Path| {
        ["sim.slots=[15]", "sim.tick_timeout_s=2", "sim.episode_restarts=1"].map(str::to_owned).to_vec()
    };
    let (mut launch, dir, run_dir) =
        launch_per_cell_until_two_episodes(&graph.display().to_string(), &format!("respawn-{node}"), 2, &extra);
    signal_and_wait(&mut launch, node, "KILL", Duration::from_mins(2), 0);
    let sim = std::fs::read_to_string(run_dir.join("logs/sim.log")).unwrap();
    assert!(sim.contains(&format!("restarting the episode (restart 1 of 1) once `{node}` is alive")), "{sim}");
    let run = Bag::open(run_dir.join("collect.mcap")).unwrap();
    let events: Vec<EpisodeEvent> =
        run.read_all::<EpisodeEvent>("/episode").unwrap().into_iter().map(|m| m.msg).collect();
    let aborts: Vec<&EpisodeEvent> = events
        .iter()
        .filter(|e| e.kind == EpisodeEvent::KIND_END && e.outcome == EpisodeEvent::OUTCOME_ABORTED)
        .collect();
    assert_eq!(aborts.len(), 1, "{events:?}");
    let abort_ns = aborts[0].header.stamp.as_nanos();
    let cut = aborts[0].episode;
    // Each topic's messages without the aborted attempt's and without stamps (the restart
    // shifts them), in (episode, tick) order.
    assert_run_equals_the_sample(&run, Some((cut, abort_ns)), &dir);
}

/// `run` (a `collect.mcap` of the sample's graph and seeds), without the messages of
/// episode `e` stamped at or before `t` for `skip = Some((e, t))` (an aborted attempt):
/// every episode's ego states and commands equal `recordings/sample.mcap`'s tick for
/// tick, and the data set builder (writing into `dir`) uses all 6 episodes.
fn assert_run_equals_the_sample(run: &Bag, skip: Option<(u32, i64)>, dir: &std::path::Path) {
    let theirs = EgoTicks::of(&[&sample_recording().unwrap()], None).unwrap();
    EgoTicks::of(&[run], skip).unwrap().assert_equal(&theirs, "the sample");
    let b = &build_data_set(run.path(), &dir.join("data.safetensors"));
    assert_eq!(b["episodes"].as_u64(), Some(6), "{b}");
    assert_eq!(b["transitions"].as_u64(), Some(theirs.states.len() as u64), "{b}");
}

#[test]
fn a_respawned_lidar_gets_its_episode_restarted_and_the_run_equals_the_undisturbed_one() {
    respawned_peer_gets_its_episode_restarted("lidar");
}

#[test]
fn a_respawned_ego_expert_gets_its_episode_restarted_and_the_run_equals_the_undisturbed_one() {
    respawned_peer_gets_its_episode_restarted("ego_expert");
}

#[test]
fn a_respawned_ov_expert_gets_its_episode_restarted_and_the_run_equals_the_undisturbed_one() {
    respawned_peer_gets_its_episode_restarted("ov_expert");
}

/// SIGSTOP of the lidar (alive, holding its connections, silent): the sim's lock-step
/// timeout (`tick_timeout_s`, 2 s here) names the topic and the node it waited for, the
/// sim fails, the launcher names the sim and ends the graph (the stopped lidar, deaf to
/// SIGINT, is killed by SIGKILL after the grace period), and the recording is finalised.
#[test]
fn a_stopped_lidar_is_named_by_the_sims_timeout() {
    stopped_peer_is_named_by_the_sims_timeout("lidar", "ego/scan");
}

/// The same for the ego expert, which answers `ego/expert` (then `ego/cmd`) every tick:
/// the sim's wait for `ego/expert` times out first.
#[test]
fn a_stopped_ego_expert_is_named_by_the_sims_timeout() {
    stopped_peer_is_named_by_the_sims_timeout("ego_expert", "ego/expert");
}

/// The same for the OV expert, which answers `ov/cmd` in the episodes with an OV (types
/// ii and iii: the sim names it once the first such episode waits for it).
#[test]
fn a_stopped_ov_expert_is_named_by_the_sims_timeout() {
    stopped_peer_is_named_by_the_sims_timeout("ov_expert", "ov/cmd");
}

/// SIGSTOP of `node` after two episodes: the sim fails after `tick_timeout_s` naming
/// `seg/w0/TOPIC` and the node, the launcher names the sim, the stopped node ends by the
/// grace period's SIGKILL, and the recording is finalised.
fn stopped_peer_is_named_by_the_sims_timeout(node: &str, topic: &str) {
    let (mut launch, _dir, run_dir) = collect_until_two_episodes(&format!("stop-{node}"), &["sim.tick_timeout_s=2"]);
    let log = signal_and_wait(&mut launch, node, "STOP", Duration::from_mins(2), 1);
    let sim = std::fs::read_to_string(run_dir.join("logs/sim.log")).unwrap();
    assert!(sim.contains(&format!("lock-step timeout: no message on `seg/w0/{topic}`")), "{sim}");
    assert!(sim.contains(&format!("(expected from node `{node}`")), "{sim}");
    assert!(log.contains("required node `sim` failed"), "{log}");
    let text = std::fs::read_to_string(run_dir.join(format!("logs/{node}.log"))).unwrap();
    assert!(text.contains("killed by SIGKILL"), "the stopped {node} ends by the grace period's SIGKILL:\n{text}");
    let info = BagInfo::of(&Bag::open(run_dir.join("collect.mcap")).unwrap()).unwrap();
    assert!(info.files.iter().all(|f| f.finalised), "the recorder did not finalise: {:?}", info.files);
}

/// SIGSTOP of `node` for 3 s, then SIGCONT, in the graph and seeds of
/// `recordings/sample.mcap` (2 episodes per type at S15; the pause comes after two
/// episodes): a node that freezes and comes back (a laptop's suspend, a debugger, a
/// swapping host) costs time, nothing else. The graph completes (exit 0), every
/// episode's ego states and commands equal the sample's tick for tick, and the data set
/// builder uses all 6 episodes. The sim's lock-step timeout (30 s) and the peers' input
/// timeout (10 s) are longer than the pause.
fn paused_node_resumes_and_the_run_equals_the_undisturbed_one(node: &str) {
    let extra = |_: &std::path::Path| vec!["sim.slots=[15]".to_owned()];
    let (mut launch, dir, run_dir) =
        launch_per_cell_until_two_episodes("collect.toml", &format!("pause-{node}"), 2, &extra);
    let sim_log = || std::fs::read_to_string(run_dir.join("logs/sim.log")).unwrap();
    signal_node(&launch, node, "STOP");
    // The pause comes mid-run: the sim had not finished its 6 episodes.
    assert!(!sim_log().contains("6 episodes, "), "the run ended before the pause:\n{}", sim_log());
    std::thread::sleep(Duration::from_secs(3));
    signal_node(&launch, node, "CONT");
    let status = launch.wait_timeout(Duration::from_mins(2)).unwrap();
    let log = launch.log_text();
    let status = status.unwrap_or_else(|| panic!("seg-launch still running 2 min after SIGCONT of {node}:\n{log}"));
    assert_eq!(status.code(), Some(0), "seg-launch's exit status after pausing {node}:\n{log}");
    assert_run_equals_the_sample(&Bag::open(run_dir.join("collect.mcap")).unwrap(), None, &dir);
}

/// The recorder paused: the graph runs on (measured: the sim's 6 episodes in 0.84 s
/// inside the 3 s pause, and the launcher's SIGINT waiting for the SIGCONT), zenoh keeps
/// what the recorder has not read, and once continued it reads and finalises all of it.
#[test]
fn a_paused_recorder_resumes_and_the_run_equals_the_undisturbed_one() {
    paused_node_resumes_and_the_run_equals_the_undisturbed_one("recorder");
}

/// The sim paused: its peers wait for its next tick (their input timeout is 10 s), then
/// go on.
#[test]
fn a_paused_sim_resumes_and_the_run_equals_the_undisturbed_one() {
    paused_node_resumes_and_the_run_equals_the_undisturbed_one("sim");
}

/// SIGKILL of the policy node while `launch/demo-policy.toml` drives (real time at 10x,
/// the viewer saving to a file): the launcher names it and ends the graph, the sim and
/// the viewer stop on its SIGINT by themselves.
#[test]
fn a_killed_policy_node_ends_the_demo_graph_promptly() {
    kill_in_demo("policy", &[("sim", 130), ("viewer", 0)]);
}

/// SIGKILL of the viewer in the same graph. The viewer is required there (closing its
/// window ends the demo), so the launcher names it and ends the graph; the sim and the
/// policy node stop on its SIGINT by themselves, the sim even while it waits for the
/// policy's command.
#[test]
fn a_killed_viewer_ends_the_demo_graph_promptly() {
    kill_in_demo("viewer", &[("sim", 130), ("policy", 0)]);
}

/// SIGSTOP of the viewer in the demo graph (S15 only, 12 episodes): an observer cannot
/// stall the graph. The sim waits for the viewer only before episode 0, so it drives
/// every episode to the end at its real-time rate; then the launcher stops the graph,
/// the stopped viewer (deaf to SIGINT) is killed after the grace period, and the
/// launcher fails naming it.
#[test]
fn a_stopped_viewer_does_not_stall_the_demo_graph() {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let ckpt = repo.join("models/best");
    let extra = |dir: &std::path::Path| {
        vec![
            format!("policy.ckpt={}", ckpt.display()),
            "sim.realtime_rate=10".to_owned(),
            "sim.slots=[15]".to_owned(),
            format!("viewer.sink=save:{}", dir.join("demo.rrd").display()),
        ]
    };
    let (mut launch, _dir, run_dir) = launch_until_two_episodes("demo-policy.toml", "stop-viewer", &extra);
    let log = signal_and_wait(&mut launch, "viewer", "STOP", Duration::from_mins(2), 1);
    let sim = std::fs::read_to_string(run_dir.join("logs/sim.log")).unwrap();
    assert!(sim.contains("12 episodes, "), "the sim did not finish its 12 episodes:\n{sim}");
    assert!(sim.contains("exited: exit code 0"), "{sim}");
    assert!(log.contains("required node `viewer` did not shut down cleanly: killed by SIGKILL"), "{log}");
}

/// `launch/demo-policy.toml` (real time at 10x, the viewer saving to a file) until two
/// episodes are done, then SIGKILL of `node`: the launcher names it and exits 1 within
/// 30 s, and each of `others` ends by itself with its exit code.
fn kill_in_demo(node: &str, others: &[(&str, i32)]) {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let ckpt = repo.join("models/best");
    let extra = |dir: &std::path::Path| {
        vec![
            format!("policy.ckpt={}", ckpt.display()),
            "sim.realtime_rate=10".to_owned(),
            format!("viewer.sink=save:{}", dir.join("demo.rrd").display()),
        ]
    };
    let (mut launch, _dir, run_dir) = launch_until_two_episodes("demo-policy.toml", node, &extra);
    let log = signal_and_wait(&mut launch, node, "KILL", Duration::from_secs(30), 1);
    assert!(log.contains(&format!("required node `{node}` failed: killed by SIGKILL")), "{log}");
    for (other, code) in others {
        let text = std::fs::read_to_string(run_dir.join(format!("logs/{other}.log"))).unwrap();
        assert!(text.contains(&format!("exited: exit code {code}")), "{other} did not stop by itself:\n{text}");
    }
}

/// SIGKILL of the recorder: its file ends without a summary; `recover` turns it into a
/// valid MCAP with every message the reader sees in the cut file (the complete chunks),
/// and the data set builder uses its episodes, dropping only those the cut left without
/// their END or a message.
#[test]
fn a_killed_recorder_leaves_a_file_that_recovers_with_every_complete_chunk() {
    let (dir, run_dir) = kill_mid_collection("recorder");
    let cut = run_dir.join("collect.mcap");
    let bag = Bag::open(&cut).unwrap();
    let info = BagInfo::of(&bag).unwrap();
    assert!(info.files.iter().all(|f| !f.finalised), "a SIGKILLed recorder cannot finalise: {:?}", info.files);
    let fixed = dir.join("recovered.mcap");
    let report = seg_bag::recover(&cut, &fixed).unwrap();
    assert!(report.chunks >= 1, "{report:?}");
    let rec = Bag::open(&fixed).unwrap();
    let rinfo = BagInfo::of(&rec).unwrap();
    assert!(rinfo.files.iter().all(|f| f.finalised), "{:?}", rinfo.files);
    assert_eq!((report.messages, rinfo.messages), (info.messages, info.messages), "{report:?}");
    let ended = rinfo.episodes.iter().filter(|e| e.outcome.is_some()).count() as u64;
    assert!(ended >= 1, "no complete episode in {:?}", rinfo.episodes);
    let b = &build_data_set(&fixed, &dir.join("data.safetensors"));
    let dropped = b["dropped"].as_array().unwrap();
    assert!(dropped.iter().all(|d| matches!(d["reason"].as_str(), Some("no_end" | "missing_message"))), "{b}");
    assert_eq!(b["episodes"].as_u64().unwrap() + dropped.len() as u64, rinfo.episodes.len() as u64, "{b}");
    assert!(b["episodes"].as_u64().unwrap() + 1 >= ended, "more than the cut episode lost: {b}");
}
