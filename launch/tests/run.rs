//! Running graphs of seg-testnode processes: ending, failing, respawning, Ctrl-C,
//! SIGKILL after the grace period, logs, the common node flags.

// Helpers outside `#[test]` functions unwrap too: a panic is a failed test.
#![allow(clippy::unwrap_used)]

mod common;

use std::fmt::Write as _;
use std::sync::Arc;
use std::time::Duration;

use common::{TESTNODE, alive, graph, launch, read_pid, run_dir, start, wait_until};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use seg_launch::output::{Console, SharedBuffer};
use seg_launch::{ExecutableLookup, ExitKind, LaunchPlan, LoadOptions, Outcome, Supervisor, graph as g};

fn log(dir: &std::path::Path, node: &str) -> String {
    std::fs::read_to_string(run_dir(dir).join("logs").join(format!("{node}.log")))
        .unwrap_or_else(|e| panic!("log of {node}: {e}"))
}

#[test]
fn ends_graph_node_stops_the_others_and_exits_0() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nargs = [\"--wait-for\", \"{run_dir}/other.ready\", \"--print\", \"done\"]\nends_graph = true\n\
         [[node]]\nname = \"other\"\nexecutable = \"@TN@\"\nargs = [\"--print\", \"up\", \"--pid-file\", \"{run_dir}/other.ready\", \"--sleep\", \"30\"]\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stderr.contains("done: `main` ended the graph"), "{}", run.stderr);
    assert!(log(dir.path(), "other").contains("testnode: stopping on signal"));
    assert!(log(dir.path(), "other").contains("sending SIGINT"));
    assert!(run.stderr.contains("exit code 0 (stopped)"), "{}", run.stderr);
}

#[test]
fn failing_required_node_stops_the_others_and_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nargs = [\"--pid-file\", \"{run_dir}/main.ready\", \"--sleep\", \"30\"]\nends_graph = true\n\
         [[node]]\nname = \"bad\"\nexecutable = \"@TN@\"\nargs = [\"--wait-for\", \"{run_dir}/main.ready\", \"--exit\", \"3\"]\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    assert!(run.stderr.contains("required node `bad` failed: exit code 3"), "{}", run.stderr);
    assert!(log(dir.path(), "main").contains("testnode: stopping on signal"));
}

#[test]
fn failing_optional_node_does_not_stop_the_graph() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nargs = [\"--wait-for\", \"{run_dir}/meh.done\", \"--sleep\", \"0.5\"]\nends_graph = true\n\
         [[node]]\nname = \"meh\"\nexecutable = \"@TN@\"\nargs = [\"--append\", \"{run_dir}/meh.done\", \"x\", \"--exit\", \"4\"]\nrequired = false\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stderr.contains("`meh` failed: exit code 4; it is not required"), "{}", run.stderr);
}

#[test]
fn respawn_retries_the_configured_number_of_times() {
    let dir = tempfile::tempdir().unwrap();
    let starts = dir.path().join("starts");
    let text = graph(&format!(
        "[[node]]\nname = \"flaky\"\nexecutable = \"@TN@\"\nargs = [\"--append\", \"{}\", \"start\", \"--exit\", \"2\"]\n\
         respawn = {{ max_retries = 2, delay_s = 0.05 }}\n\
         [[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nargs = [\"--sleep\", \"30\"]\nends_graph = true\n",
        starts.display()
    ));
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    let count = std::fs::read_to_string(&starts).unwrap().lines().count();
    assert_eq!(count, 3, "1 start + 2 restarts");
    assert!(run.stderr.contains("failed: exit code 2 (after 2 restarts)"), "{}", run.stderr);
    let flaky = log(dir.path(), "flaky");
    assert!(flaky.contains("restart 1 of 2") && flaky.contains("restart 2 of 2"), "{flaky}");
}

#[test]
fn respawned_node_that_recovers_lets_the_graph_finish() {
    let dir = tempfile::tempdir().unwrap();
    let fails = dir.path().join("fails");
    let text = graph(&format!(
        "[[node]]\nname = \"sim\"\nexecutable = \"@TN@\"\nargs = [\"--fail-first\", \"2\", \"{}\", \"--print\", \"finally\"]\n\
         ends_graph = true\nrespawn = {{ max_retries = 5, delay_s = 0.05 }}\n",
        fails.display()
    ));
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stdout.contains("[sim] finally"), "{}", run.stdout);
    // The summary row of `sim`: exit code 0 after 2 restarts.
    let row = run.stderr.lines().find(|l| l.trim_start().starts_with("sim ")).unwrap();
    assert!(row.contains("exit code 0") && row.contains(" 2 "), "{row}");
}

#[test]
fn logs_are_prefixed_on_the_terminal_and_stored_per_node() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nargs = [\"--print\", \"hello out\", \"--eprint\", \"hello err\", \"--wait-for\", \"{run_dir}/bee.ready\"]\nends_graph = true\n\
         [[node]]\nname = \"bee\"\nexecutable = \"@TN@\"\nargs = [\"--print\", \"from bee\", \"--pid-file\", \"{run_dir}/bee.ready\", \"--sleep\", \"30\"]\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stdout.contains("[a]   hello out\n"), "{}", run.stdout);
    assert!(run.stdout.contains("[bee] from bee\n"), "{}", run.stdout);
    assert!(run.stderr.contains("[a]   hello err\n"), "{}", run.stderr);
    let a = log(dir.path(), "a");
    assert!(a.contains("\nhello out\n") && a.contains("\nhello err\n"), "{a}");
    assert!(!a.contains("[a]"), "the per-node log has no prefix: {a}");
    assert!(log(dir.path(), "bee").contains("from bee"));
    // The summary names every log.
    assert!(run.stderr.contains("logs/bee.log"), "{}", run.stderr);
}

#[test]
fn nodes_get_the_common_flags_their_args_and_env() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"n1\"\nexecutable = \"@TN@\"\nnamespace = \"seg/w7\"\n\
         args = [\"--record\", \"{run_dir}/args.txt\", \"--print-env\", \"WHERE\", \"--print\", \"{name}/{node}/{namespace}\", \"--wait-for\", \"{run_dir}/sh.done\"]\n\
         ends_graph = true\n\
         [node.remaps]\n\"ego/cmd\" = \"ego/cmd_raw\"\n\
         [node.env]\nWHERE = \"{run_dir}/x\"\n\
         [node.params]\nk = 1\n\
         [[node]]\nname = \"sh\"\nexecutable = \"/bin/sh\"\nargs = [\"-c\", \"echo plain $0 {node}; touch {run_dir}/sh.done\"]\npass_common_args = false\nrequired = false\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let rd = run_dir(dir.path());
    let args = std::fs::read_to_string(rd.join("args.txt")).unwrap();
    let args: Vec<&str> = args.lines().collect();
    let expected_tail = [
        "--namespace".to_owned(),
        "seg/w7".to_owned(),
        "--zenoh-config".to_owned(),
        rd.join("zenoh/n1.json5").display().to_string(),
        "--params".to_owned(),
        rd.join("params/n1.toml").display().to_string(),
        "--remap".to_owned(),
        "ego/cmd=ego/cmd_raw".to_owned(),
    ];
    assert_eq!(args[args.len() - expected_tail.len()..], expected_tail, "{args:?}");
    assert_eq!(args[1], rd.join("args.txt").display().to_string());
    assert!(run.stdout.contains(&format!("WHERE={}/x", rd.display())), "{}", run.stdout);
    assert!(run.stdout.contains("t/n1/seg/w7"), "{}", run.stdout);
    assert!(run.stdout.contains("[sh] plain /bin/sh sh") || run.stdout.contains("[sh] plain sh sh"), "{}", run.stdout);
    let params = std::fs::read_to_string(rd.join("params/n1.toml")).unwrap();
    assert_eq!(params.trim(), "k = 1");
    assert!(rd.join("graph.toml").exists());
}

#[test]
fn sigint_stops_every_child_and_exits_130() {
    let dir = tempfile::tempdir().unwrap();
    let (pa, pb, pg) = (dir.path().join("a.pid"), dir.path().join("b.pid"), dir.path().join("g.pid"));
    let text = graph(&format!(
        "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nargs = [\"--pid-file\", \"{}\", \"--sleep\", \"30\"]\nends_graph = true\n\
         [[node]]\nname = \"b\"\nexecutable = \"@TN@\"\nargs = [\"--pid-file\", \"{}\", \"--grandchild\", \"{}\", \"--sleep\", \"30\"]\n",
        pa.display(),
        pb.display(),
        pg.display()
    ));
    let file = dir.path().join("graph.toml");
    std::fs::write(&file, text).unwrap();
    let rd = run_dir(dir.path());
    let running = start(dir.path(), &[file.to_str().unwrap(), "--run-dir", rd.to_str().unwrap()]);
    let pids = [read_pid(&pa), read_pid(&pb), read_pid(&pg)];
    assert!(pids.iter().all(|&p| alive(p)));
    let launcher = Pid::from_raw(running.child.id() as i32);
    kill(launcher, Signal::SIGINT).unwrap();
    let run = running.wait();
    assert_eq!(run.code, Some(130), "{}", run.stderr);
    assert!(run.stderr.contains("interrupted by SIGINT"), "{}", run.stderr);
    // The grandchild ignores SIGINT: it goes with its node's process group.
    wait_until("every node and grandchild gone", Duration::from_secs(10), || pids.iter().all(|&p| !alive(p)));
    assert!(log(dir.path(), "a").contains("testnode: stopping on signal"));
}

/// The supervisor is one event loop: six running nodes cost the launcher no threads
/// (it was three per node: an exit waiter and two output readers).
#[test]
fn the_launcher_needs_no_thread_per_node() {
    let dir = tempfile::tempdir().unwrap();
    let names = ["a", "b", "c", "d", "e", "f"];
    let mut body = String::new();
    for n in names {
        let pid = dir.path().join(format!("{n}.pid"));
        let _ = write!(
            body,
            "[[node]]\nname = \"{n}\"\nexecutable = \"@TN@\"\nargs = [\"--print\", \"up\", \"--pid-file\", \"{}\", \"--sleep\", \"30\"]\n",
            pid.display()
        );
    }
    body.push_str("ends_graph = true\n");
    let file = dir.path().join("graph.toml");
    std::fs::write(&file, graph(&body)).unwrap();
    let rd = run_dir(dir.path());
    let running = start(dir.path(), &[file.to_str().unwrap(), "--run-dir", rd.to_str().unwrap()]);
    for n in names {
        read_pid(&dir.path().join(format!("{n}.pid")));
    }
    let launcher = running.child.id();
    let threads = std::fs::read_dir(format!("/proc/{launcher}/task")).unwrap().count();
    kill(Pid::from_raw(launcher as i32), Signal::SIGINT).unwrap();
    let run = running.wait();
    assert_eq!(run.code, Some(130), "{}", run.stderr);
    // The main thread (the event loop) and the signal thread; a few to spare for the
    // runtime's internals, far below the 18 that threads per node would add.
    assert!(threads <= 4, "seg-launch runs {threads} threads for {} nodes", names.len());
}

#[test]
fn sigterm_is_an_interrupt_too() {
    let dir = tempfile::tempdir().unwrap();
    let pa = dir.path().join("a.pid");
    let text = graph(&format!(
        "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nargs = [\"--pid-file\", \"{}\", \"--sleep\", \"30\"]\nends_graph = true\n",
        pa.display()
    ));
    let file = dir.path().join("graph.toml");
    std::fs::write(&file, text).unwrap();
    let rd = run_dir(dir.path());
    let running = start(dir.path(), &[file.to_str().unwrap(), "--run-dir", rd.to_str().unwrap()]);
    let pid = read_pid(&pa);
    kill(Pid::from_raw(running.child.id() as i32), Signal::SIGTERM).unwrap();
    let run = running.wait();
    assert_eq!(run.code, Some(130), "{}", run.stderr);
    wait_until("node gone", Duration::from_secs(10), || !alive(pid));
}

#[test]
fn nodes_die_with_a_launcher_killed_by_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let pa = dir.path().join("a.pid");
    let text = graph(&format!(
        "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nargs = [\"--pid-file\", \"{}\", \"--ignore-sigint\", \"--sleep\", \"30\"]\nends_graph = true\n",
        pa.display()
    ));
    let file = dir.path().join("graph.toml");
    std::fs::write(&file, text).unwrap();
    let rd = run_dir(dir.path());
    let running = start(dir.path(), &[file.to_str().unwrap(), "--run-dir", rd.to_str().unwrap()]);
    let pid = read_pid(&pa);
    kill(Pid::from_raw(running.child.id() as i32), Signal::SIGKILL).unwrap();
    let run = running.wait();
    assert_eq!(run.code, None, "killed");
    wait_until("orphaned node gone", Duration::from_secs(10), || !alive(pid));
}

#[test]
fn node_ignoring_sigint_is_killed_after_the_grace_period() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nargs = [\"--wait-for\", \"{run_dir}/stubborn.ready\"]\nends_graph = true\n\
         [[node]]\nname = \"stubborn\"\nexecutable = \"@TN@\"\nargs = [\"--ignore-sigint\", \"--pid-file\", \"{run_dir}/stubborn.ready\", \"--sleep\", \"30\"]\nrequired = false\n",
    )
    .replacen("grace_period_s = 2", "grace_period_s = 0.5", 1);
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "an optional node may need SIGKILL: {}", run.stderr);
    assert!(run.stderr.contains("killed by SIGKILL (SIGKILL after the grace period)"), "{}", run.stderr);
    assert!(log(dir.path(), "stubborn").contains("the grace period is over: sending SIGKILL"));
}

#[test]
fn required_node_that_does_not_shut_down_cleanly_fails_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nargs = [\"--wait-for\", \"{run_dir}/recorder.ready\"]\nends_graph = true\n\
         [[node]]\nname = \"recorder\"\nexecutable = \"@TN@\"\nargs = [\"--exit-on-signal\", \"5\", \"--pid-file\", \"{run_dir}/recorder.ready\", \"--sleep\", \"30\"]\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    assert!(run.stderr.contains("required node `recorder` did not shut down cleanly: exit code 5"), "{}", run.stderr);
}

#[test]
fn start_after_orders_the_starts() {
    let dir = tempfile::tempdir().unwrap();
    let order = dir.path().join("order");
    let o = order.display();
    let text = graph(&format!(
        "[[node]]\nname = \"last\"\nexecutable = \"@TN@\"\nargs = [\"--append\", \"{o}\", \"last\", \"--wait-for\", \"{{run_dir}}/first.ready\", \"--wait-for\", \"{{run_dir}}/middle.ready\"]\nends_graph = true\nstart_after = [\"first\", \"middle\"]\n\
         [[node]]\nname = \"middle\"\nexecutable = \"@TN@\"\nargs = [\"--append\", \"{o}\", \"middle\", \"--pid-file\", \"{{run_dir}}/middle.ready\", \"--sleep\", \"30\"]\nstart_after = [\"first\"]\n\
         [[node]]\nname = \"first\"\nexecutable = \"@TN@\"\nargs = [\"--append\", \"{o}\", \"first\", \"--pid-file\", \"{{run_dir}}/first.ready\", \"--sleep\", \"30\"]\n"
    ));
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let started = run
        .stderr
        .lines()
        .filter_map(|l| l.split("started `").nth(1))
        .map(|r| r.split('`').next().unwrap().to_owned())
        .collect::<Vec<_>>();
    assert_eq!(started, ["first", "middle", "last"], "{}", run.stderr);
    assert!(std::fs::read_to_string(order).unwrap().lines().count() == 3);
}

#[test]
fn graph_end_stops_nodes_in_reverse_start_order() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"main\"\nexecutable = \"@TN@\"\nends_graph = true\nstart_after = [\"recorder\", \"lidar\"]\n\
         args = [\"--wait-for\", \"{run_dir}/recorder.ready\", \"--wait-for\", \"{run_dir}/lidar.ready\"]\n\
         [[node]]\nname = \"lidar\"\nexecutable = \"@TN@\"\nstart_after = [\"recorder\"]\n\
         args = [\"--on-stop-append\", \"{run_dir}/stops\", \"lidar\", \"--pid-file\", \"{run_dir}/lidar.ready\", \"--sleep\", \"30\"]\n\
         [[node]]\nname = \"recorder\"\nexecutable = \"@TN@\"\n\
         args = [\"--on-stop-append\", \"{run_dir}/stops\", \"recorder\", \"--pid-file\", \"{run_dir}/recorder.ready\", \"--sleep\", \"30\"]\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let stops = std::fs::read_to_string(run_dir(dir.path()).join("stops")).unwrap();
    assert_eq!(stops, "lidar\nrecorder\n", "the recorder, started first, is stopped last");
}

/// The library without the binary: a stop handle interrupts a supervisor in-process.
#[test]
fn in_process_supervisor_stops_on_its_handle() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nargs = [\"--print\", \"hi\", \"--sleep\", \"30\"]\nends_graph = true\n",
    );
    let file = dir.path().join("graph.toml");
    std::fs::write(&file, text).unwrap();
    let options = LoadOptions {
        run_dir: Some(run_dir(dir.path())),
        executables: ExecutableLookup::Resolve { dirs: vec![], search_path: false },
        ..LoadOptions::default()
    };
    let graph = g::load(&file, &[], &options).unwrap();
    assert_eq!(graph.nodes[0].executable, TESTNODE);
    let plan = LaunchPlan::new(graph).unwrap();
    plan.write_files().unwrap();
    let out = SharedBuffer::default();
    let console = Arc::new(Console::new(Box::new(out.clone()), Box::new(std::io::sink()), false, false));
    let supervisor = Supervisor::new(plan, console).unwrap();
    let stop = supervisor.stop_handle();
    let watcher = {
        let out = out.clone();
        std::thread::spawn(move || {
            wait_until("the node's first line", Duration::from_secs(20), || out.contents().contains("[a] hi"));
            stop.interrupt(Signal::SIGINT as i32);
        })
    };
    let report = supervisor.run();
    watcher.join().unwrap();
    assert_eq!(report.outcome, Outcome::Interrupted { signal: Signal::SIGINT as i32 });
    assert_eq!(report.exit_code(), 130);
    assert_eq!(report.nodes[0].status, Some(ExitKind::Code(0)));
    assert!(report.nodes[0].stopped);
    assert!(report.nodes[0].pids.iter().all(|&p| !alive(p)));
}
