//! The policy driver, its checkpoint errors, the in-process evaluation, and the policy
//! node over zenoh on loopback (in-process), on randomly initialised tiny policies.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_lidar::{Lidar, LidarConfig};
use seg_msgs::{ControlCommand, EpisodeEvent, Header, LaserScan, VehicleState as MsgState};
use seg_nets::checkpoint::{self, CHECKPOINT_FORMAT, CheckpointMeta};
use seg_nets::{Actor, Encoder, NetConfig, Normaliser, Part, PolicyHead};
use seg_node::convert::{scenario_to_msg, vehicle_state_to_msg};
use seg_node::{CommonArgs, Node, Shutdown, tick_stamp};
use seg_policy::eval::{EvalOptions, Split, compare_runs, evaluate, table};
use seg_policy::node::{PolicyNodeParams, run};
use seg_policy::random::write_random_checkpoint;
use seg_policy::{PolicyDriver, resolve_checkpoint};
use seg_sim::rollout::episode_specs;
use seg_world::{Agent, Env, EnvConfig, Gear, Scenario, TaskType};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tch::Device;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("seg-policy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_checkpoint(dir: &Path, name: &str, k: usize, l: usize, seed: i64) -> PathBuf {
    let path = dir.join(format!("{name}.safetensors"));
    write_random_checkpoint(&path, &NetConfig::tiny(k, l), seed, "random", 80.0).unwrap();
    path
}

#[test]
fn checkpoint_errors_name_the_path_and_what_is_wrong() {
    let dir = temp_dir("errors");
    // Missing file, and a folder without a checkpoint.
    let missing = dir.join("nope.safetensors");
    let e = format!("{:#}", PolicyDriver::load(&missing).unwrap_err());
    assert!(e.contains("nope.safetensors") && e.contains("does not exist"), "{e}");
    let e = format!("{:#}", PolicyDriver::load(&dir).unwrap_err());
    assert!(e.contains(&dir.display().to_string()) && e.contains("checkpoint.safetensors"), "{e}");
    // Wrong L (the lidar's; the checkpoint's K is taken as it is: see
    // `the_driver_stacks_the_checkpoints_k`).
    let l90 = tiny_checkpoint(&dir, "l90", 4, 90, 1);
    let e = format!("{:#}", PolicyDriver::load(&l90).unwrap_err());
    assert!(e.contains("l90.safetensors") && e.contains('L') && e.contains("90") && e.contains("360"), "{e}");
    // Wrong architecture: the metadata says d_model 16, the tensors are of d_model 32.
    let stored = NetConfig { d_model: 32, ..NetConfig::tiny(4, 360) };
    let claimed = NetConfig::tiny(4, 360);
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &stored)).unwrap();
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &stored, PolicyHead::Deterministic))).unwrap();
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        algorithm: "test".into(),
        policy: PolicyHead::Deterministic,
        net: claimed,
        critics: 0,
        normaliser: Normaliser::fixed(360, 80.0),
        parts: vec!["encoder".into(), "actor".into()],
        steps: 0,
        dataset: None,
        git_revision: "unknown".into(),
        config: serde_json::json!({}),
        executor: seg_world::Executor::Nearest,
    };
    let arch = dir.join("arch.safetensors");
    checkpoint::save(&arch, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs)]).unwrap();
    let e = format!("{:#}", PolicyDriver::load(&arch).unwrap_err());
    assert!(e.contains("arch.safetensors") && e.contains("shape"), "{e}");
    // Not a checkpoint at all.
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not a safetensors file").unwrap();
    let e = format!("{:#}", PolicyDriver::load(&junk).unwrap_err());
    assert!(e.contains("junk.safetensors"), "{e}");
    // A run folder resolves to its checkpoint.safetensors.
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let ck = tiny_checkpoint(&run, "checkpoint", 4, 360, 1);
    assert_eq!(resolve_checkpoint(&run).unwrap(), ck);
    assert!(PolicyDriver::load(&run).is_ok());
}

/// The driver stacks as many scans as the checkpoint was trained on: a K = 3 and a
/// K = 8 checkpoint both load, and their observations hold K scans, the first tick's
/// scan repeated (padding), then the newest last.
#[test]
fn the_driver_stacks_the_checkpoints_k() {
    let dir = temp_dir("k");
    let cfg = EnvConfig::default();
    let scenario = Scenario::generate(&cfg, 3, TaskType::I, 15).unwrap();
    let env = Env::with_scenario(cfg, &scenario).unwrap();
    let lidar = Lidar::new(LidarConfig::default()).unwrap();
    let scan0 = seg_sim::scene::scan_env(&lidar, &env);
    let ego = *env.ev();
    let mut scan1 = scan0.clone();
    for r in &mut scan1.ranges_m {
        *r = (*r * 0.5).max(scan1.range_min_m);
    }
    for k in [3usize, 8] {
        let ck = tiny_checkpoint(&dir, &format!("k{k}"), k, 360, 1);
        let mut d = PolicyDriver::load(&ck).unwrap();
        assert_eq!(d.policy().k(), k);
        d.start_episode(env.ev_target());
        d.act(&scan0, &ego).unwrap();
        let o = d.observation();
        assert_eq!((o.k, o.beams, o.scans.len()), (k, 360, k * 360), "K = {k}");
        assert!(o.scans.chunks(360).all(|c| c == &scan0.ranges_m[..]), "K = {k}: the first tick pads");
        d.act(&scan1, &ego).unwrap();
        let o = d.observation();
        assert_eq!(&o.scans[(k - 1) * 360..], &scan1.ranges_m[..], "K = {k}: the newest scan is last");
        assert!(o.scans[..(k - 1) * 360].chunks(360).all(|c| c == &scan0.ranges_m[..]), "K = {k}: older ones");
    }
}

#[test]
fn evaluation_is_deterministic_whatever_the_thread_count() {
    let dir = temp_dir("eval");
    let ck = tiny_checkpoint(&dir, "ck", 4, 360, 7);
    let opts = EvalOptions {
        types: vec![TaskType::I, TaskType::Iii],
        split: Split::All,
        episodes_per_cell: 1,
        jobs: 1,
        ..EvalOptions::default()
    };
    let a = evaluate(&ck, &opts, &|_, _| {}).unwrap();
    let b = evaluate(&ck, &EvalOptions { jobs: 2, ..opts.clone() }, &|_, _| {}).unwrap();
    compare_runs(&a.episodes, &b.episodes).unwrap();
    assert_eq!(a.episodes.len(), 2 * 4);
    assert_eq!(a.method, "random");
    // Every tick was timed, and every episode ran its ticks with one action each.
    let ticks: u32 = a.episodes.iter().map(|e| e.ticks).sum();
    assert_eq!(a.times.count(), ticks as usize);
    for e in &a.episodes {
        assert_eq!(e.ev_actions.len(), e.ticks as usize);
        assert!(e.ticks > 0);
    }
    // The episodes are the spec list's, and the tables count them by split and type.
    let specs = opts.specs();
    for (e, s) in a.episodes.iter().zip(&specs) {
        assert_eq!((e.task_type, e.slot, e.index, e.seed), (s.task_type, s.slot, s.index, s.seed));
    }
    let tables = a.tables(&opts.types, opts.split);
    assert_eq!(tables.len(), 2);
    assert_eq!((tables[0].split.as_str(), tables[1].split.as_str()), ("15,16", "11,12"));
    for t in &tables {
        assert_eq!(t.rows.len(), 2);
        for r in &t.rows {
            let m = &r.metrics;
            assert_eq!(m.episodes, 2);
            assert!((m.tsr + m.tfr + m.cr + m.tr - 1.0).abs() < 1e-12, "{m:?}");
        }
    }
    // A different policy drives differently.
    let other = tiny_checkpoint(&dir, "other", 4, 360, 8);
    let c = evaluate(&other, &opts, &|_, _| {}).unwrap();
    assert!(compare_runs(&a.episodes, &c.episodes).is_err(), "two random policies gave the same episodes");
    let t = table("x", &[TaskType::I], &[15], &a.episodes);
    assert_eq!(t.rows[0].metrics.episodes, 1);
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
    let driver = seg_policy::node::load_driver(&params).unwrap();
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
            let scan = seg_sim::scene::scan_env(&lidar, &env);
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
