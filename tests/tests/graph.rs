//! The node graph as real processes on loopback (sim, lidar, ego expert, OV expert),
//! probed from a zenoh session of the test: every tick's messages arrive, the episodes
//! equal the in-process rollout's bit for bit, garbage is counted and dropped, and a
//! missing driver is a clear error. Each test runs under a hard timeout.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_e2e_tests::{Graph, GraphSpec, node_binaries, temp_dir};
use seg_eval::rollout::{RolloutConfig, episode_specs, run_expert_episode};
use seg_msgs::{Clock, ControlCommand, EpisodeEvent, ExpertAction, LaserScan, StepStatus, Time, VehicleState};
use seg_node::testing::with_timeout;
use seg_node::{Node, Shutdown, Stamped, Subscriber};
use seg_world::TaskType;
use std::time::{Duration, Instant};

const DT_NANOS: i64 = 100_000_000;
const EPSILON: f64 = 0.2;
const GARBAGE: usize = 7;

fn drain<T: seg_msgs::Message>(sub: &mut Subscriber<T>) -> Vec<T> {
    let mut out = Vec::new();
    while let Some(m) = sub.try_recv() {
        out.push(m);
    }
    out
}

struct Probe {
    clock: Subscriber<Clock>,
    ego_state: Subscriber<VehicleState>,
    ov_state: Subscriber<VehicleState>,
    scan: Subscriber<LaserScan>,
    ego_cmd: Subscriber<ControlCommand>,
    ov_cmd: Subscriber<ControlCommand>,
    ego_expert: Subscriber<ExpertAction>,
    ov_expert: Subscriber<ExpertAction>,
    status: Subscriber<StepStatus>,
    episode: Subscriber<EpisodeEvent>,
}

fn nanos(t: Time) -> i64 {
    t.as_nanos()
}

/// Runs 1 episode per task type (slot S15, seed 1, ego epsilon 0.2) through the graph,
/// optionally injecting garbage, and checks counts, stamps and equality with the
/// in-process rollout.
fn graph_run(name: &str, garbage: bool) {
    let bins = node_binaries().unwrap();
    let dir = temp_dir(name).unwrap();
    let summary_path = dir.join("summary.json");
    let spec = GraphSpec {
        namespace: format!("e2e/{name}"),
        sim_sets: vec![
            "task_types=[\"i\", \"ii\", \"iii\"]".into(),
            "slots=[15]".into(),
            "episodes_per_cell=1".into(),
            "seed=1".into(),
            "participants=[\"probe\"]".into(),
            format!("summary_path={:?}", summary_path.display().to_string()),
        ],
        epsilon: EPSILON,
        with_nodes: true,
    };
    let mut graph = Graph::start(&bins, &spec, &dir).unwrap();
    let mut node = Node::open("probe", &graph.probe_args(), Shutdown::new()).unwrap();
    let mut p = Probe {
        clock: node.subscriber("clock").unwrap(),
        ego_state: node.subscriber("ego/state").unwrap(),
        ov_state: node.subscriber("ov/state").unwrap(),
        scan: node.subscriber("ego/scan").unwrap(),
        ego_cmd: node.subscriber("ego/cmd").unwrap(),
        ov_cmd: node.subscriber("ov/cmd").unwrap(),
        ego_expert: node.subscriber("ego/expert").unwrap(),
        ov_expert: node.subscriber("ov/expert").unwrap(),
        status: node.subscriber("status").unwrap(),
        episode: node.subscriber("episode").unwrap(),
    };
    let garbage_cmd = node.publisher::<ControlCommand>("ego/cmd").unwrap();
    let garbage_state = node.publisher::<VehicleState>("ego/state").unwrap();
    // The probe hears the other nodes over direct links that gossip builds after they
    // connected to the sim; their tokens come over those links. Announce (and so let
    // the sim start) only once they are there, or the first ticks could be missed.
    let roles = ["lidar".to_owned(), "ego_expert".to_owned(), "ov_expert".to_owned()];
    node.wait_for_roles(&roles, Duration::from_mins(1)).unwrap();
    node.announce().unwrap();
    if garbage {
        // Once the run has started (every node is up and subscribed), garbage on both topics.
        let first = p.clock.recv_timeout(Duration::from_mins(2)).unwrap().expect("no clock: the graph did not start");
        p.clock.unread(first);
        for i in 0..GARBAGE {
            let bytes: Vec<u8> = match i % 3 {
                0 => vec![0xde, 0xad, 0xbe, 0xef],
                1 => Vec::new(),
                _ => vec![0, 1, 0, 0, 1, 2, 3],
            };
            garbage_cmd.put_bytes(bytes.clone()).unwrap();
            garbage_state.put_bytes(bytes).unwrap();
        }
    }
    let status = graph.finish(Duration::from_mins(5)).unwrap();
    assert!(status.success(), "sim failed ({status}):\n{}", graph.sim.log_text());
    std::thread::sleep(Duration::from_millis(300));

    let clock = drain(&mut p.clock);
    let (ego_state, ov_state, scan) = (drain(&mut p.ego_state), drain(&mut p.ov_state), drain(&mut p.scan));
    let (ego_cmd, ov_cmd) = (drain(&mut p.ego_cmd), drain(&mut p.ov_cmd));
    let (ego_expert, ov_expert) = (drain(&mut p.ego_expert), drain(&mut p.ov_expert));
    let (status, events) = (drain(&mut p.status), drain(&mut p.episode));

    // In-process reference.
    let mut cfg = RolloutConfig::default();
    cfg.expert.epsilon = EPSILON;
    let specs = episode_specs(&TaskType::ALL, &[15], 1, 1);
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary_path).unwrap()).unwrap();
    let episodes = summary["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), specs.len());

    let mut g0: i64 = 0;
    for (e, spec) in specs.iter().enumerate() {
        let e32 = u32::try_from(e).unwrap();
        let reference = run_expert_episode(&cfg, *spec, true).unwrap();
        let k = reference.ticks.len();
        let start = events.iter().find(|x| x.episode == e32 && x.kind == EpisodeEvent::KIND_START).expect("START");
        let end = events.iter().find(|x| x.episode == e32 && x.kind == EpisodeEvent::KIND_END).expect("END");
        assert_eq!(start.scenario.seed, spec.seed);
        assert_eq!(end.ticks as usize, k, "episode {e}: ticks");
        let stamps: Vec<i64> = (0..k as i64).map(|i| (g0 + i) * DT_NANOS).collect();
        let of_ep_state = |v: &[VehicleState]| -> Vec<i64> {
            v.iter().filter(|m| m.episode == e32).map(|m| nanos(m.stamp())).collect()
        };
        let in_range = |t: i64| t >= stamps.first().copied().unwrap_or(0) && t <= stamps.last().copied().unwrap_or(-1);
        // Every tick of every per-tick topic, in order, stamps contiguous.
        assert_eq!(of_ep_state(&ego_state), stamps, "episode {e}: ego/state stamps");
        assert_eq!(clock.iter().map(|c| nanos(c.clock)).filter(|t| in_range(*t)).collect::<Vec<_>>(), stamps);
        assert_eq!(scan.iter().map(|s| nanos(s.stamp())).filter(|t| in_range(*t)).collect::<Vec<_>>(), stamps);
        assert_eq!(status.iter().filter(|s| s.episode == e32).map(|s| nanos(s.stamp())).collect::<Vec<_>>(), stamps);
        let ev_cmds: Vec<&ControlCommand> = ego_cmd.iter().filter(|c| c.episode == e32).collect();
        assert_eq!(ev_cmds.iter().map(|c| nanos(c.stamp())).collect::<Vec<_>>(), stamps, "episode {e}: ego/cmd");
        assert_eq!(ego_expert.iter().filter(|x| x.episode == e32).count(), k);
        let has_ov = spec.task_type.has_ov();
        let ov_expected = if has_ov { stamps.clone() } else { Vec::new() };
        assert_eq!(of_ep_state(&ov_state), ov_expected, "episode {e}: ov/state");
        let ov_cmds: Vec<&ControlCommand> = ov_cmd.iter().filter(|c| c.episode == e32).collect();
        assert_eq!(ov_cmds.len(), ov_expected.len(), "episode {e}: ov/cmd");
        assert_eq!(ov_expert.iter().filter(|x| x.episode == e32).count(), ov_expected.len());

        // Same executed actions, bit for bit, tick by tick.
        for (i, t) in reference.ticks.iter().enumerate() {
            assert_eq!(ev_cmds[i].action(), t.ev_out.executed.to_array(), "episode {e} tick {i}: EV action");
            if let Some(o) = &t.ov_out {
                assert_eq!(ov_cmds[i].action(), o.executed.to_array(), "episode {e} tick {i}: OV action");
            }
        }
        // Same outcome and final poses.
        let s = &episodes[e];
        assert_eq!(s["outcome"].as_str().unwrap(), reference.result.outcome.as_str(), "episode {e}: outcome");
        let pose = |v: &serde_json::Value| {
            [v["x_m"].as_f64().unwrap(), v["y_m"].as_f64().unwrap(), v["yaw_rad"].as_f64().unwrap()]
        };
        let rp = reference.ev_final.pose;
        assert_eq!(pose(&s["ev_final"]), [rp.x_m, rp.y_m, rp.yaw_rad], "episode {e}: EV final pose");
        if let Some(ov) = reference.ov_final {
            assert_eq!(pose(&s["ov_final"]), [ov.pose.x_m, ov.pose.y_m, ov.pose.yaw_rad], "episode {e}: OV final pose");
        }
        let expected_outcome = seg_node::convert::outcome_to_msg(Some(reference.result.outcome));
        assert_eq!(end.outcome, expected_outcome);
        g0 += k as i64;
    }

    let sim_log = graph.sim.log_text();
    let lidar_log = graph.others[0].log_text();
    if garbage {
        let cmd_line = format!("sub e2e/{name}/ego/cmd ");
        let dropped = format!("(+{GARBAGE} malformed dropped)");
        assert!(
            sim_log.lines().any(|l| l.contains(&cmd_line) && l.contains(&dropped)),
            "the sim did not report {GARBAGE} malformed ego/cmd payloads:\n{sim_log}"
        );
        let state_line = format!("sub e2e/{name}/ego/state ");
        for p in &graph.others {
            let log = p.log_text();
            let line = log.lines().find(|l| l.contains(&state_line)).unwrap_or_default().to_owned();
            let at = line.find(&state_line).unwrap_or(0);
            let rest = &line[at..];
            let seg = rest.split(", ").next().unwrap_or_default();
            assert!(seg.contains(&dropped), "{}: {seg}\n{log}", p.name);
        }
    } else {
        assert!(!sim_log.contains("malformed dropped"), "{sim_log}");
        assert!(!lidar_log.contains("malformed dropped"), "{lidar_log}");
    }
    node.close();
}

#[test]
fn lockstep_graph_delivers_every_tick_and_equals_the_in_process_rollout() {
    with_timeout(Duration::from_mins(15), || graph_run("equal", false));
}

#[test]
fn garbage_on_ego_cmd_and_ego_state_is_counted_and_dropped_and_results_are_unchanged() {
    with_timeout(Duration::from_mins(15), || graph_run("garbage", true));
}

#[test]
fn a_driver_that_never_answers_is_a_timeout_naming_topic_and_node() {
    with_timeout(Duration::from_mins(5), || {
        let bins = node_binaries().unwrap();
        let dir = temp_dir("nodriver").unwrap();
        let spec = GraphSpec {
            namespace: "e2e/nodriver".into(),
            sim_sets: vec![
                "task_types=[\"i\"]".into(),
                "slots=[15]".into(),
                "lidar=".into(),
                "tick_timeout_s=1.0".into(),
            ],
            epsilon: 0.0,
            with_nodes: false,
        };
        let mut graph = Graph::start(&bins, &spec, &dir).unwrap();
        // A fake ego driver: it announces itself, subscribes, and never answers.
        let mut fake = Node::open("ego_expert", &graph.probe_args(), Shutdown::new()).unwrap();
        let _states = fake.subscriber::<VehicleState>("ego/state").unwrap();
        fake.announce().unwrap();
        let t0 = Instant::now();
        let status = graph.finish(Duration::from_mins(2)).unwrap();
        assert!(!status.success(), "the sim should fail");
        let log = graph.sim.log_text();
        assert!(log.contains("lock-step timeout"), "{log}");
        assert!(log.contains("e2e/nodriver/ego/cmd"), "{log}");
        assert!(log.contains("`ego_expert`"), "{log}");
        assert!(t0.elapsed() < Duration::from_mins(1));
        fake.close();
    });
}

#[test]
fn a_driver_that_never_comes_is_a_readiness_error_naming_it() {
    with_timeout(Duration::from_mins(5), || {
        let bins = node_binaries().unwrap();
        let dir = temp_dir("noready").unwrap();
        let spec = GraphSpec {
            namespace: "e2e/noready".into(),
            sim_sets: vec!["task_types=[\"i\"]".into(), "lidar=".into(), "ready_timeout_s=1.0".into()],
            epsilon: 0.0,
            with_nodes: false,
        };
        let mut graph = Graph::start(&bins, &spec, &dir).unwrap();
        let status = graph.finish(Duration::from_mins(2)).unwrap();
        assert!(!status.success());
        let log = graph.sim.log_text();
        assert!(log.contains("participants not up") && log.contains("ego_expert"), "{log}");
    });
}
