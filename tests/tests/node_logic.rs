//! The reactive nodes' logic without zenoh (issue 16, item 2): the lidar's
//! [`LidarLogic`] and the experts' [`ExpertEpisode`], fed the inputs that
//! `recordings/sample.mcap` holds (a real run of the collect graph: START events, both
//! cars' states, the step status), give the scans and commands recorded beside them,
//! bit for bit (their CDR bytes). The nodes' own lock-step loops only move these values
//! between zenoh and the logic; `tests/graph.rs` checks that part over zenoh.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_bag::Bag;
use seg_expert_node::{ExpertEpisode, ExpertNodeParams, expert_config};
use seg_lidar_node::{LidarLogic, LidarNodeParams};
use seg_msgs::{ControlCommand, EpisodeEvent, ExpertAction, LaserScan, Message, StepStatus, VehicleState, encode};
use seg_node::Stamped;
use seg_world::Agent;
use std::collections::HashMap;

fn sample() -> Bag {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    Bag::open(repo.join("recordings/sample.mcap")).unwrap()
}

/// The messages of `topic`, in recorded order.
fn all<T: Message>(bag: &Bag, topic: &str) -> Vec<T> {
    bag.read_all::<T>(topic).unwrap().into_iter().map(|s| s.msg).collect()
}

/// The messages of `topic` by (episode, tick) of their stamp.
fn by_stamp<T: Message + Stamped>(bag: &Bag, topic: &str) -> HashMap<i64, T> {
    all::<T>(bag, topic).into_iter().map(|m| (m.stamp().as_nanos(), m)).collect()
}

fn starts(bag: &Bag) -> HashMap<u32, EpisodeEvent> {
    all::<EpisodeEvent>(bag, "/episode")
        .into_iter()
        .filter(|e| e.kind == EpisodeEvent::KIND_START)
        .map(|e| (e.episode, e))
        .collect()
}

fn cdr<T: Message>(m: &T) -> Vec<u8> {
    encode(m).unwrap()
}

#[test]
fn lidar_logic_on_recorded_inputs_gives_the_recorded_scans() {
    let bag = sample();
    let logic = LidarLogic::new(&LidarNodeParams::default()).unwrap();
    let starts = starts(&bag);
    let ov = by_stamp::<VehicleState>(&bag, "/ov/state");
    let scans = by_stamp::<LaserScan>(&bag, "/ego/scan");
    let mut envs = HashMap::new();
    let states = all::<VehicleState>(&bag, "/ego/state");
    assert_eq!(states.len(), 1626);
    for s in &states {
        let env = envs.entry(s.episode).or_insert_with(|| seg_node::reactive::env_of(&starts[&s.episode]).unwrap());
        let other = env.ov().is_some().then(|| &ov[&s.stamp().as_nanos()]);
        let ours = logic.scan(env, s, other);
        let recorded = &scans[&s.stamp().as_nanos()];
        assert_eq!(cdr(&ours), cdr(recorded), "episode {} tick {}: scan differs", s.episode, s.tick);
    }
}

#[test]
fn expert_logic_on_recorded_inputs_gives_the_recorded_commands() {
    let bag = sample();
    let starts = starts(&bag);
    let status = by_stamp::<StepStatus>(&bag, "/status");
    let dt_ns = 100_000_000;
    // The collect graph's experts: the EV's with epsilon 0.2, the OV's without noise.
    for (agent, own, other, eps, expert_topic, cmd_topic) in [
        (Agent::Ego, "/ego/state", "/ov/state", 0.2, "/ego/expert", "/ego/cmd"),
        (Agent::Ov, "/ov/state", "/ego/state", 0.0, "/ov/expert", "/ov/cmd"),
    ] {
        let others = by_stamp::<VehicleState>(&bag, other);
        let experts = by_stamp::<ExpertAction>(&bag, expert_topic);
        let cmds = by_stamp::<ControlCommand>(&bag, cmd_topic);
        let mut episodes: HashMap<u32, ExpertEpisode> = HashMap::new();
        let mut answered = 0;
        for s in all::<VehicleState>(&bag, own) {
            let ep = episodes.entry(s.episode).or_insert_with(|| {
                ExpertEpisode::start(
                    agent,
                    &starts[&s.episode],
                    &expert_config(&ExpertNodeParams { epsilon: eps, ..ExpertNodeParams::default() }).unwrap(),
                )
                .unwrap()
            });
            let stamp = s.stamp().as_nanos();
            let parked = if s.tick == 0 {
                false
            } else {
                let st = &status[&(stamp - dt_ns)];
                if agent == Agent::Ego { st.ov_parked } else { st.ev_parked }
            };
            let o = ep.has_other().then(|| &others[&stamp]);
            let input = ep.input(&s, o, parked);
            let (expert, cmd) = ep.answer(&s, &input).unwrap();
            let at = format!("{agent:?} episode {} tick {}", s.episode, s.tick);
            let rec = &experts[&stamp];
            if cdr(&expert) != cdr(rec) {
                let brief = |e: &ExpertAction| {
                    format!(
                        "proposal {:?} expert {:?} executed {:?} noise {} status {} replans {} path of {}",
                        e.proposal,
                        e.expert_action,
                        e.executed,
                        e.noise,
                        e.status,
                        e.replans,
                        e.path.len()
                    )
                };
                panic!("{at}: expert action differs\nours     {}\nrecorded {}", brief(&expert), brief(rec));
            }
            assert!(cdr(&cmd) == cdr(&cmds[&stamp]), "{at}: command differs: {cmd:?}\nrecorded {:?}", cmds[&stamp]);
            answered += 1;
        }
        assert_eq!(answered, cmds.len(), "{agent:?}: every recorded command answered");
    }
}
