//! `seg-router` routes between clients that cannot reach each other without it, and
//! stops cleanly on SIGINT.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_msgs::EpisodeEvent;
use seg_node::{CommonArgs, Mode, Node, Shutdown};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn client(endpoint: &str) -> CommonArgs {
    CommonArgs { mode: Some(Mode::Client), connect: vec![endpoint.to_owned()], ..CommonArgs::default() }
}

#[test]
fn clients_talk_through_the_router_and_it_stops_on_sigint() {
    let endpoint = seg_node::free_tcp_endpoint().unwrap();
    let mut router = Command::new(env!("CARGO_BIN_EXE_seg-router"))
        .args(["--listen", &endpoint])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(router.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut out, &mut line).unwrap();
    assert_eq!(line.trim(), format!("seg-router: listening on {endpoint}"));

    // Two clients: neither listens, so every message between them goes through the router.
    let a = Node::open("router_test_pub", &client(&endpoint), Shutdown::new()).unwrap();
    let b = Node::open("router_test_sub", &client(&endpoint), Shutdown::new()).unwrap();
    let publisher = a.publisher::<EpisodeEvent>("episode").unwrap();
    let mut sub = b.subscriber::<EpisodeEvent>("episode").unwrap();
    let sent = EpisodeEvent { episode: 7, ..EpisodeEvent::default() };
    let t0 = Instant::now();
    let got = loop {
        publisher.put(&sent).unwrap();
        if let Some(m) = sub.recv_timeout(Duration::from_millis(100)).unwrap() {
            break m;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "nothing came through the router in 20 s");
    };
    assert_eq!(got, sent);
    drop((publisher, sub, a, b));

    let t0 = Instant::now();
    Command::new("kill").args(["-INT", &router.id().to_string()]).status().unwrap();
    let status = loop {
        if let Some(s) = router.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "the router did not stop within 10 s of SIGINT");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
}
