//! `seg-bag info`: what a recording holds.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use seg_msgs::topics::suffix;
use seg_msgs::{EpisodeEvent, Message, Outcome, TaskType};
use serde::Serialize;

use crate::error::BagError;
use crate::reader::{Bag, FileState};
use crate::writer::MALFORMED_PREFIX;

/// One file of the recording.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FileRow {
    /// Its path.
    pub path: String,
    /// Size, bytes.
    pub size_bytes: u64,
    /// MCAP profile.
    pub profile: String,
    /// Whether it has its summary (was closed cleanly).
    pub finalised: bool,
    /// For an unfinalised file: bytes at the end that are not a complete record.
    pub lost_bytes: u64,
    /// For an unfinalised file: why reading stopped.
    pub note: Option<String>,
    /// Chunks.
    pub chunks: usize,
    /// Messages.
    pub messages: u64,
    /// Metadata record names.
    pub metadata: Vec<String>,
}

/// One topic.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct TopicRow {
    /// The topic.
    pub topic: String,
    /// Its type (schema name; or declared type, for schema-less channels).
    pub type_name: String,
    /// Whether its channels have a schema.
    pub has_schema: bool,
    /// Messages.
    pub count: u64,
}

/// One episode, from the `/episode` events.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRow {
    /// Episode number.
    pub episode: u32,
    /// Task type: `i`, `ii` or `iii` (`?` for an invalid value).
    pub task_type: String,
    /// EV target slot (`S15` is 15).
    pub ev_slot: u8,
    /// Scenario seed.
    pub seed: u64,
    /// Outcome (`success`, `target_failure`, `collision`, `timeout`, `aborted`), or
    /// `None` when the recording has no end event for it.
    pub outcome: Option<String>,
    /// Sim time of the start event, seconds.
    pub start_s: f64,
    /// Sim time of the end event, seconds.
    pub end_s: Option<f64>,
    /// Duration from the end event's metrics, seconds.
    pub duration_s: Option<f64>,
    /// Ticks, from the end event.
    pub ticks: Option<u32>,
}

/// Everything `seg-bag info` shows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BagInfo {
    /// The path opened.
    pub path: String,
    /// Its files.
    pub files: Vec<FileRow>,
    /// Its topics, sorted.
    pub topics: Vec<TopicRow>,
    /// Messages in all.
    pub messages: u64,
    /// Messages on `/_malformed/...` channels (payloads that did not decode as their
    /// topic's type when recorded).
    pub malformed: u64,
    /// Sim time of the first message, seconds.
    pub start_s: Option<f64>,
    /// Sim time of the last message, seconds.
    pub end_s: Option<f64>,
    /// Sim-time span (per file, summed), seconds.
    pub duration_s: f64,
    /// Episodes, in order.
    pub episodes: Vec<EpisodeRow>,
    /// Episodes per outcome (`running` for those without an end event).
    pub outcomes: BTreeMap<String, u64>,
    /// `/episode` payloads that did not decode.
    pub bad_episode_events: u64,
}

/// The snake-case name of an outcome.
pub fn outcome_name(o: Outcome) -> &'static str {
    match o {
        Outcome::Success => "success",
        Outcome::TargetFailure => "target_failure",
        Outcome::Collision => "collision",
        Outcome::Timeout => "timeout",
        Outcome::Aborted => "aborted",
    }
}

impl EpisodeRow {
    fn started(e: &EpisodeEvent, start_s: f64) -> Self {
        Self {
            episode: e.episode,
            task_type: TaskType::try_from(e.scenario.task_type).map_or("?", TaskType::roman).to_owned(),
            ev_slot: e.scenario.ev_slot,
            seed: e.scenario.seed,
            outcome: None,
            start_s,
            end_s: None,
            duration_s: None,
            ticks: None,
        }
    }
}

fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

impl BagInfo {
    /// Gathers the info of an opened recording (reads the `/episode` channel).
    pub fn of(bag: &Bag) -> Result<Self, BagError> {
        let mut files = Vec::new();
        let mut start: Option<u64> = None;
        let mut end: Option<u64> = None;
        let mut duration_s = 0.0;
        for f in bag.files() {
            let (lost_bytes, note) = match f.state() {
                FileState::Finalised => (0, None),
                FileState::Unfinalised { lost_bytes, reason } => (*lost_bytes, Some(reason.clone())),
            };
            if let Some((a, b)) = f.time_range() {
                start = Some(start.map_or(a, |s| s.min(a)));
                end = Some(end.map_or(b, |e| e.max(b)));
                // A summary may say the last message came before the first.
                duration_s += secs(b.saturating_sub(a));
            }
            files.push(FileRow {
                path: f.path().display().to_string(),
                size_bytes: std::fs::metadata(f.path()).map_or(0, |m| m.len()),
                profile: f.profile().to_owned(),
                finalised: note.is_none(),
                lost_bytes,
                note,
                chunks: f.chunk_count(),
                messages: f.message_count(),
                metadata: f.metadata().iter().map(|(n, _)| n.clone()).collect(),
            });
        }
        let topics: Vec<TopicRow> = bag
            .topics()
            .into_iter()
            .map(|t| TopicRow {
                topic: t.topic,
                type_name: t.type_names.join(" | "),
                has_schema: t.has_schema,
                count: t.count,
            })
            .collect();
        let malformed = topics
            .iter()
            .filter(|t| t.topic.starts_with(MALFORMED_PREFIX))
            .map(|t| t.count)
            .fold(0, u64::saturating_add);

        let mut episodes: Vec<EpisodeRow> = Vec::new();
        let mut bad_episode_events = 0;
        let episode_topic = format!("/{}", suffix::EPISODE);
        if topics.iter().any(|t| t.topic == episode_topic && t.type_name == EpisodeEvent::TYPE_NAME) {
            for event in bag.read::<EpisodeEvent>(&episode_topic)? {
                let Ok(event) = event else {
                    bad_episode_events += 1;
                    continue;
                };
                let e = &event.msg;
                let t = secs(event.log_time_ns);
                if e.kind == EpisodeEvent::KIND_START {
                    episodes.push(EpisodeRow::started(e, t));
                } else if e.kind == EpisodeEvent::KIND_END {
                    // An end without its start (recording began mid-episode) still counts.
                    if !episodes.iter().any(|r| r.episode == e.episode && r.end_s.is_none()) {
                        episodes.push(EpisodeRow::started(e, t));
                    }
                    if let Some(row) = episodes.iter_mut().rev().find(|r| r.episode == e.episode && r.end_s.is_none()) {
                        row.outcome = Some(match e.outcome() {
                            Ok(Some(o)) => outcome_name(o).to_owned(),
                            Ok(None) => "none".to_owned(),
                            Err(_) => format!("invalid({})", e.outcome),
                        });
                        row.end_s = Some(t);
                        row.duration_s = Some(e.metrics.duration_s);
                        row.ticks = Some(e.ticks);
                    }
                } else {
                    bad_episode_events += 1;
                }
            }
        }
        let mut outcomes = BTreeMap::new();
        for e in &episodes {
            *outcomes.entry(e.outcome.clone().unwrap_or_else(|| "running".to_owned())).or_insert(0) += 1;
        }
        Ok(Self {
            path: bag.path().display().to_string(),
            files,
            topics,
            messages: bag.message_count(),
            malformed,
            start_s: start.map(secs),
            end_s: end.map(secs),
            duration_s,
            episodes,
            outcomes,
            bad_episode_events,
        })
    }

    /// The human-readable report (what `seg-bag info` prints without `--json`).
    pub fn render_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "recording: {}", self.path);
        for f in &self.files {
            let state = if f.finalised {
                "finalised".to_owned()
            } else {
                format!("UNFINALISED, {} bytes lost at the end: {}", f.lost_bytes, f.note.as_deref().unwrap_or(""))
            };
            let _ = writeln!(
                s,
                "file:      {} ({} bytes, profile {:?}, {} chunks, {} messages, {state})",
                f.path, f.size_bytes, f.profile, f.chunks, f.messages
            );
            if !f.metadata.is_empty() {
                let _ = writeln!(s, "metadata:  {}", f.metadata.join(", "));
            }
        }
        let span = match (self.start_s, self.end_s) {
            (Some(a), Some(b)) => {
                format!("{a:.3} s .. {b:.3} s (sim time), {:.3} s", self.duration_s)
            }
            _ => "empty".to_owned(),
        };
        let _ = writeln!(s, "messages:  {} ({} malformed)", self.messages, self.malformed);
        let _ = writeln!(s, "time:      {span}");
        let _ = writeln!(s);
        let w_topic = self.topics.iter().map(|t| t.topic.len()).max().unwrap_or(5).max(5);
        let w_type = self.topics.iter().map(|t| t.type_name.len()).max().unwrap_or(4).max(4);
        let _ = writeln!(s, "{:<w_topic$}  {:<w_type$}  {:>9}", "topic", "type", "messages");
        for t in &self.topics {
            let ty = if t.has_schema { t.type_name.clone() } else { format!("{} (no schema)", t.type_name) };
            let _ = writeln!(s, "{:<w_topic$}  {:<w_type$}  {:>9}", t.topic, ty, t.count);
        }
        if !self.episodes.is_empty() {
            let _ = writeln!(s);
            let _ = writeln!(
                s,
                "{:>7}  {:>4}  {:>4}  {:<14}  {:>10}  {:>6}  {:>10}",
                "episode", "task", "slot", "outcome", "duration", "ticks", "start"
            );
            for e in &self.episodes {
                let _ = writeln!(
                    s,
                    "{:>7}  {:>4}  {:>4}  {:<14}  {:>10}  {:>6}  {:>10}",
                    e.episode,
                    e.task_type,
                    format!("S{}", e.ev_slot),
                    e.outcome.as_deref().unwrap_or("(running)"),
                    e.duration_s.map_or_else(|| "-".to_owned(), |d| format!("{d:.1} s")),
                    e.ticks.map_or_else(|| "-".to_owned(), |t| t.to_string()),
                    format!("{:.1} s", e.start_s),
                );
            }
            let summary: Vec<String> = self.outcomes.iter().map(|(k, v)| format!("{k} {v}")).collect();
            let _ = writeln!(s, "episodes:  {} ({})", self.episodes.len(), summary.join(", "));
        }
        if self.bad_episode_events > 0 {
            let _ = writeln!(s, "warning:   {} /episode payloads did not decode", self.bad_episode_events);
        }
        s
    }
}
