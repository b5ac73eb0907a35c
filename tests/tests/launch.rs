//! The quick check people type — `seg-launch launch/collect.toml --set
//! sim.episodes_per_cell=1 --run-dir DIR` — exits 0, and the MCAP in DIR holds every
//! tick of every episode on every per-tick topic (counts exact, sim-time stamps
//! contiguous), with the same executed actions as the in-process rollout; the recorder
//! announced only after it saw the other nodes' tokens; the sim's summary is in DIR.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_bag::Bag;
use seg_e2e_tests::{Proc, node_binaries, read_run_summary, temp_dir};
use seg_eval::rollout::{RolloutConfig, episode_specs, run_expert_episode};
use seg_msgs::{Clock, ControlCommand, EpisodeEvent, ExpertAction, LaserScan, StepStatus, VehicleState};
use seg_node::Stamped as _;
use seg_world::TaskType;
use std::time::Duration;

const DT_NANOS: i64 = 100_000_000;

#[test]
fn collect_quick_check_records_every_tick_of_every_episode() {
    let bins = node_binaries().unwrap();
    let dir = temp_dir("collect").unwrap();
    let run_dir = dir.join("run");
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let args: Vec<String> = vec![
        repo.join("launch/collect.toml").display().to_string(),
        "--set".into(),
        "sim.episodes_per_cell=1".into(),
        "--run-dir".into(),
        run_dir.display().to_string(),
    ];
    let mut launch = Proc::spawn("seg-launch", &bins.launch, &args, &dir).unwrap();
    let status = launch.wait_timeout(Duration::from_mins(10)).unwrap();
    let log = launch.log_text();
    assert!(status.is_some_and(|s| s.success()), "seg-launch: {status:?}\n{log}");
    // The recorder announced (so the sim started) only after it saw every other token.
    let rec_log = std::fs::read_to_string(run_dir.join("logs/recorder.log")).unwrap();
    let waited = rec_log.find("waiting for these tokens before announcing").expect("the recorder did not wait");
    let announced = rec_log.find("announced").expect("the recorder never announced");
    assert!(waited < announced, "{rec_log}");
    assert!(rec_log[waited..].lines().next().unwrap().contains("ov_expert"), "{rec_log}");

    let bag = Bag::open(run_dir.join("collect.mcap")).unwrap();
    // The recorder strips the namespace: topics are ROS-style `/clock`, `/ego/cmd`, ...
    let key = |s: &str| format!("/{s}");
    let events = bag.read_all::<EpisodeEvent>(&key("episode")).unwrap();
    let clock: Vec<i64> =
        bag.read_all::<Clock>(&key("clock")).unwrap().iter().map(|m| m.msg.clock.as_nanos()).collect();
    let ego_state = bag.read_all::<VehicleState>(&key("ego/state")).unwrap();
    let ov_state = bag.read_all::<VehicleState>(&key("ov/state")).unwrap();
    let scans = bag.read_all::<LaserScan>(&key("ego/scan")).unwrap();
    let ego_cmd = bag.read_all::<ControlCommand>(&key("ego/cmd")).unwrap();
    let ov_cmd = bag.read_all::<ControlCommand>(&key("ov/cmd")).unwrap();
    let ego_expert = bag.read_all::<ExpertAction>(&key("ego/expert")).unwrap();
    let ov_expert = bag.read_all::<ExpertAction>(&key("ov/expert")).unwrap();
    let status = bag.read_all::<StepStatus>(&key("status")).unwrap();

    let mut cfg = RolloutConfig::default();
    cfg.expert.epsilon = 0.2;
    let specs = episode_specs(&TaskType::ALL, &[15, 16], 1, 1);
    let ends: Vec<&EpisodeEvent> = events.iter().map(|m| &m.msg).filter(|e| e.kind == EpisodeEvent::KIND_END).collect();
    assert_eq!(ends.len(), specs.len(), "END events");
    let mut g0 = 0i64;
    for (e, spec) in specs.iter().enumerate() {
        let e32 = u32::try_from(e).unwrap();
        let end = ends.iter().find(|x| x.episode == e32).unwrap();
        let k = i64::from(end.ticks);
        let want: Vec<i64> = (g0..g0 + k).map(|t| t * DT_NANOS).collect();
        let in_ep = |t: &i64| *t >= g0 * DT_NANOS && *t < (g0 + k) * DT_NANOS;
        assert_eq!(clock.iter().copied().filter(in_ep).collect::<Vec<_>>(), want, "episode {e}: clock");
        let st = |v: &[seg_bag::Stamped<VehicleState>]| -> Vec<i64> {
            v.iter().filter(|m| m.msg.episode == e32).map(|m| m.msg.stamp().as_nanos()).collect()
        };
        assert_eq!(st(&ego_state), want, "episode {e}: ego/state");
        assert_eq!(scans.iter().map(|m| m.msg.stamp().as_nanos()).filter(in_ep).collect::<Vec<_>>(), want, "scan");
        let cmds: Vec<&ControlCommand> = ego_cmd.iter().map(|m| &m.msg).filter(|c| c.episode == e32).collect();
        assert_eq!(cmds.iter().map(|c| c.stamp().as_nanos()).collect::<Vec<_>>(), want, "episode {e}: ego/cmd");
        assert_eq!(ego_expert.iter().filter(|m| m.msg.episode == e32).count() as i64, k, "ego/expert");
        assert_eq!(status.iter().filter(|m| m.msg.episode == e32).count() as i64, k, "status");
        let ov_want = if spec.task_type.has_ov() { want.clone() } else { Vec::new() };
        assert_eq!(st(&ov_state), ov_want, "episode {e}: ov/state");
        assert_eq!(ov_cmd.iter().filter(|m| m.msg.episode == e32).count(), ov_want.len(), "ov/cmd");
        assert_eq!(ov_expert.iter().filter(|m| m.msg.episode == e32).count(), ov_want.len(), "ov/expert");

        let reference = run_expert_episode(&cfg, *spec, true).unwrap();
        assert_eq!(reference.ticks.len() as i64, k, "episode {e}: ticks vs in-process");
        for (i, t) in reference.ticks.iter().enumerate() {
            assert_eq!(cmds[i].action(), t.ev_out.executed.to_array(), "episode {e} tick {i}");
        }
        assert_eq!(end.outcome, seg_node::convert::outcome_to_msg(Some(reference.result.outcome)));
        g0 += k;
    }
    // collect.toml's sim wrote its summary into the run directory ({run_dir} in params).
    let summary = read_run_summary(&run_dir.join("summary.json")).unwrap();
    assert_eq!(summary.episodes.len(), specs.len(), "summary episodes");
    assert_eq!(i64::try_from(summary.ticks).unwrap(), g0, "summary ticks vs the END events");
}
