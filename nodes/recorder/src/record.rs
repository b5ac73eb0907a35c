//! `seg-bag record`: the recorder node. Subscribes to every topic of the namespace
//! (`{ns}/**`) and writes one MCAP file (see the crate README for the layout and the
//! guarantees).
//!
//! [`Recorder`] is the logic without zenoh (what to record where, stamps, malformed
//! payloads, when an episode is completely written); [`run`] is the node around it:
//! raw subscriber, acknowledgement queryable, liveliness token, shutdown and drain.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::io::{Seek, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use seg_msgs::EpisodeEvent;
use seg_msgs::topics::{TopicKind, spec_for_suffix, suffix};
use seg_node::{AckServer, Node, RawEvent};
use serde::{Deserialize, Serialize};

use crate::RecordError;
use seg_bag::BagError;
use seg_bag::types::{TypeInfo, time_to_ns, type_info};
use seg_bag::writer::{BagWriter, ChannelId, ChannelKind, WriterOptions};

/// The recorder's params (its `--params` TOML table; every key optional).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderParams {
    /// Target uncompressed chunk size, KiB (*default* 512).
    pub chunk_size_kib: u64,
    /// Longest time a chunk stays open, seconds (*default* 1): bounds what a kill loses.
    pub max_chunk_age_s: f64,
    /// zstd level, 0 = zstd's default (*default* 0).
    pub compression_level: u32,
    /// How long after an episode's END event to wait for the rest of its per-tick
    /// messages before acknowledging it anyway, seconds (*default* 2).
    pub ack_grace_s: f64,
    /// At shutdown, keep receiving until nothing came for this long, milliseconds
    /// (*default* 200).
    pub drain_quiet_ms: u64,
    /// At shutdown, drain for at most this long, seconds (*default* 3).
    pub drain_max_s: f64,
    /// Seconds between progress lines in the log (*default* 10; 0 = none).
    pub progress_interval_s: f64,
    /// Write message indexes after each chunk (*default* true; false saves 16 bytes per
    /// message, e.g. for a small committed sample).
    pub message_indexes: bool,
}

impl Default for RecorderParams {
    fn default() -> Self {
        Self {
            chunk_size_kib: 512,
            max_chunk_age_s: 1.0,
            compression_level: 0,
            ack_grace_s: 2.0,
            drain_quiet_ms: 200,
            drain_max_s: 3.0,
            progress_interval_s: 10.0,
            message_indexes: true,
        }
    }
}

impl RecorderParams {
    /// The writer options these params give.
    pub fn writer_options(&self) -> WriterOptions {
        WriterOptions {
            chunk_size: self.chunk_size_kib.max(1) * 1024,
            max_chunk_age: secs(self.max_chunk_age_s),
            compression_level: self.compression_level,
            message_indexes: self.message_indexes,
            ..WriterOptions::default()
        }
    }
}

fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(Duration::MAX)
}

/// Per-topic counters.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct TopicCounts {
    /// Payloads that decoded as the topic's type.
    pub ok: u64,
    /// Payloads that did not (recorded under `/_malformed/...`).
    pub malformed: u64,
    /// Payloads of a topic not in the topic table (recorded without schema).
    pub unknown: u64,
}

/// What a recording session did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordReport {
    /// The file written.
    pub out: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Chunks written.
    pub chunks: u64,
    /// Per topic (`/ego/state`): counters.
    pub topics: BTreeMap<String, TopicCounts>,
    /// The last episode acknowledged as completely written.
    pub last_acked_episode: Option<u32>,
    /// Wall time from the first to the last message, seconds.
    pub active_s: f64,
    /// Size of the file, bytes.
    pub file_bytes: u64,
}

impl RecordReport {
    /// Payloads that did not decode, over all topics.
    pub fn malformed(&self) -> u64 {
        self.topics.values().map(|c| c.malformed).sum()
    }

    /// The one-line summary logged at shutdown.
    pub fn summary(&self) -> String {
        let rate = if self.active_s > 0.0 { self.messages as f64 / self.active_s } else { 0.0 };
        let mut line = format!(
            "recorded {} messages in {} chunks to {} ({} bytes, {rate:.0} msgs/s while active)",
            self.messages,
            self.chunks,
            self.out.display(),
            self.file_bytes
        );
        let bad: Vec<String> = self
            .topics
            .iter()
            .filter(|(_, c)| c.malformed > 0)
            .map(|(t, c)| format!("{t} {} (+{} malformed, kept under /_malformed)", c.ok, c.malformed))
            .collect();
        if !bad.is_empty() {
            line.push_str("; ");
            line.push_str(&bad.join(", "));
        }
        let unknown: Vec<String> =
            self.topics.iter().filter(|(_, c)| c.unknown > 0).map(|(t, c)| format!("{t} {}", c.unknown)).collect();
        if !unknown.is_empty() {
            line.push_str("; unknown topics (no schema): ");
            line.push_str(&unknown.join(", "));
        }
        line
    }
}

struct Route {
    channel: ChannelId,
    info: Option<TypeInfo>,
    malformed: Option<ChannelId>,
    per_tick: bool,
}

/// An END event waiting for the rest of its episode.
#[derive(Debug)]
struct PendingEnd {
    episode: u32,
    start_ns: u64,
    end_ns: u64,
    ticks: u32,
    deadline: Instant,
}

/// The recorder's logic over a [`BagWriter`], without zenoh.
///
/// Topic = the key with the namespace removed (`seg/w0/ego/state` -> `/ego/state`).
/// Known topics (seg-msgs topic table) get a channel with their type's schema; a
/// payload that does not decode as that type is kept on `/_malformed{topic}` (no
/// schema) and counted; unknown topics are kept without schema. Log time = publish
/// time = the payload's sim-time stamp, or for payloads without one (malformed,
/// unknown, stamp-less types) the latest sim time seen so far, so that the file stays
/// in sim-time order.
pub struct Recorder<W: Write + Seek> {
    writer: BagWriter<W>,
    out: PathBuf,
    routes: HashMap<String, Route>,
    counts: BTreeMap<String, TopicCounts>,
    sim_ns: u64,
    /// Per per-tick topic: stamps received and not yet acknowledged, with counts.
    stamps: HashMap<String, BTreeMap<u64, u32>>,
    starts: BTreeMap<u32, u64>,
    pending: VecDeque<PendingEnd>,
    acked: Option<u32>,
    ack_grace: Duration,
    warned_unknown: HashSet<String>,
    first_at: Option<Instant>,
    last_at: Option<Instant>,
}

impl<W: Write + Seek> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("out", &self.out).field("acked", &self.acked).finish_non_exhaustive()
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// A recorder writing to `writer` (`out` names the file in reports).
    pub fn new(writer: BagWriter<W>, out: impl Into<PathBuf>, params: &RecorderParams) -> Self {
        Self {
            writer,
            out: out.into(),
            routes: HashMap::new(),
            counts: BTreeMap::new(),
            sim_ns: 0,
            stamps: HashMap::new(),
            starts: BTreeMap::new(),
            pending: VecDeque::new(),
            acked: None,
            ack_grace: secs(params.ack_grace_s),
            warned_unknown: HashSet::new(),
            first_at: None,
            last_at: None,
        }
    }

    /// Writes a metadata record.
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<(), BagError> {
        self.writer.write_metadata(name, metadata)
    }

    fn route(&mut self, topic: &str, sfx: &str) -> Result<&mut Route, BagError> {
        if !self.routes.contains_key(topic) {
            let spec = spec_for_suffix(sfx).filter(|s| s.kind == TopicKind::Publication);
            let route = if let Some((spec, info)) = spec.and_then(|s| type_info(s.type_name).map(|i| (s, i))) {
                Route {
                    channel: self.writer.channel(topic, ChannelKind::Typed(info.type_name))?,
                    info: Some(info),
                    malformed: None,
                    per_tick: spec.suffix != suffix::EPISODE,
                }
            } else {
                if self.warned_unknown.insert(topic.to_owned()) {
                    tracing::warn!("{topic}: not in the topic table; recorded without schema");
                }
                Route {
                    channel: self.writer.channel(topic, ChannelKind::Untyped)?,
                    info: None,
                    malformed: None,
                    per_tick: false,
                }
            };
            self.routes.insert(topic.to_owned(), route);
        }
        self.routes.get_mut(topic).ok_or_else(|| BagError::UnknownChannel { path: self.out.clone(), id: 0 })
    }

    /// Records one payload received on the topic suffix `sfx` (the key after
    /// `{ns}/`, e.g. `ego/state`).
    pub fn record(&mut self, sfx: &str, payload: &[u8], now: Instant) -> Result<(), BagError> {
        self.first_at.get_or_insert(now);
        self.last_at = Some(now);
        let topic = format!("/{}", sfx.trim_start_matches('/'));
        let sim_ns = self.sim_ns;
        let route = self.route(&topic, sfx)?;
        let (channel, stamp, malformed_type) = match route.info {
            Some(info) => match info.inspect(payload) {
                Ok(stamp) => (route.channel, stamp.map(time_to_ns), None),
                Err(e) => {
                    tracing::warn!("{topic}: payload of {} bytes is not a {}: {e}", payload.len(), info.type_name);
                    (route.channel, None, Some(info.type_name))
                }
            },
            None => (route.channel, None, None),
        };
        let per_tick = route.per_tick;
        let has_info = route.info.is_some();
        let existing_malformed = route.malformed;
        let channel = match malformed_type {
            Some(ty) => {
                if let Some(c) = existing_malformed {
                    c
                } else {
                    let c = self.writer.channel(&topic, ChannelKind::Malformed(ty))?;
                    if let Some(r) = self.routes.get_mut(&topic) {
                        r.malformed = Some(c);
                    }
                    c
                }
            }
            None => channel,
        };
        let time = stamp.unwrap_or(sim_ns);
        self.sim_ns = self.sim_ns.max(time);
        self.writer.write(channel, time, time, payload)?;

        let counts = self.counts.entry(topic.clone()).or_default();
        match (malformed_type, has_info) {
            (Some(_), _) => counts.malformed += 1,
            (None, true) => counts.ok += 1,
            (None, false) => counts.unknown += 1,
        }
        if malformed_type.is_none()
            && per_tick
            && let Some(stamp) = stamp
        {
            *self.stamps.entry(topic).or_default().entry(stamp).or_insert(0) += 1;
        }
        if malformed_type.is_none() && sfx == suffix::EPISODE {
            self.episode_event(payload, now);
        }
        Ok(())
    }

    fn episode_event(&mut self, payload: &[u8], now: Instant) {
        let Ok(event) = seg_msgs::decode::<EpisodeEvent>(payload) else {
            return;
        };
        let stamp = time_to_ns(event.header.stamp);
        if event.kind == EpisodeEvent::KIND_START {
            self.starts.insert(event.episode, stamp);
        } else if event.kind == EpisodeEvent::KIND_END {
            let start_ns = self.starts.get(&event.episode).copied().unwrap_or_else(|| {
                tracing::warn!("END of episode {} without its START; counting from the previous end", event.episode);
                0
            });
            self.pending.push_back(PendingEnd {
                episode: event.episode,
                start_ns,
                end_ns: stamp,
                ticks: event.ticks,
                deadline: now + self.ack_grace,
            });
        }
    }

    /// The per-tick topics short of `ticks` messages in `[start, end]`, with their counts.
    fn missing(&self, p: &PendingEnd) -> Vec<(String, u32)> {
        let mut out: Vec<(String, u32)> = self
            .stamps
            .iter()
            .filter_map(|(topic, stamps)| {
                let n: u32 = stamps.range(p.start_ns..=p.end_ns).map(|(_, c)| *c).sum();
                (n > 0 && n < p.ticks).then(|| (topic.clone(), n))
            })
            .collect();
        out.sort();
        out
    }

    /// Acknowledges what is complete: returns the last episode whose END and every
    /// per-tick message (each per-tick topic seen in the episode holds `ticks`
    /// messages stamped within it) are written and flushed to the file, or whose grace
    /// period has passed.
    pub fn poll(&mut self, now: Instant) -> Result<Option<u32>, BagError> {
        self.writer.flush_if_due(now)?;
        let mut newly = None;
        while let Some(p) = self.pending.front() {
            let missing = self.missing(p);
            if !missing.is_empty() {
                if now < p.deadline {
                    break;
                }
                let list: Vec<String> = missing.iter().map(|(t, n)| format!("{t} {n}/{}", p.ticks)).collect();
                tracing::warn!(
                    "episode {}: acknowledging after the grace period although some per-tick topics are short: {}",
                    p.episode,
                    list.join(", ")
                );
            }
            let (episode, end_ns) = (p.episode, p.end_ns);
            self.pending.pop_front();
            self.writer.flush()?;
            for stamps in self.stamps.values_mut() {
                *stamps = stamps.split_off(&(end_ns + 1));
            }
            self.starts.retain(|e, _| *e > episode);
            self.acked = Some(self.acked.map_or(episode, |a| a.max(episode)));
            newly = self.acked;
        }
        Ok(newly)
    }

    /// The next moment [`Self::poll`] has something to do without a new message: the
    /// open chunk's maximum age, or the grace period's end of the oldest episode not
    /// yet acknowledged. `None`: nothing until the next message.
    pub fn next_deadline(&self) -> Option<Instant> {
        [self.writer.flush_due_at(), self.pending.front().map(|p| p.deadline)].into_iter().flatten().min()
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.writer.message_count()
    }

    /// The last episode acknowledged.
    pub fn acked(&self) -> Option<u32> {
        self.acked
    }

    /// Writes the statistics metadata record, the summary and the footer.
    pub fn finish(mut self) -> Result<(RecordReport, W), BagError> {
        // Whatever is still pending is in the file anyway; say so.
        for p in &self.pending {
            tracing::info!("episode {}: END recorded, shutting down before its acknowledgement", p.episode);
        }
        let active_s = match (self.first_at, self.last_at) {
            (Some(a), Some(b)) => (b - a).as_secs_f64(),
            _ => 0.0,
        };
        let mut stats = BTreeMap::new();
        stats.insert("messages".to_owned(), self.writer.message_count().to_string());
        stats.insert("active_s".to_owned(), format!("{active_s:.3}"));
        stats.insert("topics".to_owned(), serde_json::to_string(&self.counts).unwrap_or_default());
        stats.insert("last_acked_episode".to_owned(), self.acked.map_or_else(|| "none".to_owned(), |e| e.to_string()));
        self.writer.write_metadata("seg.recorder.stats", stats)?;
        let (summary, w) = self.writer.finish_into_inner()?;
        let report = RecordReport {
            out: self.out.clone(),
            messages: summary.messages,
            chunks: summary.chunks,
            topics: self.counts,
            last_acked_episode: self.acked,
            active_s,
            file_bytes: std::fs::metadata(&self.out).map_or(0, |m| m.len()),
        };
        Ok((report, w))
    }
}

/// Everything [`run`] needs besides the node.
#[derive(Clone, Debug, Default)]
pub struct RecordConfig {
    /// The MCAP file to write.
    pub out: PathBuf,
    /// The params.
    pub params: RecorderParams,
    /// Metadata records written first (graph, config, command line).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
}

/// The role of the recorder's liveliness token.
pub const ROLE: &str = "recorder";

/// Runs the recorder node on `node` until its shutdown token is triggered: subscribes
/// to `{ns}/**`, declares the acknowledgement queryable, announces itself, records;
/// at shutdown drains what is still arriving, then finalises the file.
pub fn run(config: &RecordConfig, mut node: Node) -> Result<RecordReport, RecordError> {
    let writer = BagWriter::create(&config.out, config.params.writer_options())?;
    let mut recorder = Recorder::new(writer, &config.out, &config.params);
    for (name, meta) in &config.metadata {
        recorder.write_metadata(name, meta.clone())?;
    }
    let namespace = node.namespace().to_owned();
    let prefix = format!("{namespace}/");
    let sub = node.raw_subscriber(&format!("{namespace}/**"))?;
    let ack = AckServer::declare(&node)?;
    node.announce()?;
    tracing::info!("recording {}/** to {}", namespace, config.out.display());

    let progress = secs(config.params.progress_interval_s);
    let mut next_progress = Instant::now() + progress;
    let handle = |recorder: &mut Recorder<_>, key: &str, payload: &[u8]| -> Result<(), BagError> {
        let Some(sfx) = key.strip_prefix(&prefix) else {
            return Ok(());
        };
        recorder.record(sfx, payload, Instant::now())
    };
    // One wait per event: a sample, the recorder's own next deadline (a chunk's age, an
    // episode's grace period), the next progress line, or the shutdown; no polling
    // interval.
    let shutdown = node.shutdown().clone();
    while !shutdown.is_triggered() {
        let progress_at = (!progress.is_zero()).then_some(next_progress);
        let wake = [recorder.next_deadline(), progress_at].into_iter().flatten().min();
        match sub.recv_until(wake)? {
            RawEvent::Sample(sample) => {
                handle(&mut recorder, &sample.key, &sample.payload)?;
                // Take whatever else is queued before polling.
                for _ in 0..1024 {
                    let Some(sample) = sub.try_recv() else { break };
                    handle(&mut recorder, &sample.key, &sample.payload)?;
                }
            }
            RawEvent::Timer => {}
            RawEvent::Stop => break,
        }
        let now = Instant::now();
        if let Some(e) = recorder.poll(now)? {
            ack.set_written(e);
        }
        if !progress.is_zero() && now >= next_progress {
            next_progress = now + progress;
            tracing::info!(
                "{} messages recorded, last episode written: {:?}",
                recorder.message_count(),
                recorder.acked()
            );
        }
    }

    // Drain: publishers may still have samples in flight.
    let quiet = Duration::from_millis(config.params.drain_quiet_ms);
    let drain_until = Instant::now() + secs(config.params.drain_max_s);
    let mut drained = 0u64;
    while Instant::now() < drain_until {
        match sub.recv_timeout(quiet)? {
            Some(sample) => {
                handle(&mut recorder, &sample.key, &sample.payload)?;
                drained += 1;
            }
            None => break,
        }
    }
    if let Some(e) = recorder.poll(Instant::now())? {
        ack.set_written(e);
    }
    tracing::info!("shutdown: drained {drained} more messages; finalising {}", config.out.display());
    drop(sub);
    let (report, _) = recorder.finish()?;
    tracing::info!("{}", report.summary());
    node.close();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use seg_bag::synth::{SynthSpec, synthesize};
    use std::io::Cursor;

    fn recorder() -> Recorder<Cursor<Vec<u8>>> {
        let params = RecorderParams { ack_grace_s: 0.5, ..RecorderParams::default() };
        let writer = BagWriter::new(Cursor::new(Vec::new()), "mem.mcap", params.writer_options()).unwrap();
        Recorder::new(writer, "mem.mcap", &params)
    }

    fn read(bytes: Vec<u8>) -> (tempfile::TempDir, seg_bag::Bag) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mem.mcap");
        std::fs::write(&path, bytes).unwrap();
        let bag = seg_bag::Bag::open(&path).unwrap();
        (dir, bag)
    }

    #[test]
    fn episodes_are_acknowledged_once_every_per_tick_message_is_in() {
        let msgs = synthesize(&SynthSpec::per_task_type(1, 5)).unwrap();
        let mut r = recorder();
        let now = Instant::now();
        // Hold back the last ego/cmd of episode 0: the END arrives before it.
        let end0 = msgs.iter().position(|m| m.suffix == "episode" && m.stamp_ns > 0).unwrap();
        let late = msgs[..end0].iter().rposition(|m| m.suffix == "ego/cmd").unwrap();
        for (i, m) in msgs[..=end0].iter().enumerate() {
            if i != late {
                r.record(m.suffix, &m.payload, now).unwrap();
            }
        }
        assert_eq!(r.poll(now).unwrap(), None, "ego/cmd of the last tick is missing");
        r.record(msgs[late].suffix, &msgs[late].payload, now).unwrap();
        assert_eq!(r.poll(now).unwrap(), Some(0));
        for m in &msgs[end0 + 1..] {
            r.record(m.suffix, &m.payload, now).unwrap();
        }
        assert_eq!(r.poll(now).unwrap(), Some(2));
        let (report, w) = r.finish().unwrap();
        assert_eq!(report.messages, msgs.len() as u64);
        assert_eq!(report.last_acked_episode, Some(2));
        let (_dir, bag) = read(w.into_inner());
        assert_eq!(bag.message_count(), msgs.len() as u64);
        let stats = bag.metadata_named("seg.recorder.stats").unwrap();
        assert_eq!(stats["messages"], msgs.len().to_string());
    }

    #[test]
    fn a_missing_message_delays_the_ack_by_the_grace_period_only() {
        let msgs = synthesize(&SynthSpec::per_task_type(1, 3)).unwrap();
        let end0 = msgs.iter().position(|m| m.suffix == "episode" && m.stamp_ns > 0).unwrap();
        let late = msgs[..end0].iter().rposition(|m| m.suffix == "ego/scan").unwrap();
        let mut r = recorder();
        let t0 = Instant::now();
        for (i, m) in msgs[..=end0].iter().enumerate() {
            if i != late {
                r.record(m.suffix, &m.payload, t0).unwrap();
            }
        }
        assert_eq!(r.poll(t0).unwrap(), None);
        assert_eq!(r.poll(t0 + Duration::from_secs(1)).unwrap(), Some(0));
    }

    #[test]
    fn malformed_and_unknown_payloads_are_recorded_apart_and_counted() {
        let msgs = synthesize(&SynthSpec::per_task_type(1, 2)).unwrap();
        let mut r = recorder();
        let now = Instant::now();
        for m in &msgs {
            r.record(m.suffix, &m.payload, now).unwrap();
        }
        r.record("ego/state", b"garbage", now).unwrap();
        r.record("ego/cmd", &[0, 1, 0, 0, 1, 2], now).unwrap();
        r.record("ego/state", &[], now).unwrap();
        r.record("debug/thing", b"\x00\x01\x00\x00xyz", now).unwrap();
        let (report, w) = r.finish().unwrap();
        assert_eq!(report.malformed(), 3);
        assert_eq!(report.topics["/ego/state"].malformed, 2);
        assert_eq!(report.topics["/debug/thing"].unknown, 1);
        let (_dir, bag) = read(w.into_inner());
        let counts: BTreeMap<String, u64> = bag.topics().into_iter().map(|t| (t.topic, t.count)).collect();
        assert_eq!(counts["/_malformed/ego/state"], 2);
        assert_eq!(counts["/_malformed/ego/cmd"], 1);
        assert_eq!(counts["/debug/thing"], 1);
        let good = msgs.iter().filter(|m| m.suffix == "ego/state").count() as u64;
        assert_eq!(counts["/ego/state"], good);
        // Stamp-less payloads take the latest sim time: the file stays in order.
        let last = msgs.iter().map(|m| m.stamp_ns).max().unwrap();
        let times: Vec<u64> = bag.messages().map(|m| m.unwrap().log_time_ns).collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(*times.last().unwrap(), last);
        assert!(report.summary().contains("/ego/state"), "{}", report.summary());
    }

    #[test]
    fn params_have_defaults_and_reject_unknown_keys() {
        let p: RecorderParams = toml::from_str("").unwrap();
        assert_eq!(p, RecorderParams::default());
        let p: RecorderParams = toml::from_str("chunk_size_kib = 64").unwrap();
        assert_eq!(p.writer_options().chunk_size, 64 * 1024);
        assert!(toml::from_str::<RecorderParams>("chunk_size = 64").is_err());
    }
}
