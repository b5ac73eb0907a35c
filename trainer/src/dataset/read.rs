//! Reading recordings: the paths given (files or folders of `*.mcap`), and every
//! message of one file grouped by episode and tick.
//!
//! Channel topics are the zenoh keys without the namespace (`/ego/state`, see the seg-bag
//! README). `VehicleState`, `ControlCommand`, `ExpertAction` and `StepStatus` carry
//! their episode and tick; `LaserScan` carries only its stamp, so scans are kept by log
//! time (= the sim-time stamp of their tick) and matched to the tick of the `/ego/state`
//! with the same stamp when the episode is assembled.
//!
//! A payload that does not decode as its topic's type, and anything the recorder
//! stored under `/_malformed/...`, is counted (and warned about) and skipped; the tick
//! it belonged to then lacks a message, which drops its episode.

use super::DatasetError;
use seg_bag::writer::MALFORMED_PREFIX;
use seg_bag::{Bag, BagError, BagMessage, FileState};
use seg_msgs::topics::suffix;
use seg_msgs::{ControlCommand, EpisodeEvent, ExpertAction, LaserScan, Message, StepStatus, VehicleState};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Most warnings kept in the summary (all are logged).
pub const MAX_KEPT_WARNINGS: usize = 200;

/// Warnings of a build: logged through `tracing` as they happen, and kept (up to
/// [`MAX_KEPT_WARNINGS`]) for the summary.
#[derive(Debug, Default)]
pub struct Warnings {
    /// The kept warnings.
    pub kept: Vec<String>,
    /// How many there were.
    pub total: usize,
}

impl Warnings {
    /// Logs and keeps one warning.
    pub fn warn(&mut self, text: String) {
        tracing::warn!("{text}");
        self.total += 1;
        if self.kept.len() < MAX_KEPT_WARNINGS {
            self.kept.push(text);
        }
    }
}

/// The recordings named by `paths`: each file as given, each folder's `*.mcap` files in
/// name order (not recursive). A missing path is an error naming it; a file given
/// twice is read once.
pub fn expand(paths: &[PathBuf], warnings: &mut Warnings) -> Result<Vec<PathBuf>, DatasetError> {
    if paths.is_empty() {
        return Err(DatasetError::NoInput);
    }
    let mut out: Vec<PathBuf> = Vec::new();
    let mut seen: Vec<PathBuf> = Vec::new();
    for path in paths {
        let meta = std::fs::metadata(path).map_err(|source| BagError::Open { path: path.clone(), source })?;
        let files = if meta.is_dir() {
            let mut names: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|source| BagError::Open { path: path.clone(), source })?
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "mcap"))
                .collect();
            names.sort();
            if names.is_empty() {
                return Err(DatasetError::NoFiles { path: path.clone() });
            }
            names
        } else {
            vec![path.clone()]
        };
        for f in files {
            let canon = std::fs::canonicalize(&f).unwrap_or_else(|_| f.clone());
            if seen.contains(&canon) {
                warnings.warn(format!("{}: given twice, read once", f.display()));
                continue;
            }
            seen.push(canon);
            out.push(f);
        }
    }
    Ok(out)
}

/// `sha256:<hex>` of a file's bytes, and its size.
pub fn hash_file(path: &Path) -> Result<(String, u64), DatasetError> {
    use sha2::Digest;
    use std::io::Read;
    let io = |source| DatasetError::Io { path: path.to_path_buf(), source };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        total += n as u64;
    }
    Ok((format!("sha256:{}", hex(&h.finalize())), total))
}

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    bytes.iter().fold(String::with_capacity(2 * bytes.len()), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// The messages of one tick of one episode (`None`: not in the recording).
#[derive(Clone, Debug, Default)]
pub struct TickMsgs {
    /// Log time of the tick's `/ego/state` (its sim-time stamp), ns.
    pub stamp_ns: Option<u64>,
    /// `/ego/state`.
    pub ego: Option<VehicleState>,
    /// `/ov/state`.
    pub ov: Option<VehicleState>,
    /// `/ego/cmd`.
    pub cmd: Option<ControlCommand>,
    /// `/ov/cmd`.
    pub ov_cmd: Option<ControlCommand>,
    /// `/ego/expert` (its path dropped, the builder does not need it).
    pub expert: Option<ExpertAction>,
    /// `/status`.
    pub status: Option<StepStatus>,
    /// The first topic that had two messages for this tick.
    pub duplicate: Option<&'static str>,
}

/// Everything of one episode.
#[derive(Clone, Debug, Default)]
pub struct EpisodeMsgs {
    /// START events.
    pub starts: Vec<EpisodeEvent>,
    /// END events.
    pub ends: Vec<EpisodeEvent>,
    /// Per tick.
    pub ticks: BTreeMap<u32, TickMsgs>,
    /// Attempts the sim aborted and restarted (END events of outcome `ABORTED`, sim
    /// param `episode_restarts`): their messages are dropped.
    pub aborted: u32,
    /// Log time of the last abort: a message of this episode at or before it belongs to
    /// an aborted attempt.
    pub aborted_until_ns: Option<u64>,
}

/// A recorded scan, kept by stamp until its tick claims it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedScan {
    /// Ranges, metres.
    pub ranges: Vec<f32>,
    /// `range_min` of the message.
    pub range_min: f32,
    /// `range_max` of the message.
    pub range_max: f32,
    /// Messages with this stamp (more than 1: a duplicate).
    pub count: u32,
}

/// One file, read.
#[derive(Debug)]
pub struct FileRead {
    /// The path.
    pub path: PathBuf,
    /// Whether it has its summary (was closed cleanly).
    pub finalised: bool,
    /// Bytes at the end that were not a complete record (truncated file).
    pub lost_bytes: u64,
    /// Why reading stopped early, for a truncated file.
    pub note: Option<String>,
    /// Messages read.
    pub messages: u64,
    /// Payloads skipped as malformed (stored under `/_malformed`, or not decodable).
    pub malformed: u64,
    /// Episodes by their number in the recording.
    pub episodes: BTreeMap<u32, EpisodeMsgs>,
    /// Scans by stamp (ns).
    pub scans: HashMap<u64, RecordedScan>,
}

/// Opens one MCAP file (a truncated one up to its last complete chunk, with a warning
/// naming it) and returns it with its message count.
pub fn open(path: &Path, warnings: &mut Warnings) -> Result<(Bag, u64), DatasetError> {
    let bag = Bag::open(path)?;
    for f in bag.files() {
        if let FileState::Unfinalised { lost_bytes, reason } = f.state() {
            warnings.warn(format!(
                "{}: not finalised ({reason}); read up to its last complete chunk, {lost_bytes} bytes lost; \
                 episodes cut off there are dropped",
                f.path().display()
            ));
        }
    }
    let n = bag.message_count();
    Ok((bag, n))
}

fn put<T>(slot: &mut Option<T>, value: T, duplicate: &mut Option<&'static str>, topic: &'static str) {
    if slot.is_some() {
        duplicate.get_or_insert(topic);
    } else {
        *slot = Some(value);
    }
}

/// MCAP topic of the EV state.
pub const EGO_STATE: &str = "/ego/state";
/// MCAP topic of the OV state.
pub const OV_STATE: &str = "/ov/state";
/// MCAP topic of the EV scan.
pub const EGO_SCAN: &str = "/ego/scan";
/// MCAP topic of the EV command.
pub const EGO_CMD: &str = "/ego/cmd";
/// MCAP topic of the OV command.
pub const OV_CMD: &str = "/ov/cmd";
/// MCAP topic of the EV expert decision.
pub const EGO_EXPERT: &str = "/ego/expert";
/// MCAP topic of the step status.
pub const STATUS: &str = "/status";
/// MCAP topic of the episode events.
pub const EPISODE: &str = "/episode";

/// The MCAP topic of a topic suffix (`ego/state` -> `/ego/state`).
fn topic_of(s: &str) -> Option<&'static str> {
    [
        (suffix::EGO_STATE, EGO_STATE),
        (suffix::OV_STATE, OV_STATE),
        (suffix::EGO_SCAN, EGO_SCAN),
        (suffix::EGO_CMD, EGO_CMD),
        (suffix::OV_CMD, OV_CMD),
        (suffix::EGO_EXPERT, EGO_EXPERT),
        (suffix::STATUS, STATUS),
        (suffix::EPISODE, EPISODE),
    ]
    .into_iter()
    .find(|(suf, _)| *suf == s)
    .map(|(_, t)| t)
}

/// Reads every message of an opened file, calling `tick` after each (progress).
pub fn read(bag: &Bag, warnings: &mut Warnings, mut tick: impl FnMut()) -> Result<FileRead, DatasetError> {
    let file = bag.files().first().map(seg_bag::BagFile::state).cloned();
    let (finalised, lost_bytes, note) = match file {
        Some(FileState::Unfinalised { lost_bytes, reason }) => (false, lost_bytes, Some(reason)),
        _ => (true, 0, None),
    };
    let mut out = FileRead {
        path: bag.path().to_path_buf(),
        finalised,
        lost_bytes,
        note,
        messages: 0,
        malformed: 0,
        episodes: BTreeMap::new(),
        scans: HashMap::new(),
    };
    let mut malformed_warned = 0usize;
    for m in bag.messages() {
        let m = m?;
        out.messages += 1;
        tick();
        let topic = m.topic();
        if topic.starts_with(MALFORMED_PREFIX) {
            out.malformed += 1;
            if malformed_warned < 5 {
                malformed_warned += 1;
                warnings.warn(format!(
                    "{}: malformed payload recorded on {topic} at log time {} ns skipped",
                    out.path.display(),
                    m.log_time_ns
                ));
            }
            continue;
        }
        let Some(topic) = topic.strip_prefix('/').and_then(topic_of) else {
            continue; // /clock, /ov/expert, topics of other tools
        };
        if let Err(e) = dispatch(&mut out, topic, &m) {
            out.malformed += 1;
            if malformed_warned < 5 {
                malformed_warned += 1;
                warnings.warn(format!("{e}; skipped"));
            }
        }
    }
    if malformed_warned < usize::try_from(out.malformed).unwrap_or(usize::MAX) {
        warnings.warn(format!("{}: {} malformed payloads skipped in all", out.path.display(), out.malformed));
    }
    Ok(out)
}

fn decode<T: Message>(m: &BagMessage) -> Result<T, BagError> {
    m.decode::<T>()
}

fn dispatch(out: &mut FileRead, topic: &'static str, m: &BagMessage) -> Result<(), BagError> {
    let at = m.log_time_ns;
    match topic {
        EGO_STATE | OV_STATE => {
            let s: VehicleState = decode(m)?;
            let Some(t) = tick_slot(out, s.episode, s.tick, at) else { return Ok(()) };
            if topic == EGO_STATE {
                t.stamp_ns.get_or_insert(at);
                put(&mut t.ego, s, &mut t.duplicate, EGO_STATE);
            } else {
                put(&mut t.ov, s, &mut t.duplicate, OV_STATE);
            }
        }
        EGO_CMD | OV_CMD => {
            let c: ControlCommand = decode(m)?;
            let Some(t) = tick_slot(out, c.episode, c.tick, at) else { return Ok(()) };
            if topic == EGO_CMD {
                put(&mut t.cmd, c, &mut t.duplicate, EGO_CMD);
            } else {
                put(&mut t.ov_cmd, c, &mut t.duplicate, OV_CMD);
            }
        }
        EGO_EXPERT => {
            let mut x: ExpertAction = decode(m)?;
            x.path = Vec::new();
            let Some(t) = tick_slot(out, x.episode, x.tick, at) else { return Ok(()) };
            put(&mut t.expert, x, &mut t.duplicate, EGO_EXPERT);
        }
        STATUS => {
            let s: StepStatus = decode(m)?;
            let Some(t) = tick_slot(out, s.episode, s.tick, at) else { return Ok(()) };
            put(&mut t.status, s, &mut t.duplicate, STATUS);
        }
        EGO_SCAN => {
            let s: LaserScan = decode(m)?;
            out.scans.entry(at).and_modify(|r| r.count += 1).or_insert(RecordedScan {
                ranges: s.ranges,
                range_min: s.range_min,
                range_max: s.range_max,
                count: 1,
            });
        }
        EPISODE => {
            let e: EpisodeEvent = decode(m)?;
            if stale(out, e.episode, at) {
                return Ok(());
            }
            let ep = out.episodes.entry(e.episode).or_default();
            if e.kind == EpisodeEvent::KIND_END && e.outcome == EpisodeEvent::OUTCOME_ABORTED {
                // The sim restarts the episode: forget the attempt so far.
                ep.starts.clear();
                ep.ends.clear();
                ep.ticks.clear();
                ep.aborted += 1;
                ep.aborted_until_ns = Some(at);
            } else if e.kind == EpisodeEvent::KIND_START {
                ep.starts.push(e);
            } else if e.kind == EpisodeEvent::KIND_END {
                ep.ends.push(e);
            }
        }
        _ => {}
    }
    Ok(())
}

/// Whether a message of `episode` logged at `at` belongs to an aborted attempt (stamped at
/// or before the attempt's abort): such a message is dropped.
fn stale(out: &FileRead, episode: u32, at: u64) -> bool {
    out.episodes.get(&episode).and_then(|e| e.aborted_until_ns).is_some_and(|t| at <= t)
}

/// The messages of one tick, or `None` for a message of an aborted attempt ([`stale`]).
fn tick_slot(out: &mut FileRead, episode: u32, tick: u32, at: u64) -> Option<&mut TickMsgs> {
    if stale(out, episode, at) {
        return None;
    }
    Some(out.episodes.entry(episode).or_default().ticks.entry(tick).or_default())
}
