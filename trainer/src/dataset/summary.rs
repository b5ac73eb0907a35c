//! The build summary: what went into a data set file, how it was made, what was
//! dropped and why. Stored as JSON in the safetensors header under [`BUILD_META_KEY`],
//! beside the trainer's [`DatasetMeta`] (key [`crate::data::META_KEY`]); printed after a
//! build and by `seg-train dataset --info`.

use super::DatasetConfig;
use crate::data::{DataError, DatasetMeta, META_KEY};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Key of the build summary in the safetensors header's `__metadata__`.
pub const BUILD_META_KEY: &str = "seg_dataset_build";
/// Format tag of [`BuildSummary::format`].
pub const BUILD_FORMAT: &str = "seg-dataset-build/1";

/// Why an episode was left out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// No START event: the recording began during the episode.
    NoStart,
    /// No END event: the episode was cut off (killed recorder, truncated file).
    NoEnd,
    /// A per-tick message is missing (names tick and topic).
    MissingMessage,
    /// A per-tick message is there twice.
    DuplicateMessage,
    /// Events, status flags or scan shapes contradict each other.
    Inconsistent,
    /// The START scenario does not convert or the world rejects it.
    BadScenario,
    /// Replaying the recorded commands does not reproduce the recorded states.
    ReplayDiverged,
}

impl DropReason {
    /// The snake-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            DropReason::NoStart => "no_start",
            DropReason::NoEnd => "no_end",
            DropReason::MissingMessage => "missing_message",
            DropReason::DuplicateMessage => "duplicate_message",
            DropReason::Inconsistent => "inconsistent",
            DropReason::BadScenario => "bad_scenario",
            DropReason::ReplayDiverged => "replay_diverged",
        }
    }
}

/// Statistics of one reward term over the transitions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermStats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Transitions where the term is not 0.
    pub nonzero: usize,
}

/// Accumulates [`TermStats`].
#[derive(Clone, Debug)]
pub struct TermAcc {
    n: usize,
    sum: f64,
    sum2: f64,
    min: f64,
    max: f64,
    nonzero: usize,
}

impl Default for TermAcc {
    fn default() -> Self {
        Self { n: 0, sum: 0.0, sum2: 0.0, min: f64::INFINITY, max: f64::NEG_INFINITY, nonzero: 0 }
    }
}

impl TermAcc {
    /// Adds a value.
    pub fn add(&mut self, v: f64) {
        self.n += 1;
        self.sum += v;
        self.sum2 += v * v;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
        self.nonzero += usize::from(v != 0.0);
    }

    /// The statistics (all 0 without values).
    pub fn stats(&self) -> TermStats {
        if self.n == 0 {
            return TermStats::default();
        }
        let n = self.n as f64;
        let mean = self.sum / n;
        TermStats {
            mean,
            std: (self.sum2 / n - mean * mean).max(0.0).sqrt(),
            min: self.min,
            max: self.max,
            nonzero: self.nonzero,
        }
    }
}

/// One source recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceReport {
    /// Path as given (or found in a folder given).
    pub path: String,
    /// Size, bytes.
    pub bytes: u64,
    /// `sha256:<hex>` of its bytes.
    pub hash: String,
    /// Whether it was finalised (has its summary).
    pub finalised: bool,
    /// Bytes at the end lost (truncated file).
    pub lost_bytes: u64,
    /// Why reading stopped early (truncated file).
    pub note: Option<String>,
    /// Messages read.
    pub messages: u64,
    /// Malformed payloads skipped.
    pub malformed: u64,
    /// Episodes seen (any event or per-tick message).
    pub episodes_found: usize,
    /// Episodes that made it into the data set.
    pub episodes_used: usize,
    /// The filter that chose this recording's episodes ([`super::build_keeping`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep: Option<super::KeepHolds>,
    /// Complete episodes the filter left out (not counted as dropped).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub episodes_kept_out: usize,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes a reference
fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// An episode left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DroppedEpisode {
    /// Index into [`BuildSummary::sources`].
    pub source: usize,
    /// Episode number in the recording.
    pub episode: u32,
    /// The category.
    pub reason: DropReason,
    /// In words (tick and topic where one is at fault).
    pub detail: String,
}

/// One episode of the data set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeRow {
    /// Index into [`BuildSummary::sources`].
    pub source: usize,
    /// Episode number in the recording.
    pub recorded_episode: u32,
    /// Scenario seed.
    pub seed: u64,
    /// `i`, `ii` or `iii`.
    pub task_type: String,
    /// EV target slot.
    pub slot: u8,
    /// `success`, `target_failure`, `collision`, `timeout`, `aborted`.
    pub outcome: String,
    /// Steps = transitions.
    pub ticks: usize,
    /// Row of its first transition.
    pub first_transition: usize,
    /// Row of its first frame.
    pub first_frame: usize,
}

/// Checks of the recording against the world, over all used episodes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checks {
    /// Largest difference between a replayed and a recorded state (0: bit-identical).
    pub replay_max_state_error: f64,
    /// Largest |recast - recorded| range on the last recorded tick of an episode, m (0:
    /// the builder's lidar is the recording's, so the terminal scans are exact).
    pub terminal_scan_recast_max_abs_m: f64,
    /// Largest |recomputed - recorded| reward term, recomputed with `env.reward` (0: the
    /// recording's constants are `env.reward`, and the recomputation matches the sim).
    pub recorded_reward_max_abs_diff: f64,
    /// Transitions whose executed action is not on the action grid.
    pub off_grid_actions: usize,
}

/// Everything about one build (see the crate README, "Data set format").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildSummary {
    /// [`BUILD_FORMAT`].
    pub format: String,
    /// `seg-train <version>`.
    pub builder: String,
    /// The builder's source revision.
    pub git_revision: String,
    /// The builder configuration (reward constants, K, world).
    pub config: DatasetConfig,
    /// Scans per state.
    pub k: usize,
    /// Beams per scan.
    pub l: usize,
    /// Lidar range, metres.
    pub range_max_m: f32,
    /// Lidar minimum range, metres.
    pub range_min_m: f32,
    /// Control period, seconds.
    pub dt_s: f64,
    /// Episodes.
    pub episodes: usize,
    /// Transitions `N`.
    pub transitions: usize,
    /// Frames `F`.
    pub frames: usize,
    /// Transitions with `done = 1`.
    pub done_transitions: usize,
    /// Ticks where the expert's noise replaced `a*`.
    pub noise_transitions: usize,
    /// Episodes per task type.
    pub episodes_per_task_type: BTreeMap<String, usize>,
    /// Episodes per task type and outcome.
    pub outcomes_per_task_type: BTreeMap<String, BTreeMap<String, usize>>,
    /// Transitions per task type.
    pub transitions_per_task_type: BTreeMap<String, usize>,
    /// Per reward term (`goal`, `progress`, `collision`, `unsafe`) and `total`.
    pub reward: BTreeMap<String, TermStats>,
    /// The recordings.
    pub sources: Vec<SourceReport>,
    /// Episodes left out, per reason.
    pub dropped_per_reason: BTreeMap<String, usize>,
    /// Episodes left out.
    pub dropped: Vec<DroppedEpisode>,
    /// Consistency checks.
    pub checks: Checks,
    /// Warnings (the first 200).
    pub warnings: Vec<String>,
    /// Number of warnings.
    pub warnings_total: usize,
    /// Every episode, in data set order (the `episode` tensor indexes this table).
    pub episode_table: Vec<EpisodeRow>,
    /// Wall time of the build, seconds.
    pub build_s: f64,
}

fn format_err(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::Format { path: path.to_path_buf(), reason: reason.into() }
}

/// Reads a data set file's header only: the trainer's summary, the build summary (when
/// the file was built by `seg-train dataset`) and the file size.
pub fn read_summaries(path: &Path) -> Result<(DatasetMeta, Option<BuildSummary>, u64), DataError> {
    use std::io::Read;
    let io = |e| DataError::Io { path: path.to_path_buf(), source: e };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let bytes = f.metadata().map_err(io)?.len();
    let mut len = [0u8; 8];
    f.read_exact(&mut len).map_err(|_| format_err(path, "not a safetensors file (shorter than 8 bytes)"))?;
    let n = u64::from_le_bytes(len);
    if n > bytes.saturating_sub(8) || n > 100 << 20 {
        return Err(format_err(path, format!("not a safetensors file (header length {n})")));
    }
    let mut header = vec![0u8; usize::try_from(n).unwrap_or(0)];
    f.read_exact(&mut header).map_err(io)?;
    let header: serde_json::Value =
        serde_json::from_slice(&header).map_err(|e| format_err(path, format!("not a safetensors header: {e}")))?;
    let meta_of = |key: &str| header.get("__metadata__").and_then(|m| m.get(key)).and_then(|v| v.as_str());
    let meta_json = meta_of(META_KEY)
        .ok_or_else(|| format_err(path, format!("no `{META_KEY}` entry in the safetensors metadata")))?;
    let meta: DatasetMeta =
        serde_json::from_str(meta_json).map_err(|e| format_err(path, format!("metadata `{META_KEY}`: {e}")))?;
    let build = meta_of(BUILD_META_KEY)
        .map(|j| {
            serde_json::from_str::<BuildSummary>(j)
                .map_err(|e| format_err(path, format!("metadata `{BUILD_META_KEY}`: {e}")))
        })
        .transpose()?;
    Ok((meta, build, bytes))
}

fn mb(bytes: u64) -> String {
    format!("{:.1} MB", bytes as f64 / 1e6)
}

/// The summary as text (what `--info` and a build print).
pub fn render(path: &Path, file_bytes: u64, meta: &DatasetMeta, build: Option<&BuildSummary>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "data set {} ({}, {})", path.display(), meta.format, mb(file_bytes));
    let _ = writeln!(
        s,
        "  K = {}, L = {}, range_max = {} m, dt = {} s; {} episodes, {} transitions, {} frames",
        meta.k, meta.l, meta.range_max_m, meta.dt_s, meta.episodes, meta.transitions, meta.frames
    );
    let Some(b) = build else {
        let _ = writeln!(s, "  episodes per task type: {:?}", meta.episodes_per_task_type);
        let _ = writeln!(s, "  transitions per task type: {:?}", meta.transitions_per_task_type);
        let _ = writeln!(s, "  outcomes: {:?}", meta.outcomes);
        let r = &meta.reward_stats;
        let _ = writeln!(s, "  reward: mean {:.4}, std {:.4}, min {:.4}, max {:.4}", r.mean, r.std, r.min, r.max);
        let _ = writeln!(s, "  (no build summary: not made by `seg-train dataset`; hash {})", meta.hash);
        return s;
    };
    let _ = writeln!(
        s,
        "  done (parked or collision) {} transitions; expert noise on {}; built by {} ({}) in {:.1} s",
        b.done_transitions, b.noise_transitions, b.builder, b.git_revision, b.build_s
    );
    let mut outcomes: Vec<&String> = b.outcomes_per_task_type.values().flat_map(BTreeMap::keys).collect();
    outcomes.sort();
    outcomes.dedup();
    let _ = write!(s, "\n  {:<9} {:>8} {:>11}", "task type", "episodes", "transitions");
    for o in &outcomes {
        let _ = write!(s, " {o:>14}");
    }
    let _ = writeln!(s);
    for (t, n) in &b.episodes_per_task_type {
        let tr = b.transitions_per_task_type.get(t).copied().unwrap_or(0);
        let _ = write!(s, "  {t:<9} {n:>8} {tr:>11}");
        for o in &outcomes {
            let c = b.outcomes_per_task_type.get(t).and_then(|m| m.get(*o)).copied().unwrap_or(0);
            let _ = write!(s, " {c:>14}");
        }
        let _ = writeln!(s);
    }
    let _ =
        writeln!(s, "\n  {:<10} {:>10} {:>10} {:>10} {:>10} {:>8}", "reward", "mean", "std", "min", "max", "nonzero");
    for name in ["goal", "progress", "collision", "unsafe", "total"] {
        if let Some(t) = b.reward.get(name) {
            let _ = writeln!(
                s,
                "  {name:<10} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>8}",
                t.mean, t.std, t.min, t.max, t.nonzero
            );
        }
    }
    let r = &b.config.reward;
    let _ = writeln!(
        s,
        "  constants: c_goal {}, lambda {}, c_collision {}, c_unsafe {}, eps_action {}, yaw_weight {} m/rad",
        r.c_goal, r.lambda, r.c_collision, r.c_unsafe, r.eps_action, r.yaw_weight_m_per_rad
    );
    let _ = writeln!(s, "\n  sources:");
    for (i, src) in b.sources.iter().enumerate() {
        let state =
            if src.finalised { "finalised".to_owned() } else { format!("TRUNCATED, {} bytes lost", src.lost_bytes) };
        let _ = writeln!(
            s,
            "  [{i}] {} ({}, {state}, {} messages, {} malformed) {}: {} of {} episodes used{}",
            src.path,
            mb(src.bytes),
            src.messages,
            src.malformed,
            src.hash,
            src.episodes_used,
            src.episodes_found,
            src.keep.map_or(String::new(), |k| format!(
                " ({} left out: kept only holds of >= {} s beginning > {} m from the target)",
                src.episodes_kept_out, k.min_s, k.far_m
            ))
        );
    }
    let dropped: usize = b.dropped_per_reason.values().sum();
    let _ = writeln!(s, "  dropped episodes: {dropped} {:?}", b.dropped_per_reason);
    for d in b.dropped.iter().take(10) {
        let _ = writeln!(s, "    [{}] episode {}: {}: {}", d.source, d.episode, d.reason.as_str(), d.detail);
    }
    if b.dropped.len() > 10 {
        let _ = writeln!(s, "    ... {} more", b.dropped.len() - 10);
    }
    let c = &b.checks;
    let _ = writeln!(
        s,
        "  checks: replay max state error {:.2e}; terminal scan recast max |diff| {:.2e} m; recorded reward terms \
         max |diff| {:.2e}; off-grid actions {}",
        c.replay_max_state_error, c.terminal_scan_recast_max_abs_m, c.recorded_reward_max_abs_diff, c.off_grid_actions
    );
    if b.warnings_total > 0 {
        let _ = writeln!(s, "  warnings: {}", b.warnings_total);
        for w in b.warnings.iter().take(5) {
            let _ = writeln!(s, "    {w}");
        }
    }
    s
}
