//! In-process peers on loopback (OS-chosen ports, multicast off), each test under a hard
//! timeout: typed round trip, garbage dropped and counted, lock-step timeout error,
//! readiness error, recorder acknowledgement.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_msgs::{ControlCommand, Header, Time};
use seg_node::testing::with_timeout;
use seg_node::{AckServer, CommonArgs, Gather, Node, NodeError, Shutdown, free_tcp_endpoint, wait_for_ack};
use std::time::{Duration, Instant};

/// Two nodes: `a` listens on a free port, `b` connects to it.
fn pair(ns: &str, role_a: &str, role_b: &str) -> (Node, Node) {
    let ep = free_tcp_endpoint().unwrap();
    let a =
        Node::open(role_a, &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), Shutdown::new()).unwrap();
    let b = Node::open(role_b, &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), Shutdown::new())
        .unwrap();
    (a, b)
}

fn cmd(tick: u32, accel: f64) -> ControlCommand {
    ControlCommand {
        header: Header::new(Time::of_tick(u64::from(tick), 100_000_000), "map"),
        episode: 0,
        tick,
        agent: ControlCommand::AGENT_EGO,
        accel,
        steer: -0.25,
        gear: 1.0,
        grid_index: ControlCommand::GRID_INDEX_NONE,
        source: ControlCommand::SOURCE_EXPERT,
    }
}

#[test]
fn typed_message_round_trips() {
    with_timeout(Duration::from_secs(30), || {
        let (a, mut b) = pair("test/rt", "sender", "receiver");
        let mut sub = b.subscriber::<ControlCommand>("ego/cmd").unwrap();
        b.announce().unwrap();
        a.wait_for_roles(&["receiver".into()], Duration::from_secs(10)).unwrap();
        let publ = a.publisher::<ControlCommand>("ego/cmd").unwrap();
        assert_eq!(publ.topic(), "test/rt/ego/cmd");
        let sent = cmd(3, 0.5);
        publ.put(&sent).unwrap();
        let got = sub.recv_timeout(Duration::from_secs(10)).unwrap().expect("no message");
        assert_eq!(got, sent);
        assert_eq!(sub.stats().ok(), 1);
        assert_eq!(sub.stats().malformed(), 0);
        a.close();
        b.close();
    });
}

#[test]
fn garbage_is_counted_and_dropped_and_later_messages_still_arrive() {
    with_timeout(Duration::from_secs(30), || {
        let (a, mut b) = pair("test/garbage", "sender", "receiver");
        let mut sub = b.subscriber::<ControlCommand>("ego/cmd").unwrap();
        b.announce().unwrap();
        a.wait_for_roles(&["receiver".into()], Duration::from_secs(10)).unwrap();
        let publ = a.publisher::<ControlCommand>("ego/cmd").unwrap();
        let garbage: Vec<Vec<u8>> = vec![vec![], vec![0xff; 3], b"not cdr at all".to_vec(), vec![0, 1, 0, 0, 9]];
        for g in &garbage {
            publ.put_bytes(g.clone()).unwrap();
        }
        let good = cmd(1, -1.0);
        publ.put(&good).unwrap();
        let got = sub.recv_timeout(Duration::from_secs(10)).unwrap().expect("the good message after the garbage");
        assert_eq!(got, good);
        assert_eq!(sub.stats().malformed(), garbage.len() as u64);
        assert!(b.summary().contains("malformed"), "{}", b.summary());
        a.close();
        b.close();
    });
}

/// A driver node `a` publishing `ego/cmd` and a sim node `b` subscribed to it, linked
/// (the subscription has reached the publisher's side).
fn cmd_link(ns: &str) -> (Node, Node, seg_node::Publisher<ControlCommand>, seg_node::Subscriber<ControlCommand>) {
    let (mut a, b) = pair(ns, "driver", "sim");
    let publ = a.publisher::<ControlCommand>("ego/cmd").unwrap();
    a.announce().unwrap();
    let sub = b.subscriber::<ControlCommand>("ego/cmd").unwrap();
    b.wait_for_roles(&["driver".into()], Duration::from_secs(10)).unwrap();
    let t0 = Instant::now();
    while !publ.has_subscribers() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(5));
    }
    (a, b, publ, sub)
}

#[test]
fn gather_takes_the_right_tick_and_times_out_naming_topic_and_producer() {
    with_timeout(Duration::from_secs(30), || {
        let (a, b, publ, mut sub) = cmd_link("test/gather");
        // A stale tick 0, then tick 2 (early), then tick 1.
        for t in [0, 2, 1] {
            publ.put(&cmd(t, f64::from(t))).unwrap();
        }
        let stamp = |t: u64| Time::of_tick(t, 100_000_000);
        std::thread::sleep(Duration::from_millis(100));
        let g = Gather::new(stamp(1), Duration::from_secs(5), "tick 1 of episode 0");
        assert_eq!(g.take(&mut sub, "driver").unwrap().tick, 1);
        let g = Gather::new(stamp(2), Duration::from_secs(5), "tick 2 of episode 0");
        assert_eq!(g.take(&mut sub, "driver").unwrap().tick, 2);
        assert_eq!(sub.stats().stale(), 1);
        let g = Gather::new(stamp(3), Duration::from_millis(200), "tick 3 of episode 0");
        let err = g.take(&mut sub, "expert-ego").unwrap_err();
        assert!(matches!(err, NodeError::Timeout { .. }), "{err}");
        let text = err.to_string();
        assert!(
            text.contains("test/gather/ego/cmd") && text.contains("expert-ego") && text.contains("tick 3"),
            "{text}"
        );
        a.close();
        b.close();
    });
}

/// A gather waiting on a peer that never answers (a killed lidar) ends with
/// `NodeError::Shutdown` once the node's shutdown token is triggered, not at its 60 s
/// deadline (the hard timeout of 30 s would fail the test first); a message that had
/// come is still taken after the shutdown.
#[test]
fn a_gather_on_a_silent_peer_ends_at_the_nodes_shutdown() {
    with_timeout(Duration::from_secs(30), || {
        let (a, b, publ, mut sub) = cmd_link("test/gather-stop");
        publ.put(&cmd(1, 0.5)).unwrap();
        publ.put(&cmd(3, 0.5)).unwrap();
        let stamp = |t: u64| Time::of_tick(t, 100_000_000);
        let g = Gather::new(stamp(1), Duration::from_mins(1), "tick 1 of episode 0");
        assert_eq!(g.take(&mut sub, "driver").unwrap().tick, 1);
        let trigger = b.shutdown().clone();
        let stopper = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(200));
            trigger.trigger();
        });
        let started = Instant::now();
        let g = Gather::new(stamp(2), Duration::from_mins(1), "tick 2 of episode 0");
        let err = g.take(&mut sub, "driver").unwrap_err();
        let waited = started.elapsed();
        stopper.join().unwrap();
        assert!(matches!(err, NodeError::Shutdown), "{err}");
        assert!(waited >= Duration::from_millis(200), "ended before the shutdown: {waited:?}");
        let g = Gather::new(stamp(3), Duration::from_mins(1), "tick 3 of episode 0");
        assert_eq!(g.take(&mut sub, "driver").unwrap().tick, 3);
        a.close();
        b.close();
    });
}

#[test]
fn missing_participant_is_named() {
    with_timeout(Duration::from_secs(30), || {
        let (mut a, b) = pair("test/ready", "lidar", "sim");
        a.announce().unwrap();
        let err = b.wait_for_roles(&["lidar".into(), "expert-ov".into()], Duration::from_millis(500)).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("expert-ov") && !text.contains("\"lidar\""), "{text}");
        a.close();
        b.close();
    });
}

#[test]
fn recorder_ack_is_seen_by_the_sim() {
    with_timeout(Duration::from_secs(30), || {
        let (mut rec, sim) = pair("test/ack", "recorder", "sim");
        let ack = AckServer::declare(&rec).unwrap();
        rec.announce().unwrap();
        sim.wait_for_roles(&["recorder".into()], Duration::from_secs(10)).unwrap();
        let err = wait_for_ack(&sim, 0, Duration::from_millis(300)).unwrap_err().to_string();
        assert!(err.contains("recorder/ack"), "{err}");
        ack.set_written(0);
        ack.set_written(2);
        wait_for_ack(&sim, 2, Duration::from_secs(5)).unwrap();
        rec.close();
        sim.close();
    });
}

#[test]
fn remaps_and_keys() {
    let session_args = CommonArgs::with_endpoints("seg/w3", &["tcp/127.0.0.1:0".into()], &[]);
    let node = Node::with_session(
        "x",
        "seg/w3",
        zenoh::Wait::wait(zenoh::open(session_args.zenoh_config().unwrap())).unwrap(),
        seg_node::parse_remaps(&["ego/cmd=ego/cmd_raw".into(), "clock=/global/clock".into()]).unwrap(),
        Shutdown::new(),
    );
    assert_eq!(node.key("ego/state"), "seg/w3/ego/state");
    assert_eq!(node.key("seg/w3/ego/state"), "seg/w3/ego/state");
    assert_eq!(node.key("ego/cmd"), "seg/w3/ego/cmd_raw");
    assert_eq!(node.key("clock"), "global/clock");
    assert_eq!(node.alive_key("sim"), "seg/w3/alive/sim");
    assert!(seg_node::parse_remaps(&["nope".into()]).is_err());
    node.close();
}

#[test]
fn announce_after_holds_the_token_until_the_named_roles_are_up() {
    with_timeout(Duration::from_mins(1), || {
        // The recorder listens; lidar and an observer (the sim) connect to it.
        let ns = "test/after";
        let ep = free_tcp_endpoint().unwrap();
        let rec_args = CommonArgs {
            announce_after: vec!["lidar".into(), "sim".into()],
            ..CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[])
        };
        let mut rec = Node::open("recorder", &rec_args, Shutdown::new()).unwrap();
        let connect = |role: &str| {
            Node::open(
                role,
                &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], std::slice::from_ref(&ep)),
                Shutdown::new(),
            )
            .unwrap()
        };
        let mut sim = connect("sim");
        let mut lidar = connect("lidar");
        let presence = sim.presence().unwrap();
        sim.announce().unwrap();
        let announcing = std::thread::spawn(move || {
            let r = rec.announce();
            (r, rec)
        });
        // The recorder sees `sim` but not `lidar`: its token must not be up, however long
        // we look.
        sim.wait_for_roles(&["sim".into()], Duration::from_secs(10)).unwrap();
        std::thread::sleep(Duration::from_millis(500));
        assert!(!presence.is_alive("recorder"), "the recorder announced before lidar was up");
        assert!(!announcing.is_finished());
        lidar.announce().unwrap();
        let (r, rec) = announcing.join().unwrap();
        r.unwrap();
        sim.wait_for_roles(&["recorder".into()], Duration::from_secs(10)).unwrap();
        rec.close();
        lidar.close();
        sim.close();
    });
}

#[test]
fn announce_after_a_role_that_never_comes_is_a_readiness_error_naming_it() {
    with_timeout(Duration::from_secs(30), || {
        let args = CommonArgs {
            announce_after: vec!["nobody".into()],
            announce_timeout_s: Some(0.3),
            ..CommonArgs::with_endpoints("test/after-none", &["tcp/127.0.0.1:0".into()], &[])
        };
        let mut rec = Node::open("recorder", &args, Shutdown::new()).unwrap();
        let err = rec.announce().unwrap_err();
        assert!(matches!(err, NodeError::NotReadyToAnnounce { .. }), "{err:?}");
        let text = err.to_string();
        assert!(text.contains("nobody") && text.contains("not announcing `recorder`"), "{text}");
        rec.close();
    });
}

#[test]
fn nice_lowers_the_priority_of_the_node_thread_and_rejects_bad_values() {
    // On its own thread: Linux keeps the nice value per thread, and it cannot be raised back.
    std::thread::spawn(|| {
        let before = rustix::process::getpriority_process(None).unwrap();
        let bad = CommonArgs { nice: Some(25), ..CommonArgs::with_endpoints("test/nice", &[], &[]) };
        let err = Node::open("observer", &bad, Shutdown::new()).unwrap_err();
        assert!(err.to_string().contains("--nice 25"), "{err}");
        assert_eq!(rustix::process::getpriority_process(None).unwrap(), before, "a rejected value changes nothing");
        let n = (before + 7).min(19);
        let args =
            CommonArgs { nice: Some(n), ..CommonArgs::with_endpoints("test/nice", &["tcp/127.0.0.1:0".into()], &[]) };
        let node = Node::open("observer", &args, Shutdown::new()).unwrap();
        assert_eq!(rustix::process::getpriority_process(None).unwrap(), n);
        // A thread started afterwards inherits it.
        let child = std::thread::spawn(|| rustix::process::getpriority_process(None).unwrap()).join().unwrap();
        assert_eq!(child, n);
        node.close();
    })
    .join()
    .unwrap();
}

#[test]
fn raw_subscriber_many_hears_its_keys_only_in_one_queue() {
    with_timeout(Duration::from_secs(30), || {
        let (a, mut b) = pair("test/many", "sender", "receiver");
        let keys = ["test/many/ego/cmd".to_owned(), "test/many/ov/cmd".to_owned()];
        let sub = b.raw_subscriber_many(&keys).unwrap();
        assert_eq!(sub.key(), "test/many/ego/cmd, test/many/ov/cmd");
        b.announce().unwrap();
        a.wait_for_roles(&["receiver".into()], Duration::from_secs(10)).unwrap();
        let ego = a.publisher::<ControlCommand>("ego/cmd").unwrap();
        let ov = a.publisher::<ControlCommand>("ov/cmd").unwrap();
        let other = a.publisher::<ControlCommand>("clock").unwrap();
        for tick in 0..5 {
            ego.put(&cmd(tick, 0.1)).unwrap();
            other.put(&cmd(tick, 0.2)).unwrap();
            ov.put(&cmd(tick, 0.3)).unwrap();
        }
        let mut got = Vec::new();
        while got.len() < 10 {
            let s = sub.recv_timeout(Duration::from_secs(10)).unwrap().expect("a sample of the two keys");
            got.push(s);
        }
        // Nothing from the third key, even after a while.
        assert!(sub.recv_timeout(Duration::from_millis(300)).unwrap().is_none());
        let keys_got: Vec<&str> = got.iter().map(|s| s.key.as_str()).collect();
        assert_eq!(keys_got.iter().filter(|k| **k == "test/many/ego/cmd").count(), 5, "{keys_got:?}");
        assert_eq!(keys_got.iter().filter(|k| **k == "test/many/ov/cmd").count(), 5, "{keys_got:?}");
        // Per key, in publication order.
        let ego_ticks: Vec<u32> = got
            .iter()
            .filter(|s| s.key.ends_with("ego/cmd"))
            .map(|s| seg_msgs::decode::<ControlCommand>(&s.payload).unwrap().tick)
            .collect();
        assert_eq!(ego_ticks, vec![0, 1, 2, 3, 4]);
        a.close();
        b.close();
    });
}

fn ego_state(episode: u32, tick: u32) -> seg_msgs::VehicleState {
    seg_msgs::VehicleState {
        header: Header::new(Time::of_tick(u64::from(tick), 100_000_000), "map"),
        episode,
        tick,
        agent: seg_msgs::VehicleState::AGENT_EGO,
        pose: seg_msgs::Pose2D { x: 1.0, y: 2.0, theta: 0.5 },
        speed_mps: 0.0,
        accel_mps2: 0.0,
        steer_rad: 0.0,
        gear: seg_msgs::VehicleState::GEAR_FORWARD,
    }
}

/// A "sim" node and a "follower" node (whose shutdown token is `stop`) connected on
/// loopback in namespace `ns`.
fn sim_and_follower(ns: &str, stop: &Shutdown) -> (Node, Node) {
    let ep = free_tcp_endpoint().unwrap();
    let a =
        Node::open("sim", &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), Shutdown::new()).unwrap();
    let b = Node::open("follower", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), stop.clone())
        .unwrap();
    (a, b)
}

/// `b` announced (after its subscribers are declared), once `a` sees it.
fn announced(a: &Node, mut b: Node) -> Node {
    b.announce().unwrap();
    a.wait_for_roles(&["follower".into()], Duration::from_secs(10)).unwrap();
    b
}

/// A test handler: records every START and tick (with its inputs' ticks), wants the OV's
/// state of the same stamp from tick 1 on, and triggers `stop` after `stop_after` ticks.
struct Recorder {
    ov: seg_node::InputId,
    starts: Vec<u32>,
    ticks: Vec<(u32, u32, u32, Vec<u32>)>,
    stop: Shutdown,
    stop_after: usize,
}

impl seg_node::Reactive for Recorder {
    type Episode = u32;
    type Input = seg_msgs::VehicleState;

    fn on_start(&mut self, ev: &seg_msgs::EpisodeEvent) -> Result<u32, NodeError> {
        self.starts.push(ev.episode);
        if self.stop_after == 0 {
            self.stop.trigger();
        }
        Ok(10 * ev.episode)
    }

    fn wants(&self, _: &u32, state: &seg_msgs::VehicleState) -> Vec<seg_node::Want> {
        use seg_node::Stamped;
        if state.tick == 0 { Vec::new() } else { vec![seg_node::Want { input: self.ov, stamp: state.stamp() }] }
    }

    fn on_tick(
        &mut self,
        ctx: &mut u32,
        tick: seg_node::Tick<seg_msgs::VehicleState>,
    ) -> Result<seg_node::Answer, NodeError> {
        let inputs = tick.inputs.iter().map(|s| s.tick).collect();
        self.ticks.push((tick.state.episode, tick.state.tick, *ctx, inputs));
        if self.ticks.len() == self.stop_after {
            self.stop.trigger();
        }
        Ok(seg_node::Answer::Answered)
    }
}

fn ov_state(episode: u32, tick: u32) -> seg_msgs::VehicleState {
    seg_msgs::VehicleState { agent: seg_msgs::VehicleState::AGENT_OV, ..ego_state(episode, tick) }
}

/// The reactive nodes' runtime: a state before its episode's START is skipped and
/// counted, a START builds the episode's context once, each tick comes with the inputs
/// it wants whether they arrive before or after its state, a tick whose input never
/// comes is given up at its timeout, stale inputs are dropped and counted, and the
/// handler's shutdown ends the loop.
#[test]
fn a_reactor_hands_each_tick_its_context_and_inputs_and_gives_up_missing_ones() {
    use seg_msgs::EpisodeEvent;
    use seg_node::Reactor;
    with_timeout(Duration::from_secs(30), || {
        let stop = Shutdown::new();
        let (a, b) = sim_and_follower("test/react", &stop);
        let mut reactor = Reactor::new(&b, "ego/state", Duration::from_millis(300)).unwrap();
        let ov = reactor.input::<seg_msgs::VehicleState>(&b, "ov/state", |s| s).unwrap();
        let b = announced(&a, b);
        let events = a.publisher::<EpisodeEvent>("episode").unwrap();
        let states = a.publisher::<seg_msgs::VehicleState>("ego/state").unwrap();
        let ovs = a.publisher::<seg_msgs::VehicleState>("ov/state").unwrap();
        states.put(&ego_state(0, 0)).unwrap();
        events.put(&EpisodeEvent { kind: EpisodeEvent::KIND_START, episode: 1, ..EpisodeEvent::default() }).unwrap();
        states.put(&ego_state(1, 0)).unwrap();
        // Tick 1: its input before its state, and a stale one before both.
        ovs.put(&ov_state(1, 0)).unwrap();
        ovs.put(&ov_state(1, 1)).unwrap();
        states.put(&ego_state(1, 1)).unwrap();
        // Tick 2: its input after its state.
        states.put(&ego_state(1, 2)).unwrap();
        ovs.put(&ov_state(1, 2)).unwrap();
        let mut handler = Recorder { ov, starts: Vec::new(), ticks: Vec::new(), stop: stop.clone(), stop_after: 4 };
        let feeder = std::thread::spawn(move || {
            // Tick 3's input never comes; tick 4 comes long after tick 3's timeout, so
            // only the timer can have given tick 3 up (counted apart from a tick the next
            // state overtakes).
            std::thread::sleep(Duration::from_millis(200));
            states.put(&ego_state(1, 3)).unwrap();
            std::thread::sleep(Duration::from_millis(1500));
            states.put(&ego_state(1, 4)).unwrap();
            ovs.put(&ov_state(1, 4)).unwrap();
            (states, ovs)
        });
        let stats = reactor.run(&mut handler).unwrap();
        let _publishers = feeder.join().unwrap();
        assert_eq!(handler.ticks, [(1, 0, 10, vec![]), (1, 1, 10, vec![1]), (1, 2, 10, vec![2]), (1, 4, 10, vec![4])]);
        assert_eq!(handler.starts, [1]);
        assert_eq!(
            stats,
            seg_node::ReactorStats {
                answered: 4,
                skipped_by_handler: 0,
                skipped_no_episode: 1,
                skipped_no_input: 1,
                skipped_overtaken: 0
            }
        );
        let stale: u64 = b.topic_stats().iter().filter(|t| t.topic.ends_with("ov/state")).map(|t| t.stale()).sum();
        assert_eq!(stale, 1, "the OV state of tick 0 was wanted by no tick");
        a.close();
        b.close();
    });
}

/// `discard_before` drops the queued messages stamped before a stamp (counted stale) and
/// keeps the others in order: how an idle follower bounds its queues at each START.
#[test]
fn discard_before_drops_older_queued_messages_and_keeps_the_rest() {
    with_timeout(Duration::from_secs(30), || {
        let (a, b, publ, mut sub) = cmd_link("test/discard");
        for tick in 0..6 {
            publ.put(&cmd(tick, 0.0)).unwrap();
        }
        let t0 = Instant::now();
        while sub.stats().ok() < 6 {
            assert!(t0.elapsed() < Duration::from_secs(10), "only {} of 6 arrived", sub.stats().ok());
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(sub.discard_before(Time::of_tick(3, 100_000_000)), 3);
        assert_eq!(sub.stats().stale(), 3);
        let rest: Vec<u32> = std::iter::from_fn(|| sub.try_recv()).map(|c| c.tick).collect();
        assert_eq!(rest, [3, 4, 5]);
        a.close();
        b.close();
    });
}

/// A START reaches the handler's `on_start` while no state comes (the OV's expert
/// through the episodes without an OV), not only with the next state.
#[test]
fn a_reactor_starts_episodes_while_no_state_comes() {
    use seg_msgs::EpisodeEvent;
    use seg_node::Reactor;
    with_timeout(Duration::from_secs(30), || {
        let stop = Shutdown::new();
        let (a, b) = sim_and_follower("test/idle", &stop);
        let mut reactor = Reactor::new(&b, "ov/state", Duration::from_secs(10)).unwrap();
        let ov = reactor.input::<seg_msgs::VehicleState>(&b, "ego/state", |s| s).unwrap();
        let b = announced(&a, b);
        let events = a.publisher::<EpisodeEvent>("episode").unwrap();
        events.put(&EpisodeEvent { kind: EpisodeEvent::KIND_START, episode: 4, ..EpisodeEvent::default() }).unwrap();
        let mut handler = Recorder { ov, starts: Vec::new(), ticks: Vec::new(), stop: stop.clone(), stop_after: 0 };
        let stats = reactor.run(&mut handler).unwrap();
        assert_eq!(handler.starts, [4]);
        assert_eq!(stats, seg_node::ReactorStats::default());
        a.close();
        b.close();
    });
}

/// The reactor awaits its one event stream (episodes, states, inputs, shutdown): a tick
/// the next state overtakes is given up at once (not at its timeout), a shutdown
/// triggered from another thread ends the wait of a tick whose input never comes (a
/// peer that died) long before the tick's timeout, and the START that came before them
/// was still handed to `on_start`.
#[test]
fn a_reactor_waiting_on_a_silent_peer_ends_at_the_shutdown() {
    use seg_msgs::EpisodeEvent;
    use seg_node::Reactor;
    with_timeout(Duration::from_secs(30), || {
        let stop = Shutdown::new();
        let (a, b) = sim_and_follower("test/follow-stop", &stop);
        let mut reactor = Reactor::new(&b, "ego/state", Duration::from_mins(1)).unwrap();
        let ov = reactor.input::<seg_msgs::VehicleState>(&b, "ov/state", |s| s).unwrap();
        let b = announced(&a, b);
        let events = a.publisher::<EpisodeEvent>("episode").unwrap();
        let states = a.publisher::<seg_msgs::VehicleState>("ego/state").unwrap();
        events.put(&EpisodeEvent { kind: EpisodeEvent::KIND_START, episode: 2, ..EpisodeEvent::default() }).unwrap();
        // Ticks 1 and 2 want the OV's state, which nobody publishes: tick 2 overtakes 1.
        states.put(&ego_state(2, 1)).unwrap();
        states.put(&ego_state(2, 2)).unwrap();
        let trigger = stop.clone();
        let stopper = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            trigger.trigger();
        });
        let started = Instant::now();
        let mut handler = Recorder { ov, starts: Vec::new(), ticks: Vec::new(), stop: Shutdown::new(), stop_after: 9 };
        let stats = reactor.run(&mut handler).unwrap();
        let waited = started.elapsed();
        stopper.join().unwrap();
        assert!(waited >= Duration::from_millis(300), "ended before the shutdown: {waited:?}");
        assert!(waited < Duration::from_secs(20), "the shutdown did not end the wait: {waited:?}");
        assert_eq!(handler.starts, [2]);
        assert!(handler.ticks.is_empty());
        assert_eq!(
            stats,
            seg_node::ReactorStats { skipped_overtaken: 1, ..seg_node::ReactorStats::default() },
            "tick 1 overtaken, tick 2 neither answered nor timed out"
        );
        a.close();
        b.close();
    });
}

/// A sender and an announced observer with a raw subscriber on `{ns}/**` and its own
/// shutdown token, each knowing the other.
fn raw_observer(ns: &str) -> (Node, Node, Shutdown, seg_node::RawSubscriber) {
    let ep = free_tcp_endpoint().unwrap();
    let a =
        Node::open("sender", &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), Shutdown::new()).unwrap();
    let stop = Shutdown::new();
    let mut b =
        Node::open("observer", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), stop.clone())
            .unwrap();
    let sub = b.raw_subscriber(&format!("{ns}/**")).unwrap();
    b.announce().unwrap();
    a.wait_for_roles(&["observer".into()], Duration::from_secs(10)).unwrap();
    (a, b, stop, sub)
}

#[test]
fn a_raw_subscriber_wakes_for_samples_deadlines_and_the_shutdown_alone() {
    use seg_node::RawEvent;
    with_timeout(Duration::from_secs(30), || {
        let (a, b, stop, sub) = raw_observer("test/raw");
        let publ = a.publisher::<ControlCommand>("ego/cmd").unwrap();
        // A deadline with nothing sent: the timer, not before it.
        let t = Instant::now();
        assert_eq!(sub.recv_until(Some(t + Duration::from_millis(80))).unwrap(), RawEvent::Timer);
        assert!(t.elapsed() >= Duration::from_millis(80));
        publ.put(&cmd(1, 0.5)).unwrap();
        match sub.recv_until(None).unwrap() {
            RawEvent::Sample(s) => assert_eq!(s.key, "test/raw/ego/cmd"),
            other => panic!("expected the sample, got {other:?}"),
        }
        // No deadline at all: the shutdown alone ends the wait, from another thread.
        let trigger = stop.clone();
        let t = Instant::now();
        let th = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            trigger.trigger();
        });
        assert_eq!(sub.recv_until(None).unwrap(), RawEvent::Stop);
        assert!(t.elapsed() >= Duration::from_millis(90) && t.elapsed() < Duration::from_secs(5));
        th.join().unwrap();
        // After the stop, samples still come (the drain), and `recv_timeout` is as before.
        publ.put(&cmd(2, 0.5)).unwrap();
        assert!(sub.recv_timeout(Duration::from_secs(10)).unwrap().is_some());
        assert!(sub.recv_timeout(Duration::from_millis(20)).unwrap().is_none());
        a.close();
        b.close();
    });
}

#[test]
fn a_shutdown_taken_by_try_recv_is_still_the_next_event() {
    use seg_node::RawEvent;
    with_timeout(Duration::from_secs(30), || {
        let (a, b, stop, sub) = raw_observer("test/raw2");
        let publ = a.publisher::<ControlCommand>("ego/cmd").unwrap();
        publ.put(&cmd(1, 0.5)).unwrap();
        assert!(matches!(sub.recv_until(None).unwrap(), RawEvent::Sample(_)));
        stop.trigger();
        publ.put(&cmd(2, 0.5)).unwrap();
        // Wait until the second sample is queued behind the shutdown, then take it.
        let t = Instant::now();
        let got = loop {
            if let Some(s) = sub.try_recv() {
                break s;
            }
            assert!(t.elapsed() < Duration::from_secs(10), "the second sample never came");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(got.key, "test/raw2/ego/cmd");
        assert_eq!(sub.recv_until(None).unwrap(), RawEvent::Stop, "the stop try_recv passed over");
        a.close();
        b.close();
    });
}
