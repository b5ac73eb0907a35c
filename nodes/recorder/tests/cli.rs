//! `seg-bag info` on a hand-made recording (library and command line, text and JSON),
//! the command line's errors, and `play` republishing a recording that a second
//! recorder records again.

// Test helpers outside #[test] functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use seg_bag::synth::{SynthEpisode, SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagInfo, BagWriter, WriterOptions};
use seg_msgs::{Outcome, TaskType};
use seg_node::testing::with_timeout;
use seg_node::{CommonArgs, Node, Shutdown, free_tcp_endpoint, wait_for_ack};
use seg_recorder::play::{PlayOptions, play};
use seg_recorder::record::{RecordConfig, RecorderParams, run};

/// An episode row as the tests compare it.
type Row<'a> = (u32, &'a str, u8, Option<&'a str>, Option<u32>);

fn hand_made(path: &Path) -> usize {
    let ep = |task_type, ev_slot, outcome, ticks| SynthEpisode { task_type, ev_slot, outcome, ticks };
    let spec = SynthSpec {
        episodes: vec![
            ep(TaskType::Solo, 15, Outcome::Success, 30),
            ep(TaskType::OvYields, 16, Outcome::Collision, 12),
            ep(TaskType::EvYields, 15, Outcome::Timeout, 25),
        ],
        ..SynthSpec::default()
    };
    let msgs = synthesize(&spec).unwrap();
    let mut w = BagWriter::create(path, WriterOptions::default()).unwrap();
    w.write_metadata("seg.recorder", BTreeMap::from([("namespace".to_owned(), "seg/w0".to_owned())])).unwrap();
    write_all(&mut w, &msgs).unwrap();
    w.finish().unwrap();
    msgs.len()
}

fn seg_bag(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_seg-bag")).args(args).output().unwrap()
}

#[test]
fn info_shows_topics_counts_span_and_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.mcap");
    let total = hand_made(&path);
    let info = BagInfo::of(&Bag::open(&path).unwrap()).unwrap();
    assert_eq!(info.messages, total as u64);
    assert_eq!(info.malformed, 0);
    // 67 ticks of 0.1 s: the first at 0 s, the last at 6.6 s.
    assert_eq!(info.start_s, Some(0.0));
    assert!((info.end_s.unwrap() - 6.6).abs() < 1e-9, "{:?}", info.end_s);
    assert!((info.duration_s - 6.6).abs() < 1e-9);
    let by_topic: BTreeMap<&str, (&str, u64)> =
        info.topics.iter().map(|t| (t.topic.as_str(), (t.type_name.as_str(), t.count))).collect();
    assert_eq!(by_topic["/ego/state"], ("seg_msgs/msg/VehicleState", 67));
    assert_eq!(by_topic["/ov/state"], ("seg_msgs/msg/VehicleState", 37));
    assert_eq!(by_topic["/ego/scan"], ("sensor_msgs/msg/LaserScan", 67));
    assert_eq!(by_topic["/clock"], ("rosgraph_msgs/msg/Clock", 67));
    assert_eq!(by_topic["/status"], ("seg_msgs/msg/StepStatus", 67));
    assert_eq!(by_topic["/episode"], ("seg_msgs/msg/EpisodeEvent", 6));
    let episodes: Vec<Row<'_>> = info
        .episodes
        .iter()
        .map(|e| (e.episode, e.task_type.as_str(), e.ev_slot, e.outcome.as_deref(), e.ticks))
        .collect();
    assert_eq!(
        episodes,
        [
            (0, "i", 15, Some("success"), Some(30)),
            (1, "ii", 16, Some("collision"), Some(12)),
            (2, "iii", 15, Some("timeout"), Some(25)),
        ]
    );
    assert!((info.episodes[1].duration_s.unwrap() - 1.2).abs() < 1e-9);
    assert!((info.episodes[1].start_s - 3.0).abs() < 1e-9);
    assert_eq!(info.outcomes, BTreeMap::from([("collision".into(), 1), ("success".into(), 1), ("timeout".into(), 1)]));

    // The command line prints the same, as tables and as JSON.
    let out = seg_bag(&["info", path.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text, info.render_text());
    for needle in [
        "profile \"ros2\"",
        "finalised",
        "metadata:  seg.recorder",
        "0.000 s .. 6.600 s (sim time)",
        "/ego/scan",
        "sensor_msgs/msg/LaserScan",
        "episodes:  3 (collision 1, success 1, timeout 1)",
    ] {
        assert!(text.contains(needle), "{needle:?} not in\n{text}");
    }
    let row = text.lines().find(|l| l.contains("collision") && l.contains("S16")).unwrap();
    assert!(row.contains("ii") && row.contains("1.2 s") && row.contains("12"), "{row}");
    let out = seg_bag(&["info", "--json", path.to_str().unwrap()]);
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["messages"], total);
    assert_eq!(json["episodes"][2]["task_type"], "iii");
    assert_eq!(json["episodes"][2]["outcome"], "timeout");
    assert_eq!(json["files"][0]["finalised"], true);
}

#[test]
fn info_on_an_unfinalised_file_says_what_is_lost() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.mcap");
    hand_made(&path);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = seg_bag(&["info", cut.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("UNFINALISED") && text.contains("bytes lost"), "{text}");
    let log = String::from_utf8(out.stderr).unwrap();
    assert!(log.contains("seg-bag recover"), "{log}");
}

#[test]
fn command_line_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mcap");
    let out = seg_bag(&["info", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("missing.mcap"), "{err}");

    let path = dir.path().join("hand.mcap");
    hand_made(&path);
    let p = path.to_str().unwrap();
    let out = seg_bag(&["recover", p, p]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8(out.stderr).unwrap().contains("is the input file"));
    let other = dir.path().join("other.mcap");
    std::fs::write(&other, "x").unwrap();
    let out = seg_bag(&["recover", p, other.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8(out.stderr).unwrap().contains("--force"));
    let out = seg_bag(&["recover", "--force", "--json", p, other.to_str().unwrap()]);
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["complete"], true);
    let out = seg_bag(&["play", "--rate=-1", p]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8(out.stderr).unwrap().contains("--rate"));
    let out = seg_bag(&["info"]);
    assert_eq!(out.status.code(), Some(2), "clap usage error");
}

#[test]
fn play_rerun_runs_seg_viewer_replay_with_the_sink_flags() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.mcap");
    hand_made(&path);
    let p = path.to_str().unwrap();
    // No sink: a clear error before anything runs.
    let out = seg_bag(&["play", p, "--rerun"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8(out.stderr).unwrap().contains("--save FILE.rrd"));
    // A sink flag without --rerun is a usage error.
    let out = seg_bag(&["play", p, "--save", "x.rrd"]);
    assert_eq!(out.status.code(), Some(2));
    // A stand-in seg-viewer that writes its arguments: they are forwarded as given.
    let args_file = dir.path().join("args.txt");
    let fake = dir.path().join("fake-viewer.sh");
    std::fs::write(&fake, format!("#!/bin/sh\nprintf '%s\\n' \"$@\" > {}\n", args_file.display())).unwrap();
    std::fs::set_permissions(&fake, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_seg-bag"))
        .args(["play", p, "--rerun", "--save", "out.rrd", "--rays"])
        .env("SEG_VIEWER", &fake)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let args = std::fs::read_to_string(&args_file).unwrap();
    assert_eq!(args.lines().collect::<Vec<_>>(), ["replay", p, "--save", "out.rrd", "--rays"]);
    // A viewer that cannot start: the error says how to get one.
    let out = Command::new(env!("CARGO_BIN_EXE_seg-bag"))
        .args(["play", p, "--rerun", "--save", "out.rrd"])
        .env("SEG_VIEWER", dir.path().join("no-such-viewer"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("no-such-viewer") && err.contains("cargo build -p seg-viewer"), "{err}");
}

#[test]
fn play_republishes_a_recording_that_records_again_identically() {
    with_timeout(Duration::from_secs(90), || {
        let dir = tempfile::tempdir().unwrap();
        let original = dir.path().join("hand.mcap");
        hand_made(&original);
        let ns = "test/play";
        let ep = free_tcp_endpoint().unwrap();
        let shutdown = Shutdown::new();
        let rec_node =
            Node::open("recorder", &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), shutdown.clone())
                .unwrap();
        let copy = dir.path().join("copy.mcap");
        let config = RecordConfig { out: copy.clone(), params: RecorderParams::default(), metadata: vec![] };
        let recorder = std::thread::spawn(move || run(&config, rec_node).unwrap());
        let player =
            Node::open("player", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), Shutdown::new())
                .unwrap();
        player.wait_for_roles(&["recorder".into()], Duration::from_secs(20)).unwrap();
        let bag = Bag::open(&original).unwrap();
        let options = PlayOptions { rate: 0.0, namespace: ns.to_owned(), ..PlayOptions::default() };
        let report = play(&bag, player.session().unwrap(), &options, player.shutdown()).unwrap();
        assert_eq!(report.messages, bag.message_count());
        assert_eq!(report.per_key[&format!("{ns}/ego/scan")], 67);
        wait_for_ack(&player, 2, Duration::from_secs(20)).unwrap();
        shutdown.trigger();
        recorder.join().unwrap();
        player.close();

        let a: Vec<(String, u64, Vec<u8>)> =
            bag.messages().map(|m| m.unwrap()).map(|m| (m.topic().to_owned(), m.log_time_ns, m.data)).collect();
        let again = Bag::open(&copy).unwrap();
        let b: Vec<(String, u64, Vec<u8>)> =
            again.messages().map(|m| m.unwrap()).map(|m| (m.topic().to_owned(), m.log_time_ns, m.data)).collect();
        assert_eq!(a.len(), b.len());
        // Same messages and stamps; within one stamp the order across topics may differ.
        let sort = |mut v: Vec<(String, u64, Vec<u8>)>| {
            v.sort_by(|x, y| (x.1, &x.0).cmp(&(y.1, &y.0)));
            v
        };
        assert_eq!(sort(a), sort(b));

        // Only some topics, paced (6.6 s of sim time at 50x): every one of them.
        let player =
            Node::open("player", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[]), Shutdown::new())
                .unwrap();
        let options =
            PlayOptions { rate: 50.0, topics: vec!["/clock".into()], namespace: ns.to_owned(), repeat: false };
        let report = play(&bag, player.session().unwrap(), &options, player.shutdown()).unwrap();
        assert_eq!(report.per_key, BTreeMap::from([(format!("{ns}/clock"), 67)]));
        assert!(report.wall_s >= 6.6 / 50.0 * 0.9, "{}", report.wall_s);
        player.close();
    });
}
