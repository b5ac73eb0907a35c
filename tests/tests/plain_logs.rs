//! Every binary's log lines are plain text when stderr is not a terminal (a file, a
//! pipe): no ANSI escape codes, with `NO_COLOR` unset. Each binary is started the way a
//! user starts it, with stderr into a file, until it has logged at least one line
//! through its tracing set-up (`seg_common::logging`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use seg_e2e_tests::{temp_dir, workspace_binary};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `bin args` with stderr into `{dir}/{name}.log` and `NO_COLOR` removed; a node
/// (`interrupt_after` set) gets SIGINT once that text is in its log. Returns the log.
fn run(dir: &Path, name: &str, bin: &Path, args: &[&str], interrupt_after: Option<&str>) -> String {
    let log = dir.join(format!("{name}.log"));
    let file = std::fs::File::create(&log).unwrap();
    let mut child = Command::new(bin)
        .args(args)
        .env_remove("NO_COLOR")
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(file)
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", bin.display()));
    let deadline = Instant::now() + Duration::from_mins(1);
    if let Some(text) = interrupt_after {
        while !std::fs::read_to_string(&log).unwrap().contains(text) {
            assert!(
                child.try_wait().unwrap().is_none(),
                "{name} exited early:\n{}",
                std::fs::read_to_string(&log).unwrap()
            );
            assert!(
                Instant::now() < deadline,
                "{name} never logged {text:?}:\n{}",
                std::fs::read_to_string(&log).unwrap()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = Command::new("kill").args(["-INT", &child.id().to_string()]).status();
    }
    while child.try_wait().unwrap().is_none() {
        if Instant::now() >= deadline {
            let _ = child.kill();
            panic!("{name} did not exit:\n{}", std::fs::read_to_string(&log).unwrap());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    std::fs::read_to_string(&log).unwrap()
}

fn assert_plain(name: &str, log: &str) {
    assert!(log.contains(" INFO ") || log.contains(" WARN "), "{name}: no log line at all:\n{log}");
    assert!(!log.contains('\u{1b}'), "{name}: ANSI escape codes in a log file:\n{log:?}");
}

fn bin(name: &str) -> PathBuf {
    workspace_binary(name).unwrap()
}

#[test]
fn no_binary_writes_ansi_codes_when_stderr_is_a_file() {
    let dir = temp_dir("plain-logs").unwrap();
    let d = |f: &str| dir.join(f).display().to_string();
    let common = ["--namespace", "plain/w0", "--listen", "tcp/127.0.0.1:0"];
    let node = |extra: &[&str]| -> Vec<String> { extra.iter().chain(&common).map(|s| (*s).to_owned()).collect() };
    let open = Some("zenoh session open");

    let ckpt = d("random.safetensors");
    let policy = bin("seg-policy");
    let out = Command::new(&policy).args(["init", "--out", &ckpt, "--tiny", "--seed", "1"]).output().unwrap();
    assert!(out.status.success(), "seg-policy init: {}", String::from_utf8_lossy(&out.stderr));

    let (rrd, mcap, data) = (d("v.rrd"), d("r.mcap"), d("synth.safetensors"));
    let set_ckpt = format!("ckpt={ckpt:?}");
    let nodes: Vec<(&str, Vec<String>)> = vec![
        ("seg-sim", node(&["node"])),
        ("seg-lidar", node(&["node"])),
        ("seg-expert", node(&["node", "--agent", "ov"])),
        ("seg-policy", node(&["node", "--set", &set_ckpt])),
        ("seg-viewer", node(&["node", "--save", &rrd])),
        ("seg-bag", node(&["record", "--out", &mcap])),
    ];
    for (name, args) in &nodes {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let log = run(&dir, name, &bin(name), &args, open);
        assert_plain(name, &log);
    }

    let log = run(&dir, "seg-train", &bin("seg-train"), &["synth", "--out", &data, "--episodes", "1"], None);
    assert_plain("seg-train", &log);

    // The launcher: a one-node graph whose node exits at once.
    let graph = dir.join("g.toml");
    std::fs::write(
        &graph,
        "[graph]\nname = \"plain\"\n\n[[node]]\nname = \"t\"\nexecutable = \"/bin/true\"\npass_common_args = false\nends_graph = true\n",
    )
    .unwrap();
    let run_dir = d("run");
    let log = run(&dir, "seg-launch", &bin("seg-launch"), &[graph.to_str().unwrap(), "--run-dir", &run_dir], None);
    assert_plain("seg-launch", &log);
    let _ = std::fs::remove_dir_all(&dir);
}
