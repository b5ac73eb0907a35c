//! Saved `.rrd` files, read back with the rerun Python SDK (rerun-sdk==0.36.3 in the
//! project venv): one from a live one-episode graph run watched by the `seg-viewer`
//! process, one converted from that run's MCAP recording by `seg-bag play --rerun`, and
//! one from the committed `recordings/sample.mcap`. The project venv (scripts/setup.sh)
//! must import rerun 0.36.3: without it the tests fail, naming the remedy.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use seg_e2e_tests::{Graph, GraphSpec, Proc, node_binaries, read_run_summary, temp_dir, workspace_binary};
use seg_viewer::entities as ent;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

/// The venv's python, which must import rerun 0.36.3 (scripts/setup.sh installs it).
fn rerun_python() -> PathBuf {
    let py = workspace_root().join(".venv/bin/python");
    assert!(py.exists(), "{} is missing: run scripts/setup.sh (it installs rerun-sdk==0.36.3)", py.display());
    let out = Command::new(&py).args(["-c", "import rerun; print(rerun.__version__)"]).output().unwrap();
    assert!(
        out.status.success(),
        "{} cannot import rerun (run scripts/setup.sh, or pip install rerun-sdk==0.36.3): {}",
        py.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let version = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    assert_eq!(version, "0.36.3", "the venv's rerun-sdk must match the Rust SDK (0.36.3)");
    py
}

/// `rrd_summary.py FILE` as JSON.
fn summary(py: &Path, rrd: &Path) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rrd_summary.py");
    let out = Command::new(py).arg(&script).arg(rrd).output().unwrap();
    assert!(out.status.success(), "rrd_summary.py {} failed: {}", rrd.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn rows(s: &Value, path: &str) -> u64 {
    s["entities"][path]["rows"].as_u64().unwrap_or(0)
}

fn static_rows(s: &Value, path: &str) -> u64 {
    s["entities"][path]["static_rows"].as_u64().unwrap_or(0)
}

/// What every seg-parking `.rrd` of whole episodes with an OV must hold.
fn check_common(s: &Value, what: &str, episodes: u64) {
    assert_eq!(s["recordings"][0]["application_id"], "seg_parking", "{what}: application id");
    assert!(s["blueprints"].as_u64().unwrap() >= 1, "{what}: no blueprint store");
    for path in ent::PER_EPISODE {
        assert!(s["entities"].get(*path).is_some(), "{what}: entity {path} missing; entities: {:?}", s["entities"]);
    }
    // The static lot: 32 slots with numbers, walls; logged once.
    for path in [ent::SLOTS, ent::SLOT_NUMBERS, ent::WALLS] {
        assert_eq!(static_rows(s, path), 1, "{what}: {path} static rows");
    }
    // The per-tick entities' style (colour, radius, label, draw order), logged once: their
    // rows (sent in chunks) carry the geometry only.
    for path in [ent::EV, ent::OV, ent::LIDAR_HITS, ent::EV_TRAIL] {
        assert_eq!(static_rows(s, path), 1, "{what}: {path} style rows");
    }
    // The timelines of every per-tick entity.
    for path in [ent::EV, ent::LIDAR_HITS, ent::plots::EV_SPEED, ent::plots::REWARD_TOTAL] {
        let timelines = s["entities"][path]["timelines"].as_array().unwrap();
        for t in ["sim_time", "tick", "episode"] {
            assert!(timelines.iter().any(|v| v == t), "{what}: {path} lacks timeline {t}: {timelines:?}");
        }
    }
    // START and END of each episode as text; the outcome label cleared at START, set at END.
    assert_eq!(rows(s, ent::EPISODES_LOG), 2 * episodes, "{what}: episode log rows");
    assert_eq!(rows(s, ent::OUTCOME), 2 * episodes, "{what}: outcome rows");
    assert_eq!(rows(s, ent::PARKED), episodes, "{what}: parked-car rows");
    assert_eq!(rows(s, ent::TARGET_EV), episodes, "{what}: EV target rows");
}

/// Per-tick entities: one row per tick.
const PER_TICK: &[&str] = &[
    ent::EV,
    ent::OV,
    ent::LIDAR_HITS,
    ent::plots::EV_SPEED,
    ent::plots::EV_STEER,
    ent::plots::EV_ACCEL,
    ent::plots::EV_GEAR,
    ent::plots::OV_SPEED,
    ent::plots::CMD_ACCEL,
    ent::plots::REWARD_TOTAL,
    ent::plots::REWARD_PROGRESS,
    ent::plots::DISTANCE,
];

#[test]
fn live_graph_and_its_recording_give_the_same_rrd() {
    let py = rerun_python();
    let bins = node_binaries().unwrap();
    let viewer = PathBuf::from(env!("CARGO_BIN_EXE_seg-viewer"));
    let dir = temp_dir("viewer-rrd").unwrap();
    let summary_path = dir.join("summary.json");
    let spec = GraphSpec {
        namespace: "viewer/w0".into(),
        sim_sets: vec![
            "task_types=[\"ii\"]".into(),
            "slots=[15]".into(),
            "episodes_per_cell=1".into(),
            "seed=1".into(),
            "recorder=recorder".into(),
            "participants=[\"viewer\"]".into(),
            format!("summary_path={:?}", summary_path.display().to_string()),
        ],
        epsilon: 0.2,
        with_nodes: true,
    };
    let mut graph = Graph::start(&bins, &spec, &dir).unwrap();
    let node_args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = extra.iter().map(|s| (*s).to_owned()).collect();
        a.extend(
            ["--namespace", "viewer/w0", "--listen", "tcp/127.0.0.1:0", "--connect", graph.endpoint.as_str()]
                .map(str::to_owned),
        );
        a
    };
    let mcap = dir.join("run.mcap");
    let live_rrd = dir.join("live.rrd");
    let viewer_summary = dir.join("viewer-summary.json");
    let publishers = "sim,lidar,ego_expert,ov_expert";
    let mut recorder = Proc::spawn(
        "recorder",
        &bins.bag,
        &node_args(&["record", "--out", mcap.to_str().unwrap(), "--announce-after", publishers]),
        &dir,
    )
    .unwrap();
    let mut live = Proc::spawn(
        "viewer",
        &viewer,
        &node_args(&[
            "node",
            "--nice",
            "19",
            "--save",
            live_rrd.to_str().unwrap(),
            "--announce-after",
            publishers,
            "--set",
            &format!("summary_path={:?}", viewer_summary.display().to_string()),
        ]),
        &dir,
    )
    .unwrap();
    let status = graph.finish(Duration::from_mins(5)).unwrap();
    assert!(status.success(), "the sim failed:\n{}", graph.sim.log_text());
    let st = live.interrupt(Duration::from_secs(30)).unwrap().expect("viewer did not stop");
    assert!(st.success(), "viewer failed:\n{}", live.log_text());
    let st = recorder.interrupt(Duration::from_secs(30)).unwrap().expect("recorder did not stop");
    assert!(st.success(), "recorder failed:\n{}", recorder.log_text());
    let ticks = read_run_summary(&summary_path).unwrap().ticks;
    assert!(ticks > 10, "a one-episode run of {ticks} ticks");

    // Nothing lost: the viewer announced only once every publisher had answered its
    // readiness query, so each knew the viewer's subscriptions before the first tick.
    let counts: Value = serde_json::from_str(&std::fs::read_to_string(&viewer_summary).unwrap()).unwrap();
    assert_eq!(counts["total_lost"], 0, "the viewer lost messages: {counts}\n{}", live.log_text());
    for topic in ["ego/state", "ego/scan", "ego/cmd", "ego/expert", "ov/state", "ov/expert", "status"] {
        assert_eq!(counts["logged"][topic].as_u64(), Some(ticks), "viewer: {topic} messages: {counts}");
    }
    // The live view: exactly one row per tick for the per-tick entities.
    let s = summary(&py, &live_rrd);
    check_common(&s, "live", 1);
    for path in PER_TICK {
        assert_eq!(rows(&s, path), ticks, "live: {path} rows (ticks {ticks})\n{}", live.log_text());
    }
    // The trail: cleared at START, then one row per 5 cm moved (at most one per tick).
    assert!(
        rows(&s, ent::EV_TRAIL) > 10 && rows(&s, ent::EV_TRAIL) <= ticks + 1,
        "live: trail rows {}",
        rows(&s, ent::EV_TRAIL)
    );
    assert!((1..=ticks).contains(&rows(&s, ent::EV_PLAN)), "live: plan rows {}", rows(&s, ent::EV_PLAN));

    // The recording, converted without the stack: the same picture.
    let rec_rrd = dir.join("recording.rrd");
    let out = Command::new(&bins.bag)
        .args(["play", mcap.to_str().unwrap(), "--rerun", "--save", rec_rrd.to_str().unwrap()])
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    assert!(out.status.success(), "seg-bag play --rerun failed: {}", String::from_utf8_lossy(&out.stderr));
    let r = summary(&py, &rec_rrd);
    check_common(&r, "recording", 1);
    for path in PER_TICK {
        // The recorder, too, announced after every publisher's readiness answer.
        assert_eq!(rows(&r, path), ticks, "recording: {path} rows");
    }
}

/// Messages of `topic` in a `seg-bag info --json` answer.
fn topic_count(info: &Value, topic: &str) -> u64 {
    info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"].as_str().is_some_and(|n| n.ends_with(topic)))
        .map_or(0, |t| t["count"].as_u64().unwrap())
}

#[test]
fn committed_sample_recording_converts() {
    let sample = workspace_root().join("recordings/sample.mcap");
    assert!(sample.exists(), "{} is committed", sample.display());
    let py = rerun_python();
    let bins = node_binaries().unwrap();
    let dir = temp_dir("viewer-sample").unwrap();
    let rrd = dir.join("sample.rrd");
    let out = Command::new(&bins.bag)
        .args(["play", sample.to_str().unwrap(), "--rerun", "--save", rrd.to_str().unwrap()])
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    assert!(out.status.success(), "seg-bag play --rerun failed: {}", String::from_utf8_lossy(&out.stderr));
    let info = Command::new(&bins.bag).args(["info", sample.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(info.status.success());
    let info: Value = serde_json::from_slice(&info.stdout).unwrap();
    let episodes = info["episodes"].as_array().unwrap().len() as u64;
    let states = topic_count(&info, "ego/state");
    let ov_states = topic_count(&info, "ov/state");
    let scans = topic_count(&info, "ego/scan");
    let statuses = topic_count(&info, "status");
    let cmds = topic_count(&info, "ego/cmd");
    // recordings/README.md: 6 episodes (2 of each type i, ii, iii), 1 626 ticks.
    assert_eq!(episodes, 6, "sample episodes\n{info}");
    assert_eq!(states, 1626, "sample ego states\n{info}");
    assert!(ov_states > 0, "the sample has episodes with an OV");

    let s = summary(&py, &rrd);
    check_common(&s, "sample", episodes);
    // Every message of the per-tick topics is one row.
    for (path, n) in [
        (ent::EV, states),
        (ent::plots::EV_SPEED, states),
        (ent::plots::EV_GEAR, states),
        (ent::plots::OV_SPEED, ov_states),
        (ent::LIDAR_HITS, scans),
        (ent::plots::REWARD_TOTAL, statuses),
        (ent::plots::DISTANCE, statuses),
        (ent::plots::CMD_ACCEL, cmds),
    ] {
        assert_eq!(rows(&s, path), n, "sample: {path} rows");
    }
    // The OV outline: one row per OV state, plus a clearing row at each START without an OV.
    let ov = rows(&s, ent::OV);
    assert!(ov > ov_states && ov <= ov_states + episodes, "sample: OV rows {ov}, OV states {ov_states}");
    let trail = rows(&s, ent::EV_TRAIL);
    assert!(trail > 10 * episodes && trail <= states + episodes, "sample: trail rows {trail}");
    // Every episode drives more than one trail piece (32 steps of 5 cm): the first piece
    // of each is logged once, to its own entity.
    assert_eq!(rows(&s, &format!("{}/0", ent::EV_TRAIL)), episodes, "sample: first trail piece rows");
    let pieces =
        s["entities"].as_object().unwrap().keys().filter(|k| k.starts_with(&format!("{}/", ent::EV_TRAIL))).count();
    assert!(pieces >= 2, "sample: trail pieces {pieces}");
}

/// `rerun rrd stats FILE` (the venv's rerun CLI): its "Footers" section.
fn footer_stats(rrd: &Path) -> String {
    let rerun = workspace_root().join(".venv/bin/rerun");
    let out = Command::new(&rerun).args(["rrd", "stats"]).arg(rrd).output().unwrap();
    assert!(out.status.success(), "rerun rrd stats {} failed: {}", rrd.display(), String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.split_once("Footers").map_or_else(|| panic!("no Footers section in:\n{text}"), |(_, f)| f.to_owned())
}

/// `--save-unindexed` (long runs: no chunk index kept in memory) writes the same rows as
/// `--save`, without the footer; `--save` writes the footer's index. Through `seg-viewer
/// replay` and `seg-bag play --rerun`.
#[test]
fn an_unindexed_rrd_holds_the_same_rows_without_the_footer() {
    let sample = workspace_root().join("recordings/sample.mcap");
    let py = rerun_python();
    let viewer = workspace_binary("seg-viewer").unwrap();
    let bag = node_binaries().unwrap().bag;
    let dir = temp_dir("viewer-unindexed").unwrap();
    let mut summaries = Vec::new();
    for flag in ["--save", "--save-unindexed"] {
        let rrd = dir.join(format!("sample{flag}.rrd"));
        // `seg-viewer replay --save`, and `seg-bag play --rerun --save-unindexed` (which
        // hands its sink flag on to seg-viewer replay).
        let mut cmd = Command::new(if flag == "--save" { &viewer } else { &bag });
        if flag == "--save" {
            cmd.args(["replay", sample.to_str().unwrap()]);
        } else {
            cmd.args(["play", sample.to_str().unwrap(), "--rerun"]);
        }
        let out = cmd.args([flag, rrd.to_str().unwrap()]).env("NO_COLOR", "1").output().unwrap();
        assert!(out.status.success(), "replay {flag} failed: {}", String::from_utf8_lossy(&out.stderr));
        let footers = footer_stats(&rrd);
        let indexed = footers.contains("num_chunks_indexed");
        assert_eq!(indexed, flag == "--save", "{flag}: footer index present: {indexed}\n{footers}");
        summaries.push(summary(&py, &rrd));
    }
    let (indexed, unindexed) = (&summaries[0], &summaries[1]);
    check_common(unindexed, "unindexed sample", 6);
    assert_eq!(indexed["entities"], unindexed["entities"], "the same entities and rows");
    assert!(rows(unindexed, ent::EV) > 0);
}

/// Live, the lidar's scan of an episode's first tick can reach the viewer before the
/// sim's START event: it is drawn once its state comes, not dropped by the START; and
/// the sim's and the lidar's links can be a hundred ticks apart either way.
#[test]
fn a_scan_that_comes_before_its_episodes_start_is_drawn() {
    use common::{enc, scan, start_event, state};
    let py = rerun_python();
    let dir = temp_dir("viewer-early-scan").unwrap();
    let rrd = dir.join("early.rrd");
    let ego = |tick: u32| state(tick, 2.0, seg_msgs::VehicleState::AGENT_EGO);
    {
        let rec = seg_viewer::open_stream(&seg_viewer::Sink::Save(rrd.clone()), "early scan").unwrap();
        let mut logger = seg_viewer::SceneLogger::new(rec, seg_viewer::ViewerOptions::default()).unwrap();
        logger.log_static().unwrap();
        logger.handle("ego/scan", &enc(&scan(0))).unwrap();
        logger.handle("episode", &enc(&start_event(seg_world::TaskType::I, 15))).unwrap();
        // The sim's link 100 ticks ahead of the lidar's (a viewer at low priority), then
        // the other way round.
        for tick in 0..100 {
            logger.handle("ego/state", &enc(&ego(tick))).unwrap();
        }
        for tick in 1..200 {
            logger.handle("ego/scan", &enc(&scan(tick))).unwrap();
        }
        for tick in 100..200 {
            logger.handle("ego/state", &enc(&ego(tick))).unwrap();
        }
        logger.flush(Duration::from_secs(10)).unwrap();
    }
    let s = summary(&py, &rrd);
    assert_eq!(rows(&s, ent::LIDAR_HITS), 200, "lidar hit rows (200 scans, the first before the START)");
    assert_eq!(rows(&s, ent::EV), 200, "EV rows");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped demo graph (`launch/demo.toml`: real-time sim, experts, viewer) runs to its
/// end with the viewer saving an `.rrd` instead of spawning a window, sped up 20x.
#[test]
fn demo_graph_runs_and_its_viewer_saves_every_tick() {
    let py = rerun_python();
    let bins = node_binaries().unwrap();
    let dir = temp_dir("viewer-demo").unwrap();
    let rrd = dir.join("demo.rrd");
    let run_dir = dir.join("run");
    let out = Command::new(&bins.launch)
        .arg(workspace_root().join("launch/demo.toml"))
        .args(["--set", &format!("viewer.sink=save:{}", rrd.display())])
        .args(["--set", "sim.realtime_rate=20", "--set", "sim.task_types=[\"ii\"]", "--set", "sim.slots=[15]"])
        .arg("--run-dir")
        .arg(&run_dir)
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "seg-launch launch/demo.toml failed:\n{log}");
    let s = summary(&py, &rrd);
    check_common(&s, "demo", 1);
    let viewer_log = std::fs::read_to_string(run_dir.join("logs/viewer.log")).unwrap();
    // The viewer announced (so the sim started) only once it heard every publisher.
    let waited = viewer_log.find("waiting for these tokens before announcing").expect("the viewer did not wait");
    assert!(viewer_log[waited..].lines().next().unwrap().contains("ov_expert"), "{viewer_log}");
    let states = rows(&s, ent::EV);
    assert!(states > 10, "demo: EV rows {states}\n{viewer_log}");
    for path in [ent::OV, ent::LIDAR_HITS, ent::plots::EV_SPEED, ent::plots::REWARD_TOTAL] {
        assert_eq!(rows(&s, path), states, "demo: {path} rows\n{viewer_log}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
