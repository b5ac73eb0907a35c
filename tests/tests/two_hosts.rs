//! The collect graph across two hosts through a zenoh router (issue 15, item 3): two
//! network namespaces joined by a veth pair stand for the hosts. Host A (10.231.0.1)
//! runs `seg-router` and `launch/collect-host-a.toml` (sim, recorder); host B
//! (10.231.0.2) runs `launch/collect-host-b.toml` (lidar, both experts); every node is a
//! zenoh client of the router. With the seeds of `recordings/sample.mcap` (2 episodes
//! per type at S15) host A's recording equals the one-host recording tick for tick.
//!
//! Needs root (or `CAP_NET_ADMIN`) and `ip` (iproute2) to make namespaces; where they cannot
//! be made the test says so on stderr and passes without running the graph.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_bag::Bag;
use seg_e2e_tests::recorded::{EgoTicks, final_ticks, sample_recording};
use seg_e2e_tests::{Proc, node_binaries, temp_dir, workspace_binary};
use seg_msgs::VehicleState;
use std::process::Command;
use std::time::{Duration, Instant};

/// Two network namespaces `{tag}a`, `{tag}b` joined by a veth pair, host A at
/// 10.231.0.1/24 and host B at 10.231.0.2/24; deleted (with the pair) on drop.
struct Hosts {
    a: String,
    b: String,
}

const HOST_A: &str = "10.231.0.1";
const HOST_B: &str = "10.231.0.2";

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl Hosts {
    fn make() -> Result<Hosts, String> {
        let tag = format!("seg2h{}", std::process::id() % 100_000);
        let hosts = Hosts { a: format!("{tag}a"), b: format!("{tag}b") };
        ip(&["netns", "add", &hosts.a])?;
        ip(&["netns", "add", &hosts.b])?;
        let (va, vb) = (format!("{tag}va"), format!("{tag}vb"));
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        for (ns, dev, addr) in [(&hosts.a, &va, HOST_A), (&hosts.b, &vb, HOST_B)] {
            ip(&["link", "set", dev, "netns", ns])?;
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// `program args...` run in namespace `ns` (`ip netns exec`).
    fn exec_args(ns: &str, program: &std::path::Path, args: &[String]) -> Vec<String> {
        let mut v = vec!["netns".to_owned(), "exec".into(), ns.to_owned(), program.display().to_string()];
        v.extend(args.iter().cloned());
        v
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

/// Waits until `log` holds `text`, at most `within`; panics with the log otherwise.
fn wait_for_line(p: &mut Proc, text: &str, within: Duration) {
    let t0 = Instant::now();
    while !p.log_text().contains(text) {
        assert!(matches!(p.child.try_wait(), Ok(None)), "{} exited:\n{}", p.name, p.log_text());
        assert!(t0.elapsed() < within, "{}: no `{text}` within {within:?}:\n{}", p.name, p.log_text());
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_collect_graph_split_across_two_hosts_records_the_one_host_episodes() {
    let hosts = match Hosts::make() {
        Ok(h) => h,
        Err(e) => {
            eprintln!("two_hosts: SKIPPED, network namespaces cannot be made here ({e}); run as root with iproute2");
            return;
        }
    };
    let bins = node_binaries().unwrap();
    let router = workspace_binary("seg-router").unwrap();
    let ip_bin = std::path::PathBuf::from("ip");
    let dir = temp_dir("two-hosts").unwrap();
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let endpoint = format!("tcp/{HOST_A}:7447");

    let mut r = Proc::spawn(
        "router",
        &ip_bin,
        &Hosts::exec_args(&hosts.a, &router, &["--listen".into(), endpoint.clone()]),
        &dir,
    )
    .unwrap();
    wait_for_line(&mut r, "seg-router: listening on", Duration::from_secs(20));

    let connect = format!("zenoh.connect=[\"{endpoint}\"]");
    let half = |file: &str, run: &str, extra: &[&str]| {
        let mut args = vec![
            repo.join("launch").join(file).display().to_string(),
            "--set".into(),
            connect.clone(),
            "--run-dir".into(),
            dir.join(run).display().to_string(),
        ];
        for s in extra {
            args.extend(["--set".to_owned(), (*s).to_owned()]);
        }
        args
    };
    // Host B first: its nodes wait for the router's ticks; host A's sim waits for their
    // tokens (the order does not matter, this one is the user's likely one).
    let mut b = Proc::spawn(
        "host-b",
        &ip_bin,
        &Hosts::exec_args(&hosts.b, &bins.launch, &half("collect-host-b.toml", "b", &[])),
        &dir,
    )
    .unwrap();
    let sample_sets = ["sim.episodes_per_cell=2", "sim.slots=[15]"];
    let mut a = Proc::spawn(
        "host-a",
        &ip_bin,
        &Hosts::exec_args(&hosts.a, &bins.launch, &half("collect-host-a.toml", "a", &sample_sets)),
        &dir,
    )
    .unwrap();
    let status = a.wait_timeout(Duration::from_mins(4)).unwrap();
    let a_log = a.log_text();
    let status =
        status.unwrap_or_else(|| panic!("host A still running after 4 min:\n{a_log}\nhost B:\n{}", b.log_text()));
    assert_eq!(status.code(), Some(0), "host A:\n{a_log}\nhost B:\n{}", b.log_text());
    // Host B's nodes follow the ticks until stopped: Ctrl-C ends them cleanly (130).
    let status = b.interrupt(Duration::from_secs(20)).unwrap();
    let b_log = b.log_text();
    assert_eq!(status.and_then(|s| s.code()), Some(130), "host B:\n{b_log}");
    for node in ["lidar", "ego_expert", "ov_expert"] {
        assert!(b_log.contains(&format!("`{node}` stopped: exit code 0")), "{node} did not stop cleanly:\n{b_log}");
    }
    let _ = r.interrupt(Duration::from_secs(10));

    // Host B's namespace reaches host A only over the veth pair: the ticks crossed it.
    let run = Bag::open(dir.join("a/collect.mcap")).unwrap();
    let sample = sample_recording().unwrap();
    let ours = EgoTicks::of(&[&run], None).unwrap();
    assert_eq!(ours.states.len(), 1_626, "ego states of the 6 episodes");
    ours.assert_equal(&EgoTicks::of(&[&sample], None).unwrap(), "the one-host recording");
    let ovs = |bag: &Bag| final_ticks::<VehicleState>(bag, "/ov/state", None).unwrap();
    assert!(ovs(&run) == ovs(&sample), "OV states differ from the one-host recording's");
    let scans = |bag: &Bag| bag.read_all::<seg_msgs::LaserScan>("/ego/scan").unwrap().len();
    assert_eq!(scans(&run), scans(&sample), "scans");
}
