//! From checked episodes to the data set arrays, the summaries, and the file.
//!
//! Per episode of `K` steps, `K + 1` frames (the recorded scans of ticks `0..K`, then
//! the terminal scan) and `K` transitions. Transition `t`:
//!
//! - `obs_idx[t][j]` = first frame + `max(0, t - K_stack + 1 + j)`, `j = 0..K_stack`,
//!   oldest first: the stack of `seg_lidar::ObservationBuilder` (padded at the episode
//!   start by repeating the first scan); `next_obs_idx[t]` the same for `t + 1`.
//! - `pose[t]` = [`seg_lidar::observation::target_in_ev_frame`] of the EV state of tick
//!   `t` and the target slot; `motion[t]` = `(v, dv/dt, steering angle)` of that state.
//! - `action[t]` = the executed command of tick `t` (`/ego/cmd`), `action_index[t]` its
//!   grid index, `expert_action[t]` = `a*` of `/ego/expert`.
//! - `reward[t]` = `r_g + r_p + r_c + r_u` with `seg_world::reward` and the configured
//!   constants: `r_g` when step `t` ended in success, `r_p = progress(d_t+1, d_total)`
//!   with `d` the SE(2) distance of the EV's box centre to the target after the step and
//!   `d_total` the one at tick 0, `r_c` when the EV collided in step `t`,
//!   `r_u = unsafe_penalty(executed, a*)`.
//! - `done[t]` = 1 when step `t` ended the episode parked (success or target failure) or
//!   in a collision; 0 on timeout (and on every other step).

use super::episode::{Assembled, assemble};
use super::read::{self, Warnings};
use super::summary::{
    BUILD_FORMAT, BUILD_META_KEY, BuildSummary, Checks, DropReason, DroppedEpisode, EpisodeRow, SourceReport, TermAcc,
};
use super::{DatasetConfig, DatasetError, KeepHolds};
use crate::data::{self, DATASET_FORMAT, DataError, DatasetArrays, DatasetMeta, RewardStats, SourceFile};
use seg_lidar::observation::target_in_ev_frame;
use seg_msgs::Outcome;
use seg_world::{Action, ActionGrid, RewardConfig, reward};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How a build runs (not part of the data set).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BuildOptions {
    /// Any dropped episode is an error.
    pub strict: bool,
    /// Show a progress bar (on stderr).
    pub progress: bool,
}

/// A built data set, ready for [`write`].
#[derive(Debug)]
pub struct BuildOutput {
    /// The trainer's summary.
    pub meta: DatasetMeta,
    /// The arrays.
    pub arrays: DatasetArrays,
    /// The build summary.
    pub summary: BuildSummary,
}

/// Name of an outcome (as `seg-bag info` writes it).
fn outcome_name(o: Outcome) -> &'static str {
    seg_bag::info::outcome_name(o)
}

/// The reward terms of one transition.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Terms {
    /// `r_g`.
    pub goal: f64,
    /// `r_p`.
    pub progress: f64,
    /// `r_c`.
    pub collision: f64,
    /// `r_u`.
    pub unsafe_: f64,
}

impl Terms {
    /// `r_g + r_p + r_c + r_u`.
    pub fn sum(&self) -> f64 {
        self.goal + self.progress + self.collision + self.unsafe_
    }
}

/// The reward terms of step `t` of `ep` under `cfg`.
pub fn reward_terms(ep: &Assembled, t: usize, cfg: &RewardConfig, vehicle: &seg_world::VehicleParams) -> Terms {
    let centre = |i: usize| vehicle.center_from_rear_axle(&ep.ego[i].pose);
    let d_total = reward::se2_distance(cfg, &centre(0), &ep.target);
    let d_next = reward::se2_distance(cfg, &centre(t + 1), &ep.target);
    let step = &ep.steps[t];
    Terms {
        goal: reward::goal(cfg, step.outcome == Some(Outcome::Success)),
        progress: reward::progress(cfg, d_next, d_total),
        collision: reward::collision(cfg, step.ego_collision),
        unsafe_: reward::unsafe_penalty(cfg, Action::from_array(ep.executed[t]), Action::from_array(ep.expert[t])),
    }
}

/// Whether step `t` ends the episode in a terminal state (parked or collision).
fn is_done(ep: &Assembled, t: usize) -> bool {
    matches!(ep.steps[t].outcome, Some(Outcome::Success | Outcome::TargetFailure | Outcome::Collision))
}

#[derive(Default)]
struct Acc {
    terms: BTreeMap<&'static str, TermAcc>,
    episodes_per_type: BTreeMap<String, usize>,
    outcomes_per_type: BTreeMap<String, BTreeMap<String, usize>>,
    outcomes: BTreeMap<String, usize>,
    transitions_per_type: BTreeMap<String, usize>,
    done: usize,
    noise: usize,
    checks: Checks,
    table: Vec<EpisodeRow>,
    shape: Option<(usize, f32, f32)>,
}

/// Appends one episode's frames and transitions.
fn append(
    a: &mut DatasetArrays,
    acc: &mut Acc,
    ep: &Assembled,
    source: usize,
    file: &Path,
    cfg: &DatasetConfig,
    grid: ActionGrid,
) -> Result<(), DatasetError> {
    let beams = ep.scans[0].len();
    match acc.shape {
        None => acc.shape = Some((beams, ep.range_max, ep.range_min)),
        Some((l, rmax, _)) => {
            let mismatch = |what, got: String, expected: String| DatasetError::Mismatch {
                file: file.to_path_buf(),
                episode: ep.recorded_episode,
                what,
                got,
                expected,
            };
            if l != beams {
                return Err(mismatch("beams per scan", beams.to_string(), l.to_string()));
            }
            if rmax != ep.range_max {
                return Err(mismatch("range_max", ep.range_max.to_string(), rmax.to_string()));
            }
        }
    }
    let k_stack = cfg.k;
    let first_frame = a.frames.len() / beams;
    let first_transition = a.reward.len();
    let episode_index = acc.table.len() as i64;
    let task = ep.task_type.to_wire().saturating_sub(1);
    let vehicle = &cfg.env.vehicle;
    let compensate = cfg.motion_compensate;
    if compensate {
        // One block of `K` frames per tick: the stack `seg_lidar::ObservationBuilder`
        // makes there (the policy driver's at run time), the older scans redrawn from
        // the tick's lidar pose, the tick's own scan last.
        let lidar = seg_lidar::LidarConfig {
            beams,
            range_min_m: f64::from(ep.range_min),
            range_max_m: f64::from(ep.range_max),
        };
        let obs_cfg = seg_lidar::ObservationConfig { k: k_stack, motion_compensate: true };
        let bad = |e: seg_lidar::LidarError| {
            DatasetError::Config(format!(
                "{} episode {}: motion-compensated states: {e}",
                file.display(),
                ep.recorded_episode
            ))
        };
        let mut builder = seg_lidar::ObservationBuilder::new(&obs_cfg, &lidar).map_err(bad)?;
        let mut obs = seg_lidar::Observation::default();
        for (scan, ego) in ep.scans.iter().zip(&ep.ego) {
            builder.push_ranges_into(scan, ego, vehicle, &ep.target, &mut obs).map_err(bad)?;
            a.frames.extend_from_slice(&obs.scans);
        }
    } else {
        for s in &ep.scans {
            a.frames.extend_from_slice(s);
        }
    }
    // Frame indices of the state of tick `end`, oldest first.
    let stack = move |end: usize| {
        (0..k_stack).map(move |j| {
            if compensate {
                (first_frame + end * k_stack + j) as i64
            } else {
                (first_frame + (end + j + 1).saturating_sub(k_stack)) as i64
            }
        })
    };
    let pose = |i: usize| target_in_ev_frame(&ep.ego[i], vehicle, &ep.target);
    let motion = |i: usize| seg_lidar::observation::ego_motion(&ep.ego[i]);
    for t in 0..ep.ticks() {
        a.obs_idx.extend(stack(t));
        a.next_obs_idx.extend(stack(t + 1));
        a.pose.extend(pose(t));
        a.next_pose.extend(pose(t + 1));
        a.motion.extend(motion(t));
        a.next_motion.extend(motion(t + 1));
        let exec = ep.executed[t];
        let (index, on_grid) = grid.project(Action::from_array(exec));
        if on_grid.to_array().iter().zip(&exec).any(|(g, e)| (g - e).abs() > 1e-9) {
            acc.checks.off_grid_actions += 1;
        }
        a.action.extend(exec.map(|x| x as f32));
        a.action_index.push(i64::from(index));
        a.expert_action.extend(ep.expert[t].map(|x| x as f32));
        a.expert_proposal.extend(ep.proposal[t].map(|x| x as f32));
        let terms = reward_terms(ep, t, &cfg.reward, vehicle);
        a.reward.push(terms.sum() as f32);
        for (name, v) in [
            ("goal", terms.goal),
            ("progress", terms.progress),
            ("collision", terms.collision),
            ("unsafe", terms.unsafe_),
            ("total", terms.sum()),
        ] {
            acc.terms.entry(name).or_default().add(v);
        }
        // The recording's own terms against a recomputation with its constants.
        let rec = reward_terms(ep, t, &cfg.env.reward, vehicle);
        let diff = [rec.goal, rec.progress, rec.collision, rec.unsafe_]
            .iter()
            .zip(&ep.steps[t].recorded_terms)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        acc.checks.recorded_reward_max_abs_diff = acc.checks.recorded_reward_max_abs_diff.max(diff);
        let done = is_done(ep, t);
        acc.done += usize::from(done);
        acc.noise += usize::from(ep.noise[t]);
        a.done.push(if done { 1.0 } else { 0.0 });
        a.episode.push(episode_index);
        a.task_type.push(task);
    }
    let tname = ep.task_type.roman().to_owned();
    let oname = outcome_name(ep.outcome).to_owned();
    *acc.episodes_per_type.entry(tname.clone()).or_default() += 1;
    *acc.transitions_per_type.entry(tname.clone()).or_default() += ep.ticks();
    *acc.outcomes_per_type.entry(tname.clone()).or_default().entry(oname.clone()).or_default() += 1;
    *acc.outcomes.entry(oname.clone()).or_default() += 1;
    acc.checks.replay_max_state_error = acc.checks.replay_max_state_error.max(ep.replay_error);
    acc.checks.terminal_scan_recast_max_abs_m = acc.checks.terminal_scan_recast_max_abs_m.max(ep.recast_error);
    acc.table.push(EpisodeRow {
        source,
        recorded_episode: ep.recorded_episode,
        seed: ep.seed,
        task_type: tname,
        slot: ep.slot,
        outcome: oname,
        ticks: ep.ticks(),
        first_transition,
        first_frame,
    });
    Ok(())
}

fn progress_bar(total: u64, on: bool) -> indicatif::ProgressBar {
    if !on {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {human_pos}/{human_len} messages ({per_sec}, {eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// Reads `paths` (MCAP files, or folders of them) and builds the data set.
pub fn build(paths: &[PathBuf], cfg: &DatasetConfig, opts: &BuildOptions) -> Result<BuildOutput, DatasetError> {
    build_keeping(paths, &[], cfg, opts)
}

/// [`build`], keeping of the recordings under each path of `keep` (a file, or a folder
/// of them) only the episodes its [`KeepHolds`] keeps; the others are counted per source
/// ([`SourceReport::episodes_kept_out`]), not dropped. The filters are part of the data
/// set's hash.
pub fn build_keeping(
    paths: &[PathBuf],
    keep: &[(PathBuf, KeepHolds)],
    cfg: &DatasetConfig,
    opts: &BuildOptions,
) -> Result<BuildOutput, DatasetError> {
    let started = Instant::now();
    cfg.validate()?;
    for (path, k) in keep {
        k.validate().map_err(|e| DatasetError::Config(format!("{}: {e}", path.display())))?;
    }
    let canon = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let keep: Vec<(PathBuf, KeepHolds)> = keep.iter().map(|(p, k)| (canon(p), *k)).collect();
    let grid = ActionGrid::default();
    let mut warnings = Warnings::default();
    let files = read::expand(paths, &mut warnings)?;
    let mut bags = Vec::with_capacity(files.len());
    let mut total = 0u64;
    for f in &files {
        let (bag, n) = read::open(f, &mut warnings)?;
        total += n;
        bags.push(bag);
    }
    let bar = progress_bar(total, opts.progress);
    let mut arrays = DatasetArrays::default();
    let mut acc = Acc::default();
    let mut sources = Vec::with_capacity(files.len());
    let mut dropped: Vec<DroppedEpisode> = Vec::new();
    for (source, (path, bag)) in files.iter().zip(&bags).enumerate() {
        bar.set_message(path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
        let (hash, bytes) = read::hash_file(path)?;
        let mut pending = 0u64;
        let mut fr = read::read(bag, &mut warnings, || {
            pending += 1;
            if pending == 4096 {
                bar.inc(pending);
                pending = 0;
            }
        })?;
        bar.inc(pending);
        let episodes = std::mem::take(&mut fr.episodes);
        let found = episodes.len();
        let mut used = 0usize;
        let file = canon(path);
        let filter = keep.iter().find(|(p, _)| file.starts_with(p)).map(|(_, k)| *k);
        let mut kept_out = 0usize;
        for (number, msgs) in episodes {
            if msgs.aborted > 0 {
                tracing::info!(
                    "{} episode {number}: {} aborted attempt(s) the sim restarted, their messages dropped",
                    path.display(),
                    msgs.aborted
                );
            }
            match assemble(number, msgs, &mut fr.scans, cfg) {
                Ok(ep) if filter.is_some_and(|k| !k.keeps(&ep.ego, &cfg.env.vehicle, &ep.target, cfg.env.dt_s)) => {
                    kept_out += 1;
                }
                Ok(ep) => {
                    append(&mut arrays, &mut acc, &ep, source, path, cfg, grid)?;
                    used += 1;
                }
                Err(r) => {
                    if opts.strict {
                        return Err(DatasetError::Dropped { file: path.clone(), episode: number, reason: r.detail });
                    }
                    warnings.warn(format!(
                        "{} episode {number} dropped ({}): {}",
                        path.display(),
                        r.reason.as_str(),
                        r.detail
                    ));
                    dropped.push(DroppedEpisode { source, episode: number, reason: r.reason, detail: r.detail });
                }
            }
        }
        if !fr.scans.is_empty() {
            tracing::debug!("{}: {} scans belong to no used tick", path.display(), fr.scans.len());
        }
        sources.push(SourceReport {
            path: path.display().to_string(),
            bytes,
            hash,
            finalised: fr.finalised,
            lost_bytes: fr.lost_bytes,
            note: fr.note.clone(),
            messages: fr.messages,
            malformed: fr.malformed,
            episodes_found: found,
            episodes_used: used,
            keep: filter,
            episodes_kept_out: kept_out,
        });
    }
    bar.finish_and_clear();
    let n = arrays.reward.len();
    if n == 0 {
        let why = if dropped.is_empty() {
            "the recordings hold no episode".to_owned()
        } else {
            let mut per: BTreeMap<&str, usize> = BTreeMap::new();
            for d in &dropped {
                *per.entry(d.reason.as_str()).or_default() += 1;
            }
            format!("all {} episodes were dropped ({per:?}); first: {}", dropped.len(), dropped[0].detail)
        };
        return Err(DatasetError::Empty(why));
    }
    let checks = &acc.checks;
    if checks.terminal_scan_recast_max_abs_m > 1e-4 {
        warnings.warn(format!(
            "recasting the last recorded scan of an episode differs from the recording by up to {:.3e} m: the \
             recording's lidar differs from this builder's, so terminal scans are approximate",
            checks.terminal_scan_recast_max_abs_m
        ));
    }
    if checks.recorded_reward_max_abs_diff > 1e-9 {
        warnings.warn(format!(
            "the recorded reward terms differ from a recomputation with env.reward by up to {:.3e}: the recording \
             used other constants (set env.reward.* to check it); the data set's rewards use `reward`",
            checks.recorded_reward_max_abs_diff
        ));
    }
    let (l, range_max, range_min) = acc.shape.unwrap_or((0, 0.0, 0.0));
    let frames = arrays.frames.len() / l.max(1);
    let term_stats: BTreeMap<String, _> = acc.terms.iter().map(|(k, v)| ((*k).to_owned(), v.stats())).collect();
    let total_stats = term_stats.get("total").cloned().unwrap_or_default();
    let mut dropped_per_reason: BTreeMap<String, usize> = BTreeMap::new();
    for d in &dropped {
        *dropped_per_reason.entry(d.reason.as_str().to_owned()).or_default() += 1;
    }
    for r in [DropReason::NoEnd, DropReason::MissingMessage, DropReason::ReplayDiverged] {
        dropped_per_reason.entry(r.as_str().to_owned()).or_default();
    }
    let hash = content_hash(&sources, cfg);
    let meta = DatasetMeta {
        format: DATASET_FORMAT.to_owned(),
        k: cfg.k,
        motion_compensate: cfg.motion_compensate,
        l,
        range_max_m: range_max,
        dt_s: cfg.env.dt_s,
        action_grid: grid,
        reward: cfg.reward.clone(),
        episodes: acc.table.len(),
        transitions: n,
        frames,
        episodes_per_task_type: acc.episodes_per_type.clone(),
        transitions_per_task_type: acc.transitions_per_type.clone(),
        outcomes: acc.outcomes.clone(),
        reward_stats: RewardStats {
            mean: total_stats.mean,
            std: total_stats.std,
            min: total_stats.min,
            max: total_stats.max,
            term_means: term_stats.iter().filter(|(k, _)| *k != "total").map(|(k, v)| (k.clone(), v.mean)).collect(),
        },
        sources: sources
            .iter()
            .map(|s| SourceFile { path: s.path.clone(), bytes: s.bytes, hash: s.hash.clone() })
            .collect(),
        hash,
    };
    let summary = BuildSummary {
        format: BUILD_FORMAT.to_owned(),
        builder: format!("seg-train {}", env!("CARGO_PKG_VERSION")),
        git_revision: crate::git_revision(),
        config: cfg.clone(),
        k: cfg.k,
        l,
        range_max_m: range_max,
        range_min_m: range_min,
        dt_s: cfg.env.dt_s,
        episodes: acc.table.len(),
        transitions: n,
        frames,
        done_transitions: acc.done,
        noise_transitions: acc.noise,
        episodes_per_task_type: acc.episodes_per_type,
        outcomes_per_task_type: acc.outcomes_per_type,
        transitions_per_task_type: acc.transitions_per_type,
        reward: term_stats,
        sources,
        dropped_per_reason,
        dropped,
        checks: acc.checks,
        warnings: warnings.kept,
        warnings_total: warnings.total,
        episode_table: acc.table,
        build_s: started.elapsed().as_secs_f64(),
    };
    Ok(BuildOutput { meta, arrays, summary })
}

/// `sha256:` over the sources' hashes, the builder configuration and the format tags.
fn content_hash(sources: &[SourceReport], cfg: &DatasetConfig) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(DATASET_FORMAT.as_bytes());
    h.update(BUILD_FORMAT.as_bytes());
    for s in sources {
        h.update(s.hash.as_bytes());
        // (a filtered source: its filter too; an unfiltered one hashes as before filters)
        if let Some(k) = &s.keep {
            h.update(serde_json::to_string(k).unwrap_or_default().as_bytes());
        }
    }
    h.update(serde_json::to_string(cfg).unwrap_or_default().as_bytes());
    format!("sha256:{}", read::hex(&h.finalize()))
}

/// Adds `key: value` to the `__metadata__` of the safetensors bytes `bytes`.
fn with_header_entry(path: &Path, bytes: &[u8], key: &str, value: String) -> Result<Vec<u8>, DataError> {
    let bad = |reason: String| DataError::Format { path: path.to_path_buf(), reason };
    let n = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .and_then(|n| usize::try_from(n).ok())
        .filter(|&n| n <= bytes.len() - 8)
        .ok_or_else(|| bad("written file has no safetensors header".to_owned()))?;
    let mut header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| bad(format!("written header: {e}")))?;
    let meta = header.entry("__metadata__").or_insert_with(|| serde_json::Value::Object(serde_json::Map::new()));
    let Some(meta) = meta.as_object_mut() else {
        return Err(bad("written header's __metadata__ is not an object".to_owned()));
    };
    meta.insert(key.to_owned(), serde_json::Value::String(value));
    let mut text = serde_json::to_vec(&header).map_err(|e| bad(format!("header: {e}")))?;
    // safetensors pads the header with spaces to a multiple of 8 bytes.
    while text.len() % 8 != 0 {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// Writes the data set file: the layout of [`crate::data::write`], with the build
/// summary added to the header under [`BUILD_META_KEY`]. Written to a temporary file
/// beside `path` and renamed, so a failed write leaves no partial file. Returns its size.
pub fn write(path: &Path, out: &BuildOutput) -> Result<u64, DatasetError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| DatasetError::Io { path: p, source }
    };
    let mut name = path.file_name().map(std::ffi::OsStr::to_os_string).unwrap_or_default();
    name.push(".partial");
    let tmp = path.with_file_name(name);
    data::write(&tmp, &out.meta, &out.arrays)?;
    let result = (|| -> Result<u64, DatasetError> {
        let bytes = std::fs::read(&tmp).map_err(io(&tmp))?;
        let json = serde_json::to_string(&out.summary)
            .map_err(|e| DataError::Format { path: path.to_path_buf(), reason: format!("summary: {e}") })?;
        let patched = with_header_entry(path, &bytes, BUILD_META_KEY, json)?;
        drop(bytes);
        std::fs::write(&tmp, &patched).map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))?;
        Ok(patched.len() as u64)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
