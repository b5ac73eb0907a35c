//! The policy node over zenoh on loopback (in-process peers), on a randomly initialised
//! tiny policy: it answers every tick with the in-process driver's command.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_convert::{scenario_to_msg, vehicle_state_to_msg};
use seg_eval::rollout::episode_specs;
use seg_lidar::{Lidar, LidarConfig};
use seg_msgs::{ControlCommand, EpisodeEvent, Header, LaserScan, VehicleState as MsgState};
use seg_node::{CommonArgs, Node, Shutdown, tick_stamp};
use seg_policy::PolicyDriver;
use seg_policy_node::{PolicyNodeParams, run};
use seg_world::{Agent, Env, EnvConfig, Gear, Scenario, TaskType};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("seg-policy-node-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_checkpoint(dir: &Path, name: &str, k: usize, l: usize, seed: i64) -> PathBuf {
    seg_policy::random::tiny_checkpoint(dir, name, k, l, seed).unwrap()
}

/// The policy node answers every tick, with the in-process driver's command for the
/// same observations, and keeps going past garbage on its inputs.
#[test]
fn node_answers_every_tick_like_the_in_process_driver() {
    let dir = temp_dir("node");
    let ck = tiny_checkpoint(&dir, "ck", 4, 360, 3);
    let endpoint = seg_node::free_tcp_endpoint().unwrap();
    let ns = format!("test/policy-node-{}", std::process::id());
    let params = PolicyNodeParams { ckpt: ck.clone(), ..PolicyNodeParams::default() };
    let driver = seg_policy_node::load_driver(&params).unwrap();
    let shutdown = Shutdown::new();
    let node_args = CommonArgs::with_endpoints(&ns, std::slice::from_ref(&endpoint), &[]);
    let node = Node::open("policy", &node_args, shutdown.clone()).unwrap();
    let handle = std::thread::spawn(move || run(&params, driver, node).unwrap());

    let probe_args = CommonArgs::with_endpoints(&ns, &["tcp/127.0.0.1:0".to_owned()], std::slice::from_ref(&endpoint));
    let mut probe = Node::open("probe", &probe_args, Shutdown::new()).unwrap();
    let start = probe.publisher::<EpisodeEvent>("episode").unwrap();
    let states = probe.publisher::<MsgState>("ego/state").unwrap();
    let scans = probe.publisher::<LaserScan>("ego/scan").unwrap();
    let mut cmds = probe.subscriber::<ControlCommand>("ego/cmd").unwrap();
    probe.wait_for_roles(&["policy".to_owned()], Duration::from_mins(1)).unwrap();
    probe.announce().unwrap();
    // Let the node's subscriptions reach the probe before the first message.
    let t0 = std::time::Instant::now();
    while !(states.has_subscribers() && scans.has_subscribers() && start.has_subscribers()) {
        assert!(t0.elapsed() < Duration::from_secs(30), "the node never subscribed");
        std::thread::sleep(Duration::from_millis(20));
    }

    let mut reference = PolicyDriver::load(&ck).unwrap();
    let cfg = EnvConfig::default();
    let lidar = Lidar::new(LidarConfig::default()).unwrap();
    let mut g = 0u64;
    let mut answered = 0usize;
    for (e, spec) in episode_specs(&[TaskType::I, TaskType::Ii], &[15], 1, 5).iter().enumerate() {
        let e = u32::try_from(e).unwrap();
        let scenario = Scenario::generate(&cfg, spec.seed, spec.task_type, spec.slot).unwrap();
        let mut env = Env::with_scenario(cfg.clone(), &scenario).unwrap();
        reference.start_episode(env.ev_target());
        start
            .put(&EpisodeEvent {
                header: Header::new(tick_stamp(g, 100_000_000), "map"),
                episode: e,
                kind: EpisodeEvent::KIND_START,
                scenario: scenario_to_msg(&scenario),
                ..EpisodeEvent::default()
            })
            .unwrap();
        for k in 0..40u32 {
            if env.done() {
                break;
            }
            let stamp = tick_stamp(g, 100_000_000);
            let scan = seg_eval::scene::scan_env(&lidar, &env);
            let ev = *env.ev();
            if k == 5 {
                // Garbage on both inputs: counted and dropped, the node goes on.
                states.put_bytes(vec![0xde, 0xad]).unwrap();
                scans.put_bytes(Vec::new()).unwrap();
            }
            states.put(&vehicle_state_to_msg(&ev, Agent::Ego, Header::new(stamp, "map"), e, k, Gear::Forward)).unwrap();
            scans.put(&scan.to_msg(Header::new(stamp, "ego"), 0.1)).unwrap();
            let want = reference.act(&scan, &ev).unwrap();
            let got = cmds.recv_timeout(Duration::from_secs(30)).unwrap().expect("no ego/cmd for a tick");
            assert_eq!((got.episode, got.tick), (e, k));
            assert_eq!(seg_node::Stamped::stamp(&got), stamp);
            assert_eq!(got.grid_index, want.index, "episode {e} tick {k}");
            assert_eq!([got.accel, got.steer, got.gear], want.action.to_array(), "episode {e} tick {k}");
            assert_eq!(got.source, ControlCommand::SOURCE_POLICY);
            let ov_action = env.ov().map(|_| seg_world::Action::new(0.0, 0.0, 1.0));
            env.step(want.action, ov_action);
            answered += 1;
            g += 1;
        }
    }
    assert!(answered >= 60, "only {answered} ticks");
    shutdown.trigger();
    let stats = handle.join().unwrap();
    assert_eq!(stats.commands as usize, answered);
    assert_eq!(stats.inference.ticks, answered);
    assert!(stats.inference.p50_us > 0.0);
}
