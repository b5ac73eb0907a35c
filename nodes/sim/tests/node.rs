//! The sim node in-process on loopback, driven by the test (no other processes): the
//! free-running (realtime) mode steps without waiting for anyone and applies the latest
//! command, holding it; the `world/map` queryable answers the running episode's scenario
//! (and an error before the first episode). Each test runs under a hard timeout.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_msgs::{ControlCommand, EpisodeEvent, Header, VehicleState};
use seg_node::convert::scenario_to_msg;
use seg_node::{CommonArgs, Node, Shutdown, free_tcp_endpoint};
use seg_sim::node::{RunSummary, SimMode, SimParams};
use seg_sim::rollout::episode_specs;
use seg_world::{EnvConfig, Scenario, TaskType};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Runs `f` on a thread and fails the test if it takes longer than `limit`.
fn with_timeout<F: FnOnce() + Send + 'static>(limit: Duration, f: F) {
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        f();
        let _ = tx.send(());
    });
    match rx.recv_timeout(limit) {
        Ok(()) => handle.join().unwrap(),
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
            if let Err(p) = handle.join() {
                std::panic::resume_unwind(p);
            }
        }
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => panic!("test exceeded its hard timeout of {limit:?}"),
    }
}

/// Realtime sim params: one type i episode at S15, no lidar, no recorder; the test's
/// node is the ego driver (`driver`).
fn realtime_params(rate: f64) -> SimParams {
    SimParams {
        task_types: vec![TaskType::I],
        slots: vec![15],
        episodes_per_cell: 1,
        seed: 3,
        mode: SimMode::Realtime,
        realtime_rate: rate,
        lidar: String::new(),
        ego_driver: "driver".to_owned(),
        recorder: String::new(),
        wait_for_expert: false,
        ready_timeout_s: 30.0,
        ..SimParams::default()
    }
}

/// Starts the sim node on a thread (listening on a free port); returns the endpoint and
/// the join handle.
fn start_sim(
    ns: &str,
    params: SimParams,
) -> (String, std::thread::JoinHandle<Result<RunSummary, seg_node::NodeError>>) {
    let ep = free_tcp_endpoint().unwrap();
    let sim =
        Node::open("sim", &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), Shutdown::new()).unwrap();
    let handle = std::thread::spawn(move || seg_sim::node::run(&params, sim));
    (ep, handle)
}

fn driver_node(ns: &str, sim_ep: &str) -> Node {
    Node::open(
        "driver",
        &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[sim_ep.to_owned()]),
        Shutdown::new(),
    )
    .unwrap()
}

/// The command the test's driver answers every state with: brake, wheels a quarter left.
fn brake_left(state: &VehicleState) -> ControlCommand {
    ControlCommand {
        header: Header::new(state.header.stamp, "map"),
        episode: state.episode,
        tick: state.tick,
        agent: ControlCommand::AGENT_EGO,
        accel: -1.0,
        steer: 0.25,
        gear: 1.0,
        grid_index: ControlCommand::GRID_INDEX_NONE,
        source: ControlCommand::SOURCE_OTHER,
    }
}

#[test]
fn realtime_mode_steps_on_its_own_and_holds_the_latest_command() {
    with_timeout(Duration::from_mins(2), || {
        let ns = "simtest/realtime";
        // 50x real time: 2 ms per 0.1 s tick; the parked car times out after 45 s (450 ticks).
        let rate = 50.0;
        let (ep, sim) = start_sim(ns, realtime_params(rate));
        let mut node = driver_node(ns, &ep);
        let mut states = node.subscriber::<VehicleState>("ego/state").unwrap();
        let cmds = node.publisher::<ControlCommand>("ego/cmd").unwrap();
        node.wait_for_roles(&["sim".into()], Duration::from_secs(20)).unwrap();
        node.announce().unwrap();
        // Answer only every 10th state (from tick 20 on): the sim must not wait for the
        // others, and must hold the last command in between.
        let mut answered = 0u32;
        while !sim.is_finished() {
            if let Some(s) = states.recv_timeout(Duration::from_millis(20)).unwrap()
                && s.tick >= 20
                && s.tick % 10 == 0
            {
                cmds.put(&brake_left(&s)).unwrap();
                answered += 1;
            }
        }
        let summary = sim.join().unwrap().unwrap();
        node.close();
        assert_eq!(summary.episodes.len(), 1);
        let ep0 = &summary.episodes[0];
        assert_eq!(ep0.outcome, "timeout", "{ep0:?}");
        let dt = EnvConfig::default().dt_s;
        assert_eq!(u64::from(ep0.ticks), summary.ticks);
        assert_eq!(ep0.ev_actions.len(), ep0.ticks as usize);
        assert!(answered > 0, "the driver answered no state");
        // Paced: the sim sleeps until each tick's time, so it is never faster than `rate`.
        let min_wall = f64::from(ep0.ticks - 1) * dt / rate;
        assert!(
            summary.wall_s >= min_wall,
            "{} ticks in {:.3} s, faster than {rate}x real time",
            ep0.ticks,
            summary.wall_s
        );
        // Zero action until the first command arrives, then the command, held: never zero
        // again although only every 10th state was answered.
        let zero = [0.0, 0.0, 0.0];
        let cmd = [-1.0, 0.25, 1.0];
        let first = ep0.ev_actions.iter().position(|a| *a == cmd).expect("the driver's command was never applied");
        assert!(first >= 20, "a command was applied before the first one was sent (tick {first})");
        assert!(ep0.ev_actions[..first].iter().all(|a| *a == zero), "{:?}", &ep0.ev_actions[..first]);
        assert!(ep0.ev_actions[first..].iter().all(|a| *a == cmd), "the command was not held");
    });
}

#[test]
fn realtime_mode_runs_without_any_command() {
    with_timeout(Duration::from_mins(2), || {
        let ns = "simtest/silent";
        let (ep, sim) = start_sim(ns, realtime_params(100.0));
        let mut node = driver_node(ns, &ep);
        let mut events = node.subscriber::<EpisodeEvent>("episode").unwrap();
        node.wait_for_roles(&["sim".into()], Duration::from_secs(20)).unwrap();
        node.announce().unwrap();
        // A lock-step sim would end with a timeout error naming `ego/cmd`; this one runs on.
        let summary = sim.join().unwrap().unwrap();
        let ep0 = &summary.episodes[0];
        assert_eq!(ep0.outcome, "timeout");
        assert!(ep0.ev_actions.iter().all(|a| *a == [0.0, 0.0, 0.0]));
        let start = events.recv_timeout(Duration::from_secs(10)).unwrap().expect("no START");
        let end = events.recv_timeout(Duration::from_secs(10)).unwrap().expect("no END");
        assert_eq!((start.kind, end.kind), (EpisodeEvent::KIND_START, EpisodeEvent::KIND_END));
        assert_eq!(end.ticks, ep0.ticks);
        node.close();
    });
}

/// `world/map` replies: the CDR scenario bytes, or the error text.
fn query_map(node: &Node) -> Vec<Result<Vec<u8>, String>> {
    let key = node.key("world/map");
    let replies = node.session().unwrap().get(key).timeout(Duration::from_secs(5)).wait().unwrap();
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        out.push(match reply.result() {
            Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
            Err(err) => {
                Err(err.payload().try_to_string().map_or_else(|_| "<binary>".to_owned(), std::borrow::Cow::into_owned))
            }
        });
    }
    out
}

#[test]
fn world_map_answers_the_running_episodes_scenario() {
    with_timeout(Duration::from_mins(2), || {
        let ns = "simtest/map";
        // Two episodes (types i and ii) at 10x real time: long enough to query each.
        let params = SimParams {
            task_types: vec![TaskType::I, TaskType::Ii],
            ov_driver: "driver".to_owned(),
            ..realtime_params(10.0)
        };
        let specs = episode_specs(&params.task_types, &params.slots, 1, params.seed);
        let (ep, sim) = start_sim(ns, params);
        let mut node = driver_node(ns, &ep);
        let mut states = node.subscriber::<VehicleState>("ego/state").unwrap();
        let mut events = node.subscriber::<EpisodeEvent>("episode").unwrap();
        node.wait_for_roles(&["sim".into()], Duration::from_secs(20)).unwrap();
        // Before the first episode (the sim waits for `driver`): an error reply.
        let before = query_map(&node);
        assert_eq!(before.len(), 1, "{before:?}");
        let err = before[0].as_ref().unwrap_err();
        assert!(err.contains("no episode running"), "{err}");
        node.announce().unwrap();

        let cfg = EnvConfig::default();
        let mut seen = Vec::new();
        for (e, spec) in specs.iter().enumerate() {
            // Wait for a state of episode e, then ask for the map.
            loop {
                let s = states.recv_timeout(Duration::from_secs(20)).unwrap().expect("no ego/state");
                if s.episode as usize == e && s.tick >= 2 {
                    break;
                }
            }
            let replies = query_map(&node);
            assert_eq!(replies.len(), 1, "{replies:?}");
            let bytes = replies[0].clone().unwrap();
            let got: seg_msgs::Scenario = seg_msgs::decode(&bytes).unwrap();
            let want = scenario_to_msg(&Scenario::generate(&cfg, spec.seed, spec.task_type, spec.slot).unwrap());
            assert_eq!(got, want, "episode {e}");
            seen.push(got);
        }
        assert_ne!(seen[0], seen[1]);
        let summary = sim.join().unwrap().unwrap();
        assert_eq!(summary.episodes.len(), 2);
        // The same scenario as the START event's.
        let mut starts = Vec::new();
        let t0 = Instant::now();
        while starts.len() < 2 && t0.elapsed() < Duration::from_secs(10) {
            if let Some(ev) = events.recv_timeout(Duration::from_millis(200)).unwrap()
                && ev.kind == EpisodeEvent::KIND_START
            {
                starts.push(ev.scenario);
            }
        }
        assert_eq!(starts, seen);
        node.close();
    });
}
