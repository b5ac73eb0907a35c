//! A node written in Python joins the lock-step graph: `examples/python/replay_driver.py`
//! (eclipse-zenoh, mcap-ros2-support from the project venv) drives the EV by replaying
//! the commands of a recording. The collect graph records 3 episodes (one per task type,
//! S15, the noisy expert); the replay graph (`examples/python/replay.toml`: sim, lidar,
//! the Python driver, the OV expert, the recorder) runs the same episode list, and every
//! episode ends as recorded: the same outcome, ticks, executed actions and final poses.
//! Fails, naming scripts/setup.sh, when the venv is missing.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_e2e_tests::{Proc, node_binaries, read_run_summary, temp_dir};
use std::path::Path;
use std::time::Duration;

fn launch(bins: &seg_e2e_tests::Binaries, repo: &Path, dir: &Path, name: &str, args: &[String]) -> String {
    let mut p = Proc::spawn_in(name, &bins.launch, args, dir, Some(repo)).unwrap();
    let status = p.wait_timeout(Duration::from_mins(5)).unwrap();
    let log = p.log_text();
    assert!(status.is_some_and(|s| s.success()), "{name}: {status:?}\n{log}");
    log
}

#[test]
fn a_python_replay_driver_reproduces_the_recorded_episodes() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let python = repo.join(".venv/bin/python");
    assert!(python.is_file(), "{} is missing: run scripts/setup.sh (it installs eclipse-zenoh)", python.display());
    let bins = node_binaries().unwrap();
    let dir = temp_dir("python-node").unwrap();
    let (collect, replay) = (dir.join("collect"), dir.join("replay"));
    let list = ["--set", "sim.episodes_per_cell=1", "--set", "sim.slots=[15]", "--set", "sim.seed=5"];
    let mut args: Vec<String> = vec![repo.join("launch/collect.toml").display().to_string()];
    args.extend(list.iter().map(|s| (*s).to_owned()));
    args.extend(["--run-dir".to_owned(), collect.display().to_string()]);
    launch(&bins, &repo, &dir, "collect", &args);

    let mut args: Vec<String> = vec!["examples/python/replay.toml".to_owned()];
    args.extend(list.iter().map(|s| (*s).to_owned()));
    args.extend([
        "--set".to_owned(),
        format!("replay.recording={}", collect.join("collect.mcap").display()),
        "--run-dir".to_owned(),
        replay.display().to_string(),
    ]);
    launch(&bins, &repo, &dir, "replay", &args);

    let want = read_run_summary(&collect.join("summary.json")).unwrap();
    let got = read_run_summary(&replay.join("summary.json")).unwrap();
    assert_eq!(got.episodes.len(), 3);
    for (w, g) in want.episodes.iter().zip(&got.episodes) {
        let what = format!("episode {} (type {}, seed {})", w.episode, w.task_type, w.seed);
        assert_eq!((g.seed, g.task_type, g.slot), (w.seed, w.task_type, w.slot), "{what}");
        assert_eq!((&g.outcome, g.ticks), (&w.outcome, w.ticks), "{what}");
        assert_eq!(g.ev_actions, w.ev_actions, "{what}: executed actions");
        assert_eq!((g.ev_final, g.ov_final), (w.ev_final, w.ov_final), "{what}: final poses");
    }
    // The Python node saw every state and answered each from the recording.
    let log = std::fs::read_to_string(replay.join("logs/replay.log")).unwrap();
    let ticks: u32 = want.episodes.iter().map(|e| e.ticks).sum();
    let line = format!("{ticks} commands published for {ticks} states (0 without a recorded command, 0 malformed)");
    assert!(log.contains(&line), "expected `{line}` in the replay node's log:\n{log}");
}
