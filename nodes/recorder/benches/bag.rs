//! Bag benchmarks that print figures (`cargo bench -p seg-recorder`).
//!
//! A synthetic run in the lock-step protocol's shape (seg-bag `synth`: per tick clock,
//! states, a 360-beam scan, expert action with a 40-point path and command per driver,
//! status) of 12 episodes x 300 ticks, 4 per task type:
//!
//! - `write`: the recorder's writer alone (`BagWriter`, zstd, 512 KiB chunks) into a
//!   file: messages/s, MB/s of payload, file size per episode and per tick.
//! - `record`: the recorder node through zenoh (one publisher peer, one recorder
//!   peer on loopback, in this process): messages/s from the first put to the
//!   acknowledgement of the last episode.
//! - `read`: every message in log-time order (`Bag::messages`), and `/ego/scan`
//!   decoded (`Bag::read::<LaserScan>`).
//! - `recover`: rewriting the file cut in the middle.
//!
//! Each figure is the median of 5 runs. Arguments filter by name:
//! `cargo bench -p seg-recorder -- write`. Synthetic scans are smooth and compress better
//! than real ones: file sizes of real recordings are in the README.

// A benchmark: a failed unwrap is a failed run.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use seg_bag::synth::{SynthMessage, SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagWriter, WriterOptions, recover};
use seg_common::bench::{self, Summary};
use seg_msgs::LaserScan;
use seg_node::{CommonArgs, Node, Shutdown, free_tcp_endpoint, wait_for_ack};
use seg_recorder::record::{RecordConfig, RecorderParams, run};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

const RUNS: usize = 5;

/// The median wall time of `RUNS` calls of `f`, seconds, and its last result.
fn time<T>(f: impl FnMut() -> T) -> (f64, T) {
    let (s, last) = bench::repeat(RUNS, f);
    (s.median, last)
}

fn write_file(path: &Path, msgs: &[SynthMessage]) {
    let mut w = BagWriter::create(path, WriterOptions::default()).unwrap();
    write_all(&mut w, msgs).unwrap();
    w.finish().unwrap();
}

fn record_through_zenoh(dir: &Path, msgs: &[SynthMessage], last_episode: u32) -> f64 {
    let ns = "bench/rec";
    let out = dir.join("zenoh.mcap");
    let ep = free_tcp_endpoint().unwrap();
    let shutdown = Shutdown::new();
    let rec_node =
        Node::open("recorder", &CommonArgs::with_endpoints(ns, std::slice::from_ref(&ep), &[]), shutdown.clone())
            .unwrap();
    let config = RecordConfig {
        out,
        params: RecorderParams { progress_interval_s: 0.0, ..RecorderParams::default() },
        metadata: vec![],
    };
    let recorder = std::thread::spawn(move || run(&config, rec_node).unwrap());
    let sim = Node::open("sim", &CommonArgs::with_endpoints(ns, &["tcp/127.0.0.1:0".into()], &[ep]), Shutdown::new())
        .unwrap();
    sim.wait_for_roles(&["recorder".into()], Duration::from_secs(20)).unwrap();
    let mut pubs = BTreeMap::new();
    for m in msgs {
        let key = format!("{ns}/{}", m.suffix);
        pubs.entry(key.clone()).or_insert_with(|| {
            sim.session().unwrap().declare_publisher(key).congestion_control(CongestionControl::Block).wait().unwrap()
        });
    }
    let t = Instant::now();
    for m in msgs {
        pubs[&format!("{ns}/{}", m.suffix)].put(m.payload.clone()).wait().unwrap();
    }
    wait_for_ack(&sim, last_episode, Duration::from_mins(2)).unwrap();
    let elapsed = t.elapsed().as_secs_f64();
    shutdown.trigger();
    let report = recorder.join().unwrap();
    assert_eq!(report.messages, msgs.len() as u64);
    sim.close();
    elapsed
}

fn main() {
    if !bench::bench_mode("bag", "cargo bench -p seg-recorder --bench bag") {
        return;
    }
    let filter = bench::filters();
    let wanted = |name: &str| bench::selected(&filter, name);
    let spec = SynthSpec::per_task_type(4, 300);
    let episodes = spec.episodes.len();
    let ticks: u64 = spec.episodes.iter().map(|e| u64::from(e.ticks)).sum();
    let msgs = synthesize(&spec).unwrap();
    let n = msgs.len() as f64;
    let payload_mb = msgs.iter().map(|m| m.payload.len()).sum::<usize>() as f64 / 1e6;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.mcap");
    println!(
        "synthetic run: {episodes} episodes, {ticks} ticks, {} messages, {payload_mb:.1} MB of CDR payload",
        msgs.len()
    );
    write_file(&path, &msgs);

    if wanted("write") {
        let (t, ()) = time(|| write_file(&path, &msgs));
        let size = std::fs::metadata(&path).unwrap().len() as f64;
        println!(
            "write    {:>10.0} msgs/s  {:>7.1} MB/s payload   file {:.2} MB = {:.0} kB/episode, {:.2} kB/tick ({:.1}x compression)",
            n / t,
            payload_mb / t,
            size / 1e6,
            size / 1e3 / episodes as f64,
            size / 1e3 / ticks as f64,
            payload_mb * 1e6 / size
        );
    }
    if wanted("record") {
        let last = u32::try_from(episodes - 1).unwrap();
        // The publishing phase alone (sessions and recorder set up before the clock starts).
        let t_inner =
            Summary::of(&(0..RUNS).map(|_| record_through_zenoh(dir.path(), &msgs, last)).collect::<Vec<_>>()).median;
        println!(
            "record   {:>10.0} msgs/s  {:>7.0} ticks/s through zenoh (first put -> last episode written and acknowledged)",
            n / t_inner,
            ticks as f64 / t_inner
        );
    }
    if wanted("read") {
        let (t, count) = time(|| Bag::open(&path).unwrap().messages().map(Result::unwrap).count());
        assert_eq!(count, msgs.len());
        println!("read     {:>10.0} msgs/s  (all topics, log-time order)", n / t);
        let (t, scans) =
            time(|| Bag::open(&path).unwrap().read::<LaserScan>("/ego/scan").unwrap().map(Result::unwrap).count());
        println!("read     {:>10.0} scans/s (/ego/scan decoded as LaserScan)", scans as f64 / t);
    }
    if wanted("recover") {
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let out = dir.path().join("recovered.mcap");
        let (t, report) = time(|| recover(&cut, &out).unwrap());
        println!(
            "recover  {:>10.0} msgs/s  ({} messages from half a file, {:.1} MB/s of input)",
            report.messages as f64 / t,
            report.messages,
            report.valid_len as f64 / 1e6 / t
        );
    }
}
