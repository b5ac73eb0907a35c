//! `SceneLogger` in-process, on a memory sink: what it counts, logs, skips and rejects.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{enc, header, scan, start_event, state};
use rerun::RecordingStreamBuilder;
use rerun::log::{Chunk, LogMsg};
use seg_msgs::VehicleState;
use seg_viewer::entities as ent;
use seg_viewer::{LogError, SceneLogger, ViewerOptions};
use seg_world::TaskType;
use std::collections::BTreeMap;

#[test]
fn logs_known_topics_counts_malformed_and_ignores_unknown() {
    let (rec, storage) = RecordingStreamBuilder::new("test").memory().unwrap();
    let mut logger = SceneLogger::new(rec, ViewerOptions { rays: true, ..ViewerOptions::default() }).unwrap();
    logger.log_static().unwrap();
    let after_static = storage.num_msgs();
    assert!(after_static > 0, "the static lot produced no rerun message");

    logger.handle("/episode", &enc(&start_event(TaskType::Ii, 15))).unwrap();
    // A scan before its state (as can happen in a recording), then the state, then the OV.
    logger.handle("ego/scan", &enc(&scan(0))).unwrap();
    logger.handle("ego/state", &enc(&state(0, 2.0, VehicleState::AGENT_EGO))).unwrap();
    logger.handle("ov/state", &enc(&state(0, 60.0, VehicleState::AGENT_OV))).unwrap();
    for tick in 1..5 {
        logger.handle("ego/state", &enc(&state(tick, 2.0 + 0.1 * f64::from(tick), VehicleState::AGENT_EGO))).unwrap();
        logger.handle("ego/scan", &enc(&scan(tick))).unwrap();
    }
    // Garbage on a known topic: an error naming the topic, counted, and the logger goes on.
    let err = logger.handle("ego/state", &[0, 1, 0, 0, 9, 9]).unwrap_err();
    assert!(matches!(&err, LogError::Malformed { topic, .. } if topic == "ego/state"), "{err}");
    assert!(err.to_string().contains("ego/state"), "{err}");
    logger.handle("ego/state", &enc(&state(5, 3.0, VehicleState::AGENT_EGO))).unwrap();
    // Topics the viewer does not draw.
    logger.handle("recorder/whatever", b"anything").unwrap();

    let stats = logger.stats().clone();
    assert_eq!(stats.logged.get("ego/state"), Some(&6));
    assert_eq!(stats.logged.get("ego/scan"), Some(&5));
    assert_eq!(stats.logged.get("ov/state"), Some(&1));
    assert_eq!(stats.logged.get("episode"), Some(&1));
    assert_eq!(stats.malformed.get("ego/state"), Some(&1));
    assert_eq!(stats.ignored.get("recorder/whatever"), Some(&1));
    assert_eq!(stats.total_logged(), 13);
    assert!(stats.summary().contains("malformed dropped: ego/state 1"), "{}", stats.summary());
    // Every row reaches the sink once the logger flushes (per-tick rows are buffered).
    logger.flush(std::time::Duration::from_secs(10)).unwrap();
    let rows = rows_per_entity(&storage);
    let row = |path: &str| rows.get(path).copied().unwrap_or_default();
    assert_eq!(row(ent::EV), (6, 1), "EV outline rows (temporal, static style)");
    assert_eq!(row(ent::LIDAR_HITS), (5, 1), "lidar hit rows, the first scan before its state");
    assert_eq!(row(ent::LIDAR_RAYS), (5, 1), "lidar ray rows");
    assert_eq!(row(ent::OV), (1, 1), "OV outline rows");
    assert_eq!(row(ent::plots::EV_SPEED), (6, 0), "EV speed rows");
    assert_eq!(row(ent::plots::OV_SPEED), (1, 0), "OV speed rows");
    assert_eq!(row(ent::EPISODES_LOG), (1, 0), "episode log rows");
}

/// (temporal rows, static rows) per entity path of what `storage` holds.
/// Live, the lidar's scans and the sim's events come over different links: the last
/// scans of an episode can come after the next episode's START. They still find their
/// ego states and are drawn; nothing is counted lost (the soak run's 34 of 4,097 before).
#[test]
fn scans_that_come_after_the_next_episodes_start_are_drawn_not_lost() {
    let (rec, storage) = RecordingStreamBuilder::new("test").memory().unwrap();
    let mut logger = SceneLogger::new(rec, ViewerOptions::default()).unwrap();
    logger.log_static().unwrap();
    let end = |episode: u32, ticks: u32, at: i64| seg_msgs::EpisodeEvent {
        header: header(at),
        episode,
        kind: seg_msgs::EpisodeEvent::KIND_END,
        ticks,
        ..start_event(TaskType::I, 15)
    };
    let ego = |tick: u32, episode: u32| VehicleState { episode, ..state(tick, 2.0, VehicleState::AGENT_EGO) };
    logger.handle("/episode", &enc(&start_event(TaskType::I, 15))).unwrap();
    for tick in 0..4 {
        logger.handle("ego/state", &enc(&ego(tick, 0))).unwrap();
    }
    for tick in 0..2 {
        logger.handle("ego/scan", &enc(&scan(tick))).unwrap();
    }
    logger.handle("/episode", &enc(&end(0, 4, 3))).unwrap();
    let second = seg_msgs::EpisodeEvent { header: header(4), episode: 1, ..start_event(TaskType::I, 16) };
    logger.handle("/episode", &enc(&second)).unwrap();
    // Episode 0's last two scans, late.
    for tick in 2..4 {
        logger.handle("ego/scan", &enc(&scan(tick))).unwrap();
    }
    for tick in 4..8 {
        logger.handle("ego/state", &enc(&ego(tick, 1))).unwrap();
        logger.handle("ego/scan", &enc(&scan(tick))).unwrap();
    }
    logger.handle("/episode", &enc(&end(1, 4, 7))).unwrap();
    logger.flush(std::time::Duration::from_secs(10)).unwrap();
    let stats = logger.stats().clone();
    assert_eq!(stats.logged.get("ego/scan"), Some(&8));
    assert!(stats.lost.is_empty(), "{}", stats.summary());
    let rows = rows_per_entity(&storage);
    assert_eq!(rows.get(ent::LIDAR_HITS).copied().unwrap_or_default().0, 8, "every scan drawn");
}

fn rows_per_entity(storage: &rerun::sink::MemorySinkStorage) -> BTreeMap<String, (usize, usize)> {
    let mut out: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for msg in storage.take() {
        if let LogMsg::ArrowMsg(_, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let e = out.entry(chunk.entity_path().to_string().trim_start_matches('/').to_owned()).or_default();
            if chunk.is_static() {
                e.1 += chunk.num_rows();
            } else {
                e.0 += chunk.num_rows();
            }
        }
    }
    out
}

#[test]
fn invalid_scenario_is_an_error_naming_the_episode() {
    let (rec, _storage) = RecordingStreamBuilder::new("test").memory().unwrap();
    let mut logger = SceneLogger::new(rec, ViewerOptions::default()).unwrap();
    let mut ev = start_event(TaskType::I, 16);
    ev.episode = 4;
    ev.scenario.ev_slot = 77;
    let err = logger.handle("episode", &enc(&ev)).unwrap_err();
    assert!(matches!(err, LogError::Scenario { episode: 4, .. }), "{err}");
    assert!(err.to_string().contains("episode 4"), "{err}");
    // Not counted as logged, and the next good START is fine.
    assert_eq!(logger.stats().total_logged(), 0);
    logger.handle("episode", &enc(&start_event(TaskType::I, 16))).unwrap();
    assert_eq!(logger.stats().total_logged(), 1);
}

#[test]
fn speed_colors_run_from_blue_to_red() {
    assert_eq!(seg_viewer::speed_color(0.0, 2.5), [48, 18, 160, 255]);
    assert_eq!(seg_viewer::speed_color(2.5, 2.5), [220, 30, 30, 255]);
    assert_eq!(seg_viewer::speed_color(-2.5, 2.5), [220, 30, 30, 255], "reverse: by magnitude");
    assert_eq!(seg_viewer::speed_color(9.0, 2.5), [220, 30, 30, 255], "clamped");
}

#[test]
fn sink_param_parses_and_rejects() {
    use seg_viewer::Sink;
    use seg_viewer::node::ViewerNodeParams;
    let p = |s: &str| ViewerNodeParams { sink: s.to_owned(), ..ViewerNodeParams::default() }.sink();
    assert_eq!(p("").unwrap(), None);
    assert_eq!(p("spawn").unwrap(), Some(Sink::Spawn { executable: None }));
    assert_eq!(p("save:/tmp/a.rrd").unwrap(), Some(Sink::Save("/tmp/a.rrd".into())));
    assert_eq!(p("save-unindexed:/tmp/a.rrd").unwrap(), Some(Sink::SaveUnindexed("/tmp/a.rrd".into())));
    assert_eq!(
        p("connect:rerun+http://127.0.0.1:9876/proxy").unwrap(),
        Some(Sink::Connect("rerun+http://127.0.0.1:9876/proxy".into()))
    );
    let e = p("file.rrd").unwrap_err().to_string();
    assert!(e.contains("param `sink`") && e.contains("file.rrd"), "{e}");
}
