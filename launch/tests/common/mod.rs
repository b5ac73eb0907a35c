//! Helpers shared by the launcher's integration tests: run seg-launch on a graph with a
//! hard timeout, write graphs that use seg-testnode, check whether a pid is alive.

#![allow(dead_code)] // Each test binary uses a different subset of these helpers.
#![allow(clippy::unwrap_used, clippy::missing_panics_doc)] // Test helpers: a panic is a failed test.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub const LAUNCH: &str = env!("CARGO_BIN_EXE_seg-launch");
pub const TESTNODE: &str = env!("CARGO_BIN_EXE_seg-testnode");
/// No launcher run in these tests should take anywhere near this long.
pub const HARD_TIMEOUT: Duration = Duration::from_mins(1);

/// A graph file: `[graph]` with name `t` and a short grace period, then `body`, where
/// `@TN@` stands for the seg-testnode path.
pub fn graph(body: &str) -> String {
    format!("[graph]\nname = \"t\"\ngrace_period_s = 2\n\n{}", body.replace("@TN@", TESTNODE))
}

/// What a finished seg-launch did.
#[derive(Debug)]
pub struct Finished {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// A running seg-launch whose output is being collected.
pub struct Running {
    pub child: Child,
    out: Option<JoinHandle<String>>,
    err: Option<JoinHandle<String>>,
}

fn collect(mut r: impl Read + Send + 'static) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = r.read_to_string(&mut s);
        s
    })
}

/// Starts `seg-launch FILE ARGS...` in `cwd`.
pub fn start(cwd: &Path, args: &[&str]) -> Running {
    let mut child = Command::new(LAUNCH)
        .args(args)
        .current_dir(cwd)
        .env("NO_COLOR", "1")
        .env_remove("SEG_LAUNCH_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start seg-launch");
    let out = collect(child.stdout.take().unwrap());
    let err = collect(child.stderr.take().unwrap());
    Running { child, out: Some(out), err: Some(err) }
}

impl Running {
    /// Waits for the launcher (killing it and failing the test after [`HARD_TIMEOUT`]).
    pub fn wait(mut self) -> Finished {
        let deadline = Instant::now() + HARD_TIMEOUT;
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                let out = self.out.take().unwrap().join().unwrap();
                let err = self.err.take().unwrap().join().unwrap();
                panic!("seg-launch ran past {HARD_TIMEOUT:?}\nstdout:\n{out}\nstderr:\n{err}");
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        Finished {
            code: status.code(),
            stdout: self.out.take().unwrap().join().unwrap(),
            stderr: self.err.take().unwrap().join().unwrap(),
        }
    }
}

/// Writes `text` to `dir/graph.toml` and runs `seg-launch dir/graph.toml --run-dir
/// dir/run EXTRA...` to its end.
pub fn launch(dir: &Path, text: &str, extra: &[&str]) -> Finished {
    let file = dir.join("graph.toml");
    std::fs::write(&file, text).unwrap();
    let run_dir = run_dir(dir);
    let mut args = vec![file.to_str().unwrap(), "--run-dir", run_dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    start(dir, &args).wait()
}

/// The run directory [`launch`] uses.
pub fn run_dir(dir: &Path) -> PathBuf {
    dir.join("run")
}

/// Whether a process exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the first field after the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// Waits until `pred` holds, failing the test after `timeout`.
pub fn wait_until(what: &str, timeout: Duration, mut pred: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !pred() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Reads a pid written by `seg-testnode --pid-file` (waiting for it to appear).
pub fn read_pid(path: &Path) -> u32 {
    wait_until(&format!("{}", path.display()), Duration::from_secs(20), || {
        std::fs::read_to_string(path).is_ok_and(|s| s.trim().parse::<u32>().is_ok())
    });
    std::fs::read_to_string(path).unwrap().trim().parse().unwrap()
}
