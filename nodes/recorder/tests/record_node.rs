//! The recorder node over zenoh: in-process peers on loopback (OS-chosen ports,
//! multicast off), and the `seg-bag record` process stopped by SIGINT or killed by
//! SIGKILL. Every test runs under a hard timeout.

// Test helpers outside #[test] functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use seg_bag::scan::{Item, walk};
use seg_bag::synth::{SynthMessage, SynthSpec, synthesize};
use seg_bag::{Bag, BagInfo, FileState, recover};
use seg_node::testing::with_timeout;
use seg_node::{CommonArgs, Node, Shutdown, free_tcp_endpoint, wait_for_ack};
use seg_recorder::record::{RecordConfig, RecorderParams, run};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// Publishes `msgs` under `ns` from `node`, one zenoh publisher per key (reliable,
/// blocking), like the graph's nodes.
fn publish(node: &Node, ns: &str, msgs: &[SynthMessage]) {
    let mut pubs = BTreeMap::new();
    for m in msgs {
        let key = format!("{ns}/{}", m.suffix);
        let p = pubs.entry(key.clone()).or_insert_with(|| {
            node.session().unwrap().declare_publisher(key).congestion_control(CongestionControl::Block).wait().unwrap()
        });
        p.put(m.payload.clone()).wait().unwrap();
    }
}

fn expected_counts(msgs: &[SynthMessage]) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    for m in msgs {
        *out.entry(m.topic()).or_insert(0) += 1;
    }
    out
}

fn counts(bag: &Bag) -> BTreeMap<String, u64> {
    bag.topics().into_iter().map(|t| (t.topic, t.count)).collect()
}

#[test]
fn the_recorder_node_records_every_message_of_several_types_and_acknowledges_episodes() {
    with_timeout(Duration::from_secs(90), || {
        let ns = "test/rec";
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run.mcap");
        let ep = free_tcp_endpoint().unwrap();
        let shutdown = Shutdown::new();
        let rec_node =
            Node::open("recorder", &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), shutdown.clone())
                .unwrap();
        let config = RecordConfig {
            out: out.clone(),
            params: RecorderParams { chunk_size_kib: 64, ..RecorderParams::default() },
            metadata: vec![("seg.test".to_owned(), BTreeMap::from([("k".to_owned(), "v".to_owned())]))],
        };
        let recorder = std::thread::spawn(move || run(&config, rec_node).unwrap());

        let sim =
            Node::open("sim", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), Shutdown::new())
                .unwrap();
        sim.wait_for_roles(&["recorder".into()], Duration::from_secs(20)).unwrap();
        let msgs = synthesize(&SynthSpec::per_task_type(2, 20)).unwrap();
        let started = Instant::now();
        publish(&sim, ns, &msgs);
        // Garbage on a typed topic and a topic outside the table: kept apart, counted.
        let garbage = sim.publisher::<seg_msgs::VehicleState>("ego/state").unwrap();
        garbage.put_bytes(b"\xde\xad\xbe\xef".to_vec()).unwrap();
        let odd = sim.session().unwrap().declare_publisher(format!("{ns}/debug/blob")).wait().unwrap();
        odd.put(vec![0u8, 1, 0, 0, 7]).wait().unwrap();
        // The sim's end of run: wait for the recorder to acknowledge the last episode.
        wait_for_ack(&sim, 5, Duration::from_secs(20)).unwrap();
        let elapsed = started.elapsed();
        shutdown.trigger();
        let report = recorder.join().unwrap();
        sim.close();
        eprintln!(
            "recorded {} messages in {:.3} s through zenoh ({:.0} msgs/s), {} bytes",
            report.messages,
            elapsed.as_secs_f64(),
            report.messages as f64 / elapsed.as_secs_f64(),
            report.file_bytes
        );

        let bag = Bag::open(&out).unwrap();
        assert_eq!(*bag.files()[0].state(), FileState::Finalised);
        let mut expected = expected_counts(&msgs);
        expected.insert("/_malformed/ego/state".into(), 1);
        expected.insert("/debug/blob".into(), 1);
        assert_eq!(counts(&bag), expected);
        assert_eq!(report.malformed(), 1);
        assert_eq!(report.last_acked_episode, Some(5));
        // Payloads intact and in publication order per topic.
        let sent: Vec<&[u8]> = msgs.iter().filter(|m| m.suffix == "ego/scan").map(|m| m.payload.as_slice()).collect();
        let got: Vec<Vec<u8>> = bag.messages_on(&["/ego/scan"]).unwrap().map(|m| m.unwrap().data).collect();
        assert_eq!(got.len(), sent.len());
        assert!(got.iter().zip(&sent).all(|(a, b)| a.as_slice() == *b));
        // Metadata: ours first, the stats at the end.
        assert_eq!(bag.metadata_named("seg.test").unwrap()["k"], "v");
        assert!(bag.metadata_named("seg.recorder.stats").is_some());
        let info = BagInfo::of(&bag).unwrap();
        assert_eq!(info.episodes.len(), 6);
        assert!(info.episodes.iter().all(|e| e.outcome.is_some()));
    });
}

/// Starts `seg-bag record` listening on `ep`, with small, short-lived chunks.
fn spawn_recorder(dir: &Path, ns: &str, ep: &str) -> Child {
    let params = dir.join("recorder.toml");
    std::fs::write(&params, "chunk_size_kib = 16\nmax_chunk_age_s = 0.1\n").unwrap();
    std::fs::write(dir.join("graph.toml"), "[graph]\nname = \"test\"\n").unwrap();
    Command::new(env!("CARGO_BIN_EXE_seg-bag"))
        .args(["record", "--out"])
        .arg(dir.join("run.mcap"))
        .args(["--namespace", ns, "--listen", ep, "--params"])
        .arg(&params)
        .args(["--log-level", "info"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn stderr_of(child: Child) -> String {
    let out = child.wait_with_output().unwrap();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn sigint_finalises_the_file_with_everything_received() {
    with_timeout(Duration::from_secs(90), || {
        let ns = "test/sigint";
        let dir = tempfile::tempdir().unwrap();
        let ep = free_tcp_endpoint().unwrap();
        let child = spawn_recorder(dir.path(), ns, &ep);
        let sim =
            Node::open("sim", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), Shutdown::new())
                .unwrap();
        sim.wait_for_roles(&["recorder".into()], Duration::from_secs(30)).unwrap();
        let msgs = synthesize(&SynthSpec::per_task_type(1, 15)).unwrap();
        publish(&sim, ns, &msgs);
        wait_for_ack(&sim, 2, Duration::from_secs(20)).unwrap();
        let status = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
        assert!(status.success());
        let log = stderr_of(child);
        sim.close();
        let bag = Bag::open(dir.path().join("run.mcap")).unwrap();
        assert_eq!(*bag.files()[0].state(), FileState::Finalised, "{log}");
        assert_eq!(counts(&bag), expected_counts(&msgs), "{log}");
        // The graph file beside the output and the recorder's own config are in the metadata.
        assert!(bag.metadata_named("seg.graph").unwrap()["toml"].contains("name = \"test\""));
        let rec = bag.metadata_named("seg.recorder").unwrap();
        assert_eq!(rec["namespace"], ns);
        assert!(rec["params"].contains("\"chunk_size_kib\":16"), "{rec:?}");
        assert!(log.contains("recorded"), "{log}");
    });
}

/// Messages in the complete chunks of `path` (0 while it does not exist).
fn complete_messages(path: &Path) -> u64 {
    if !path.exists() {
        return 0;
    }
    let mut complete = 0u64;
    let mut in_chunks = 0u64;
    walk(path, |item| {
        match item {
            Item::Message { .. } => in_chunks += 1,
            Item::ChunkEnd(_) => complete = in_chunks,
            _ => {}
        }
        Ok(())
    })
    .unwrap();
    complete
}

#[test]
fn sigkill_mid_run_leaves_a_file_that_recover_turns_into_a_valid_mcap() {
    with_timeout(Duration::from_secs(90), || {
        let ns = "test/sigkill";
        let dir = tempfile::tempdir().unwrap();
        let ep = free_tcp_endpoint().unwrap();
        let mut child = spawn_recorder(dir.path(), ns, &ep);
        let sim =
            Node::open("sim", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), Shutdown::new())
                .unwrap();
        sim.wait_for_roles(&["recorder".into()], Duration::from_secs(30)).unwrap();
        let msgs = synthesize(&SynthSpec::per_task_type(2, 20)).unwrap();
        let (first, second) = msgs.split_at(msgs.len() / 2);
        publish(&sim, ns, first);
        // Wait until the first half is on disk in complete chunks (they close after
        // 0.1 s at most), then kill while the second half is being received.
        let killed = dir.path().join("run.mcap");
        let deadline = Instant::now() + Duration::from_secs(30);
        while complete_messages(&killed) < first.len() as u64 {
            assert!(Instant::now() < deadline, "the first half never reached the disk");
            std::thread::sleep(Duration::from_millis(50));
        }
        publish(&sim, ns, &second[..second.len() / 2]);
        child.kill().unwrap(); // SIGKILL
        let _ = child.wait();
        sim.close();

        // What the file holds: every complete chunk.
        let complete = complete_messages(&killed);
        assert!(complete >= first.len() as u64, "only {complete} of the {} flushed messages", first.len());

        let out = dir.path().join("recovered.mcap");
        let status = Command::new(env!("CARGO_BIN_EXE_seg-bag"))
            .arg("recover")
            .arg(&killed)
            .arg(&out)
            .stdout(Stdio::piped())
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&status.stdout).into_owned();
        assert!(status.status.success(), "{text}");
        assert!(text.contains("recovered") && text.contains("lost"), "{text}");
        let report = recover(&killed, &dir.path().join("again.mcap")).unwrap();
        assert_eq!(report.messages, complete);

        let bag = Bag::open(&out).unwrap();
        assert_eq!(*bag.files()[0].state(), FileState::Finalised);
        assert_eq!(bag.message_count(), complete);
        // Per topic, what was recovered is a prefix of what was sent.
        for (topic, n) in counts(&bag) {
            let sent: Vec<&[u8]> = msgs.iter().filter(|m| m.topic() == topic).map(|m| m.payload.as_slice()).collect();
            let got: Vec<Vec<u8>> = bag.messages_on(&[topic.as_str()]).unwrap().map(|m| m.unwrap().data).collect();
            assert_eq!(got.len() as u64, n);
            assert!(got.iter().zip(&sent).all(|(a, b)| a.as_slice() == *b), "{topic}");
        }
        // The file as killed also opens directly, up to its last complete chunk.
        let raw = Bag::open(&killed).unwrap();
        assert!(matches!(raw.files()[0].state(), FileState::Unfinalised { .. }));
        assert_eq!(raw.message_count(), complete);
    });
}
