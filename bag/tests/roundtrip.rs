//! Writer -> reader round trips: every seg-msgs type, a synthetic run, log-time order,
//! folders, unfinalised files and the errors a caller sees.

// Test helpers outside #[test] functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;

use seg_bag::synth::{SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagError, BagWriter, ChannelKind, FileState, WriterOptions};
use seg_msgs::*;

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header::new(Time::new(sec, nanosec), frame)
}

/// Writes `values` on `topic` at 1 s, 2 s, ... and reads them back.
fn round_trip<T: Message + Clone + PartialEq + std::fmt::Debug>(dir: &Path, values: &[T]) {
    let name = T::TYPE_NAME.replace('/', "_");
    let path = dir.join(format!("{name}.mcap"));
    let topic = format!("/test/{name}");
    let mut w = BagWriter::create(&path, WriterOptions::default()).unwrap();
    for (i, v) in values.iter().enumerate() {
        w.write_message(&topic, v, (i as u64 + 1) * 1_000_000_000).unwrap();
    }
    w.finish().unwrap();
    let bag = Bag::open(&path).unwrap();
    let back = bag.read_all::<T>(&topic).unwrap();
    assert_eq!(back.len(), values.len(), "{}", T::TYPE_NAME);
    for (i, (b, v)) in back.iter().zip(values).enumerate() {
        assert_eq!(&b.msg, v, "{}", T::TYPE_NAME);
        assert_eq!(b.log_time_ns, (i as u64 + 1) * 1_000_000_000);
    }
    let topics = bag.topics();
    assert_eq!(topics.len(), 1);
    assert_eq!(topics[0].type_names, [T::TYPE_NAME]);
    assert!(topics[0].has_schema);
    let file = &bag.files()[0];
    assert_eq!(file.profile(), "ros2");
    assert_eq!(*file.state(), FileState::Finalised);
    let channel = file.channels().next().unwrap();
    assert_eq!(channel.message_encoding, "cdr");
    assert_eq!(channel.schema_encoding, "ros2msg");
}

#[test]
fn every_seg_msgs_type_round_trips_through_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pose = Pose2D { x: 1.5, y: -2.25, theta: 0.125 };
    round_trip(d, &[Time::new(1, 2), Time::new(-3, 999_999_999)]);
    round_trip(d, &[header(4, 5, "map"), header(0, 0, "")]);
    round_trip(d, &[Clock { clock: Time::new(7, 8) }]);
    round_trip(d, &[pose, Pose2D::default()]);
    round_trip(d, &[Point { x: 1.0, y: 2.0, z: 3.0 }]);
    round_trip(d, &[Quaternion { x: 0.0, y: 0.0, z: 0.5_f64.sqrt(), w: 0.5_f64.sqrt() }]);
    round_trip(d, &[Pose::default()]);
    round_trip(
        d,
        &[LaserScan {
            header: header(1, 0, "ego"),
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 0.5,
            ranges: vec![1.0, 2.0, f32::INFINITY, 50.5, 3.0],
            intensities: vec![],
            ..LaserScan::default()
        }],
    );
    round_trip(
        d,
        &[VehicleState {
            header: header(2, 100, "map"),
            episode: 3,
            tick: 17,
            agent: VehicleState::AGENT_OV,
            pose,
            speed_mps: -1.25,
            accel_mps2: 0.5,
            steer_rad: -0.3,
            gear: VehicleState::GEAR_REVERSE,
        }],
    );
    round_trip(
        d,
        &[ControlCommand {
            header: header(2, 0, "map"),
            episode: 1,
            tick: 2,
            accel: 0.2,
            steer: -1.0,
            gear: -1.0,
            grid_index: 7,
            source: ControlCommand::SOURCE_POLICY,
            ..ControlCommand::default()
        }],
    );
    round_trip(d, &[PathPoint { pose, gear: PathPoint::GEAR_REVERSE, curvature_1pm: 0.2 }]);
    round_trip(
        d,
        &[ExpertAction {
            header: header(9, 9, "map"),
            episode: 2,
            tick: 5,
            proposal: [0.1, 0.2, 0.3],
            expert_action: [0.2, 0.2, 1.0],
            expert_index: 99,
            executed: [-1.0, 1.0, -1.0],
            executed_index: 3,
            noise: true,
            status: ExpertAction::STATUS_TRACKING,
            path: vec![PathPoint::default(); 3],
            replans: 2,
            ..ExpertAction::default()
        }],
    );
    let scenario = Scenario {
        seed: u64::MAX,
        task_type: Scenario::TASK_TYPE_III,
        ev_slot: 16,
        ov_slot: 17,
        ev_start: pose,
        ov_start: pose,
        has_ov: true,
        parked_slots: vec![1, 2, 3],
        parked_poses: vec![pose; 3],
        time_limit_s: 60.0,
    };
    round_trip(d, std::slice::from_ref(&scenario));
    let metrics = EpisodeMetrics { duration_s: 31.4, strict_success: true, ..EpisodeMetrics::default() };
    round_trip(d, std::slice::from_ref(&metrics));
    round_trip(
        d,
        &[EpisodeEvent {
            header: header(10, 0, "map"),
            episode: 4,
            kind: EpisodeEvent::KIND_END,
            scenario,
            outcome: EpisodeEvent::OUTCOME_SUCCESS,
            metrics,
            ticks: 314,
        }],
    );
    round_trip(d, &[StepStatus { header: header(3, 3, "map"), done: true, reward: -1.5, ..StepStatus::default() }]);
    // The table of types the tests above cover is the whole of seg-msgs.
    assert_eq!(std::fs::read_dir(d).unwrap().count(), seg_msgs::ALL_DEFINITIONS.len());
}

fn synthetic_file(path: &Path, spec: &SynthSpec, options: WriterOptions) -> Vec<seg_bag::synth::SynthMessage> {
    let msgs = synthesize(spec).unwrap();
    let mut w = BagWriter::create(path, options).unwrap();
    write_all(&mut w, &msgs).unwrap();
    w.finish().unwrap();
    msgs
}

#[test]
fn a_synthetic_run_reads_back_in_sim_time_order_with_exact_counts() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let spec = SynthSpec::per_task_type(1, 12);
    let options = WriterOptions { chunk_size: 16 * 1024, ..WriterOptions::default() };
    let msgs = synthetic_file(&path, &spec, options);
    let bag = Bag::open(&path).unwrap();
    assert!(bag.files()[0].chunk_count() > 3, "small chunks: {}", bag.files()[0].chunk_count());

    let mut expected: BTreeMap<String, u64> = BTreeMap::new();
    for m in &msgs {
        *expected.entry(m.topic()).or_default() += 1;
    }
    let counts: BTreeMap<String, u64> = bag.topics().into_iter().map(|t| (t.topic, t.count)).collect();
    assert_eq!(counts, expected);
    assert_eq!(bag.message_count(), msgs.len() as u64);

    // Everything comes back, in log-time order, and per topic in publication order.
    let all: Vec<_> = bag.messages().map(Result::unwrap).collect();
    assert_eq!(all.len(), msgs.len());
    assert!(all.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns));
    for topic in expected.keys() {
        let ours: Vec<&[u8]> = all.iter().filter(|m| m.topic() == topic).map(|m| m.data.as_slice()).collect();
        let sent: Vec<&[u8]> = msgs.iter().filter(|m| &m.topic() == topic).map(|m| m.payload.as_slice()).collect();
        assert_eq!(ours, sent, "{topic}");
    }

    // Typed, one topic: stamps are the log times.
    let states = bag.read_all::<VehicleState>("/ego/state").unwrap();
    assert_eq!(states.len() as u64, expected["/ego/state"]);
    for s in &states {
        assert_eq!(s.log_time_ns, u64::try_from(s.msg.header.stamp.as_nanos()).unwrap());
        assert_eq!(s.publish_time_ns, s.log_time_ns);
    }
    let scans_and_cmds = bag.messages_on(&["/ego/scan", "/ego/cmd"]).unwrap().count() as u64;
    assert_eq!(scans_and_cmds, expected["/ego/scan"] + expected["/ego/cmd"]);
}

#[test]
fn out_of_order_arrivals_are_read_in_log_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shuffled.mcap");
    let mut w = BagWriter::create(&path, WriterOptions { chunk_size: 256, ..WriterOptions::default() }).unwrap();
    // Times 0..200 written in a shuffled order across many tiny chunks.
    let times: Vec<u64> = (0..200u64).map(|i| (i * 37) % 200).collect();
    for t in &times {
        let clock = Clock { clock: Time::from_nanos(i64::try_from(*t).unwrap()) };
        w.write_message("/clock", &clock, *t).unwrap();
    }
    w.finish().unwrap();
    let bag = Bag::open(&path).unwrap();
    let back: Vec<u64> = bag.read::<Clock>("/clock").unwrap().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(back, (0..200).collect::<Vec<_>>());
}

#[test]
fn a_folder_is_read_file_by_file_in_name_order() {
    let dir = tempfile::tempdir().unwrap();
    for (name, t0) in [("b.mcap", 100), ("a.mcap", 200)] {
        let mut w = BagWriter::create(dir.path().join(name), WriterOptions::default()).unwrap();
        for i in 0..3 {
            w.write_message("/clock", &Clock::default(), t0 + i).unwrap();
        }
        w.finish().unwrap();
    }
    std::fs::write(dir.path().join("notes.txt"), "not a recording").unwrap();
    // A third file without /clock: topic reads skip it.
    let mut w = BagWriter::create(dir.path().join("c.mcap"), WriterOptions::default()).unwrap();
    w.write_message("/status", &StepStatus::default(), 5).unwrap();
    w.finish().unwrap();
    let bag = Bag::open(dir.path()).unwrap();
    assert_eq!(bag.files().len(), 3);
    let times: Vec<u64> = bag.messages().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(times, [200, 201, 202, 100, 101, 102, 5]);
    let clocks: Vec<u64> = bag.read::<Clock>("/clock").unwrap().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(clocks, [200, 201, 202, 100, 101, 102]);
    assert_eq!(bag.read_all::<StepStatus>("/status").unwrap().len(), 1);
    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(Bag::open(empty.path()), Err(BagError::NoFiles { .. })));
}

#[test]
fn errors_name_the_path_and_the_topic() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mcap");
    let err = Bag::open(&missing).unwrap_err();
    assert!(matches!(err, BagError::Open { .. }));
    assert!(err.to_string().contains("nope.mcap"), "{err}");

    let text = dir.path().join("text.mcap");
    std::fs::write(&text, "hello, this is not MCAP at all").unwrap();
    let err = Bag::open(&text).unwrap_err();
    assert!(matches!(err, BagError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains("text.mcap"), "{err}");

    let path = dir.path().join("one.mcap");
    let mut w = BagWriter::create(&path, WriterOptions::default()).unwrap();
    w.write_message("/clock", &Clock::default(), 0).unwrap();
    w.finish().unwrap();
    let bag = Bag::open(&path).unwrap();
    let err = bag.read::<Clock>("/clok").unwrap_err();
    assert!(err.to_string().contains("/clok") && err.to_string().contains("/clock"), "{err}");
    let err = bag.read::<VehicleState>("/clock").unwrap_err();
    assert!(matches!(err, BagError::TypeMismatch { .. }), "{err}");
    assert!(err.to_string().contains("rosgraph_msgs/msg/Clock"), "{err}");
}

#[test]
fn malformed_and_unknown_payloads_are_kept_apart_and_reported_per_message() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let mut w = BagWriter::create(&path, WriterOptions::default()).unwrap();
    let good = w.channel("/ego/state", ChannelKind::Typed(VehicleState::TYPE_NAME)).unwrap();
    let bad = w.channel("/ego/state", ChannelKind::Malformed(VehicleState::TYPE_NAME)).unwrap();
    let unknown = w.channel("/mystery", ChannelKind::Untyped).unwrap();
    let state = seg_msgs::encode(&VehicleState::default()).unwrap();
    w.write(good, 1, 1, &state).unwrap();
    w.write(bad, 2, 2, b"garbage").unwrap();
    w.write(unknown, 3, 3, &[0, 1, 0, 0, 42]).unwrap();
    // A payload that lies about its type (written raw on the typed channel) comes back
    // as an error item, and the iteration goes on.
    w.write(good, 4, 4, b"\x00\x01\x00\x00short").unwrap();
    w.write(good, 5, 5, &state).unwrap();
    w.finish().unwrap();

    let bag = Bag::open(&path).unwrap();
    let topics: Vec<(String, Vec<String>, bool, u64)> =
        bag.topics().into_iter().map(|t| (t.topic, t.type_names, t.has_schema, t.count)).collect();
    assert_eq!(
        topics,
        [
            ("/_malformed/ego/state".to_owned(), vec![VehicleState::TYPE_NAME.to_owned()], false, 1),
            ("/ego/state".to_owned(), vec![VehicleState::TYPE_NAME.to_owned()], true, 3),
            ("/mystery".to_owned(), vec![], false, 1),
        ]
    );
    let items: Vec<Result<_, _>> = bag.read::<VehicleState>("/ego/state").unwrap().collect();
    assert_eq!(items.len(), 3);
    assert!(items[0].is_ok() && items[2].is_ok());
    let err = items[1].as_ref().unwrap_err();
    assert!(matches!(err, BagError::Decode { log_time_ns: 4, .. }), "{err}");
}

#[test]
fn an_unfinalised_file_reads_up_to_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("live.mcap");
    let copy = dir.path().join("snapshot.mcap");
    let options = WriterOptions { chunk_size: 4096, ..WriterOptions::default() };
    let mut w = BagWriter::create(&path, options).unwrap();
    let mut flushed = 0;
    for i in 0..500u64 {
        w.write_message("/clock", &Clock { clock: Time::from_nanos(i64::try_from(i).unwrap()) }, i).unwrap();
        if i == 399 {
            // What a SIGKILL right now would leave on disk.
            std::fs::copy(&path, &copy).unwrap();
            flushed = w.chunk_count();
        }
    }
    w.finish().unwrap();
    assert!(flushed > 2);

    let bag = Bag::open(&copy).unwrap();
    let file = &bag.files()[0];
    assert!(matches!(file.state(), FileState::Unfinalised { .. }), "{:?}", file.state());
    let n = bag.read::<Clock>("/clock").unwrap().map(Result::unwrap).count();
    // Every message of every closed chunk, none of the open one.
    assert!(n > 0 && n <= 400, "{n}");
    assert_eq!(n as u64, file.message_count());
    assert_eq!(file.chunk_count() as u64, flushed);
    let times: Vec<u64> = bag.messages().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(times, (0..n as u64).collect::<Vec<_>>());
}
