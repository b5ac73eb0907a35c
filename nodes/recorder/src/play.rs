//! `seg-bag play`: republish a recording into zenoh in sim-time order, paced by its
//! log times.

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use seg_node::Shutdown;
use serde::Serialize;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::RecordError;
use seg_bag::reader::Bag;
use seg_bag::writer::MALFORMED_PREFIX;

/// How to play.
#[derive(Clone, Debug, PartialEq)]
pub struct PlayOptions {
    /// Speed: 1 = real time (sim time), 2 = twice as fast, 0 = as fast as possible.
    pub rate: f64,
    /// Only these topics (`/ego/state`, ...); empty = every topic except the
    /// `/_malformed/...` channels.
    pub topics: Vec<String>,
    /// Namespace to publish under (`/ego/state` -> `{namespace}/ego/state`).
    pub namespace: String,
    /// Start over at the end, until shutdown.
    pub repeat: bool,
}

impl Default for PlayOptions {
    fn default() -> Self {
        Self { rate: 1.0, topics: Vec::new(), namespace: seg_msgs::topics::DEFAULT_NAMESPACE.to_owned(), repeat: false }
    }
}

/// What [`play`] published.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PlayReport {
    /// Messages published.
    pub messages: u64,
    /// Per key expression.
    pub per_key: BTreeMap<String, u64>,
    /// Passes over the recording (more than 1 with `repeat`).
    pub passes: u64,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Whether shutdown ended it.
    pub interrupted: bool,
}

/// The key expression a recorded topic is published on.
pub fn key_for(namespace: &str, topic: &str) -> String {
    format!("{}/{}", namespace.trim_end_matches('/'), topic.trim_start_matches('/'))
}

/// Publishes the messages of `bag` on `session` (reliable, blocking congestion
/// control), file by file, each in log-time order, sleeping so that wall time follows
/// log time divided by `rate`. Returns early when `shutdown` is triggered.
pub fn play(
    bag: &Bag,
    session: &zenoh::Session,
    options: &PlayOptions,
    shutdown: &Shutdown,
) -> Result<PlayReport, RecordError> {
    let topics: Vec<&str> = options.topics.iter().map(String::as_str).collect();
    let started = Instant::now();
    let mut report = PlayReport::default();
    let mut publishers: HashMap<String, zenoh::pubsub::Publisher<'static>> = HashMap::new();
    // Wall-clock origin of the current pass, and the log time it maps to.
    let mut origin: Option<(Instant, u64)> = None;
    loop {
        report.passes += 1;
        let messages = if topics.is_empty() { bag.messages() } else { bag.messages_on(&topics)? };
        let mut last_log: Option<u64> = None;
        for m in messages {
            let m = m?;
            if topics.is_empty() && m.topic().starts_with(MALFORMED_PREFIX) {
                continue;
            }
            // A new file (or pass) whose times go back restarts the clock.
            if last_log.is_some_and(|l| m.log_time_ns < l) {
                origin = None;
            }
            last_log = Some(m.log_time_ns);
            if options.rate > 0.0 {
                let (wall0, log0) = *origin.get_or_insert((Instant::now(), m.log_time_ns));
                let offset = m.log_time_ns.saturating_sub(log0) as f64 * 1e-9 / options.rate;
                let due = wall0 + Duration::try_from_secs_f64(offset).unwrap_or(Duration::MAX);
                let now = Instant::now();
                if due > now && shutdown.wait_timeout(due - now) {
                    report.interrupted = true;
                    break;
                }
            }
            if shutdown.is_triggered() {
                report.interrupted = true;
                break;
            }
            let key = key_for(&options.namespace, m.topic());
            if !publishers.contains_key(&key) {
                let publisher = session
                    .declare_publisher(key.clone())
                    .congestion_control(CongestionControl::Block)
                    .wait()
                    .map_err(|e| seg_node::NodeError::zenoh(format!("declaring publisher on `{key}`"), e))?;
                publishers.insert(key.clone(), publisher);
            }
            if let Some(publisher) = publishers.get(&key) {
                publisher
                    .put(m.data)
                    .wait()
                    .map_err(|e| seg_node::NodeError::zenoh(format!("publishing on `{key}`"), e))?;
            }
            report.messages += 1;
            *report.per_key.entry(key).or_insert(0) += 1;
        }
        origin = None;
        if report.interrupted || !options.repeat {
            break;
        }
    }
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}
