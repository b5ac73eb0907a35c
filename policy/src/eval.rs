//! Closed-loop evaluation (paper §V, DESIGN.md §8): a checkpoint's policy drives the EV
//! in every (task type, target slot) cell, the OV is driven by its noise-free expert as
//! in data collection, and the episodes are scored with the paper's metrics.
//!
//! - Splits: in-distribution [`ID_SLOTS`] = {15, 16}, out-of-distribution
//!   [`OOD_SLOTS`] = {11, 12}; time limits 45 / 45 / 60 s (types i / ii / iii: the
//!   world's `ScenarioConfig` defaults).
//! - Seeds: the episodes of a cell are `seg_eval::rollout::episode_specs` of base seed
//!   [`EVAL_SEED`], the same derivation as collection and `seg-sim rollout`, from a
//!   base seed that no collection uses (collection uses small base seeds,
//!   `launch/collect.toml`'s `seed = 1`); [`check_disjoint`] checks the scenario seeds
//!   themselves against a data set's, and a test checks them against every seed that
//!   `collect.toml`'s base seed gives.
//! - In-process ([`evaluate`]) runs the same code as the graph (the lidar's cast, the
//!   [`PolicyDriver`], the OV's expert built as `seg-expert node --agent ov` builds it);
//!   [`evaluate_graph`] runs the same episodes through `launch/eval.toml`.

use crate::driver::{PolicyDriver, single_threaded_torch};
use crate::timing::InferenceTimes;
use anyhow::Context;
use seg_eval::report::{Table, TableRow};
use seg_eval::rollout::{EpisodeRecord, EpisodeSpec, episode_specs};
use seg_expert::{DriverInput, DriverStatus, ExpertOutput};
use seg_lidar::{Lidar, LidarConfig};
use seg_world::{Agent, Env, EnvConfig, EpisodeResult, MetricsRow, Scenario, TaskType};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// In-distribution target slots (the data set's).
pub const ID_SLOTS: [u8; 2] = [15, 16];
/// Out-of-distribution target slots.
pub const OOD_SLOTS: [u8; 2] = [11, 12];

/// Refuses, naming `what` (e.g. "validation slot"), a slot that is not one of the lot's
/// or is one of the held-out [`OOD_SLOTS`]: no data set and no checkpoint choice may use
/// them, so that the out-of-distribution evaluation stays out of distribution.
pub fn refuse_held_out_slots(slots: &[u8], what: &str) -> anyhow::Result<()> {
    if let Some(s) = slots.iter().find(|s| !(1..=seg_world::SLOT_COUNT).contains(*s)) {
        anyhow::bail!("{what} {s} is not a slot of the lot (1..={})", seg_world::SLOT_COUNT);
    }
    if let Some(s) = slots.iter().find(|s| OOD_SLOTS.contains(s)) {
        anyhow::bail!(
            "{what} {s} is held out for the out-of-distribution evaluation (never {} or {})",
            OOD_SLOTS[0],
            OOD_SLOTS[1]
        );
    }
    Ok(())
}
/// Base seed of the evaluation episodes ("EVAL" in ASCII, above every collection base
/// seed: collection base seeds are below 2^32).
pub const EVAL_SEED: u64 = 0x4556_414C_0000_0001;
/// Episodes per (task type, slot) cell by default: 120, i.e. 240 per task type and split,
/// enough to tell 99 % from 97 % (a 95 % Wilson interval of 240/240 is [98.4, 100]).
pub const DEFAULT_EPISODES_PER_CELL: u32 = 120;
/// The paper's episodes per cell (§V: 24 per task type and slot).
pub const PAPER_EPISODES_PER_CELL: u32 = 24;

/// Which target slots to evaluate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// In-distribution, slots {15, 16}.
    Id,
    /// Out-of-distribution, slots {11, 12}.
    Ood,
    /// Both, one table each.
    All,
}

impl Split {
    /// The slot groups of the split, one table each.
    pub fn groups(self) -> Vec<Vec<u8>> {
        match self {
            Split::Id => vec![ID_SLOTS.to_vec()],
            Split::Ood => vec![OOD_SLOTS.to_vec()],
            Split::All => vec![ID_SLOTS.to_vec(), OOD_SLOTS.to_vec()],
        }
    }

    /// Every slot of the split.
    pub fn slots(self) -> Vec<u8> {
        self.groups().concat()
    }
}

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Task types.
    pub types: Vec<TaskType>,
    /// Target slots.
    pub split: Split,
    /// Target slots instead of the split's, as one group (validation on slots beyond the
    /// in-distribution pair: [`crate::select`]); `None`: the split's.
    pub slots: Option<Vec<u8>>,
    /// Episodes per (type, slot) cell.
    pub episodes_per_cell: u32,
    /// Base seed of the episodes.
    pub seed: u64,
    /// Worker threads (results do not depend on it).
    pub jobs: usize,
    /// Keep every tick (for pictures).
    pub record: bool,
    /// Name of the method in the tables (default: the checkpoint's algorithm).
    pub method: Option<String>,
    /// How the policy's actions become grid actions (default: the checkpoint's).
    pub executor: Option<seg_world::Executor>,
    /// Also run a shadow expert (noise-free, fed the policy's own states; it never
    /// drives) and keep its proposal beside the policy's action at every tick
    /// ([`EvalEpisode::shadow`]): where the policy's error grows before a failure.
    pub shadow: bool,
    /// The lidar shield between the policy and the car ([`crate::shield`]); `None`: off.
    pub shield: Option<crate::ShieldConfig>,
    /// The critic-guided choice among neighbouring grid actions
    /// ([`crate::driver::QSelectConfig`]); `None`: off.
    pub q_select: Option<crate::driver::QSelectConfig>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            types: TaskType::ALL.to_vec(),
            split: Split::All,
            slots: None,
            episodes_per_cell: DEFAULT_EPISODES_PER_CELL,
            seed: EVAL_SEED,
            jobs: 1,
            record: false,
            method: None,
            executor: None,
            shadow: false,
            shield: None,
            q_select: None,
        }
    }
}

impl EvalOptions {
    /// The target slots: [`Self::slots`] if given, else the split's.
    pub fn target_slots(&self) -> Vec<u8> {
        self.slots.clone().unwrap_or_else(|| self.split.slots())
    }

    /// The episodes, in the sim node's order (types, then slots, then index).
    pub fn specs(&self) -> Vec<EpisodeSpec> {
        episode_specs(&self.types, &self.target_slots(), self.episodes_per_cell, self.seed)
    }
}

/// One evaluated episode, as both evaluation paths report it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalEpisode {
    /// Task type.
    pub task_type: TaskType,
    /// Target slot.
    pub slot: u8,
    /// Index in its cell.
    pub index: u32,
    /// Scenario seed.
    pub seed: u64,
    /// Steps.
    pub ticks: u32,
    /// The result (outcome, errors, time).
    pub result: EpisodeResult,
    /// The EV's executed actions.
    pub ev_actions: Vec<[f64; 3]>,
    /// With [`EvalOptions::shadow`]: per tick, the policy's continuous action and the
    /// shadow expert's proposal for the same state (`[policy a1, a2, a3, expert a1, a2,
    /// a3]`, f32).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shadow: Vec<[f32; 6]>,
    /// With [`EvalOptions::shadow`]: per tick, what the shadow expert saw and did: the
    /// distance between the two cars' rear axles (m; -1 without an OV) and the shadow's
    /// status as `seg_msgs/ExpertAction`'s `STATUS_*` code (0 waiting, 1 planning, 2
    /// tracking, 3 done, 4 failed), then the EV's signed speed (m/s), the OV's (m/s; -1
    /// without an OV) and whether the OV has parked (1, else 0; -1 without an OV).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shadow_context: Vec<[f32; 5]>,
    /// With [`EvalOptions::shield`]: the ticks on which the shield braked instead of the
    /// policy's action.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shield_braked: u32,
    /// With [`EvalOptions::q_select`]: the ticks on which the critics' choice was
    /// executed instead of the policy's action.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub q_overrides: u32,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if takes a reference
fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// An evaluation's outcome.
#[derive(Debug)]
pub struct EvalRun {
    /// The method's name in the tables.
    pub method: String,
    /// Every episode, in [`EvalOptions::specs`] order.
    pub episodes: Vec<EvalEpisode>,
    /// The full records (ticks kept when [`EvalOptions::record`]); empty for the graph.
    pub records: Vec<EpisodeRecord>,
    /// Per-tick inference times over all episodes (in-process only).
    pub times: InferenceTimes,
}

impl EvalRun {
    /// One table per slot group of `split` (method x task type).
    pub fn tables(&self, types: &[TaskType], split: Split) -> Vec<Table> {
        split.groups().iter().map(|slots| table(&self.method, types, slots, &self.episodes)).collect()
    }
}

/// The paper's table for `slots`: one row per task type.
pub fn table(method: &str, types: &[TaskType], slots: &[u8], episodes: &[EvalEpisode]) -> Table {
    let rows = types
        .iter()
        .map(|&t| {
            let res: Vec<EpisodeResult> = episodes
                .iter()
                .filter(|e| e.task_type == t && slots.contains(&e.slot))
                .map(|e| e.result.clone())
                .collect();
            TableRow { method: method.to_owned(), task_type: t, metrics: MetricsRow::from_episodes(&res) }
        })
        .collect();
    Table { split: Table::split_name(slots), rows }
}

/// Runs one episode with `driver` on the EV; the OV (types ii, iii) by its noise-free
/// expert, built as the `seg-expert node --agent ov` of the graph builds it.
pub fn run_policy_episode(
    env_cfg: &EnvConfig,
    lidar: &Lidar,
    driver: &mut PolicyDriver,
    spec: EpisodeSpec,
    record: bool,
) -> anyhow::Result<(EvalEpisode, EpisodeRecord)> {
    run_policy_episode_with(env_cfg, lidar, driver, spec, record, false)
}

/// [`run_policy_episode`], with a shadow expert when `shadow` ([`EvalOptions::shadow`]).
pub fn run_policy_episode_with(
    env_cfg: &EnvConfig,
    lidar: &Lidar,
    driver: &mut PolicyDriver,
    spec: EpisodeSpec,
    record: bool,
    shadow: bool,
) -> anyhow::Result<(EvalEpisode, EpisodeRecord)> {
    let scenario = Scenario::generate(env_cfg, spec.seed, spec.task_type, spec.slot)
        .with_context(|| format!("scenario type {} slot S{} seed {}", spec.task_type, spec.slot, spec.seed))?;
    let mut env = Env::with_scenario(env_cfg.clone(), &scenario)?;
    let mut ov = seg_expert::ExpertPair::driver_for(Agent::Ov, &env, 0.0).context("building the OV's expert")?;
    driver.start_episode(env.ev_target());
    let shadow = if shadow {
        seg_expert::ExpertPair::driver_for(Agent::Ego, &env, 0.0).context("building the shadow expert")?
    } else {
        None
    };
    let mut ego = EpisodeDriver { driver, lidar, spec, shadow, shadow_rows: Vec::new(), shadow_context: Vec::new() };
    let mut actions = Vec::new();
    let driven = seg_eval::episode::drive(&mut env, &mut ego, ov.as_mut(), record, |_, t| {
        actions.push(t.ev_out.executed.to_array());
    })?;
    let shadow_rows = std::mem::take(&mut ego.shadow_rows);
    let shadow_context = std::mem::take(&mut ego.shadow_context);
    let ep = EvalEpisode {
        task_type: spec.task_type,
        slot: spec.slot,
        index: spec.index,
        seed: spec.seed,
        ticks: u32::try_from(env.tick()).unwrap_or(u32::MAX),
        result: driven.result.clone(),
        ev_actions: actions,
        shadow: shadow_rows,
        shadow_context,
        shield_braked: ego.driver.shield().map_or(0, crate::Shield::interventions),
        q_overrides: ego.driver.q_overrides(),
    };
    Ok((ep, EpisodeRecord::new(spec, scenario, &env, driven)))
}

/// The learned policy as the EV's [`seg_eval::episode::Driver`]: the lidar scan of the
/// world, the driver's grid action, and (with a shadow expert) the expert's proposal
/// for the same state beside the policy's continuous action.
struct EpisodeDriver<'a> {
    driver: &'a mut PolicyDriver,
    lidar: &'a Lidar,
    spec: EpisodeSpec,
    shadow: Option<seg_expert::ExpertDriver>,
    shadow_rows: Vec<[f32; 6]>,
    shadow_context: Vec<[f32; 5]>,
}

impl seg_eval::episode::Driver for EpisodeDriver<'_> {
    fn act(&mut self, env: &Env, input: &DriverInput) -> anyhow::Result<ExpertOutput> {
        let scan = seg_eval::scene::scan_env(self.lidar, env);
        let a = self.driver.act(&scan, env.ev()).with_context(|| {
            let s = &self.spec;
            format!("tick {} of type {} S{} seed {}", env.tick(), s.task_type, s.slot, s.seed)
        })?;
        if let Some(x) = self.shadow.as_mut() {
            let out = x.act(input);
            let p = out.proposal.clamped().to_array();
            let c = a.continuous.to_array();
            self.shadow_rows.push([c[0], c[1], c[2], p[0], p[1], p[2]].map(|v| v as f32));
            let gap = input.other.map_or(-1.0, |o| input.own.pose.distance(&o.state.pose));
            let (ov_speed, ov_parked) =
                input.other.map_or((-1.0, -1.0), |o| (o.state.speed_mps, if o.parked { 1.0 } else { 0.0 }));
            self.shadow_context.push(
                [
                    gap,
                    f64::from(seg_convert::expert_status_to_msg(out.status)),
                    input.own.speed_mps,
                    ov_speed,
                    ov_parked,
                ]
                .map(|v| v as f32),
            );
        }
        Ok(ExpertOutput {
            proposal: a.continuous,
            expert_index: a.index,
            expert_action: a.action,
            executed_index: a.index,
            executed: a.action,
            noise: false,
            status: DriverStatus::Tracking,
            replans: 0,
            tracking: None,
        })
    }
}

type ResultSlot = Mutex<Option<anyhow::Result<(EvalEpisode, EpisodeRecord)>>>;

/// Evaluates the checkpoint at `ckpt` (file or run folder) in-process on `opts.jobs`
/// threads (one policy per thread, libtorch single-threaded); `progress` is called
/// after each episode with the number done.
pub fn evaluate(
    ckpt: &Path,
    opts: &EvalOptions,
    progress: &(dyn Fn(usize, &EvalEpisode) + Sync),
) -> anyhow::Result<EvalRun> {
    single_threaded_torch();
    let specs = opts.specs();
    anyhow::ensure!(!specs.is_empty(), "nothing to evaluate (no task types or episodes)");
    // Load once up front so that a bad checkpoint fails before any thread starts.
    let load = || -> anyhow::Result<PolicyDriver> {
        let mut d = PolicyDriver::load(ckpt)?;
        if let Some(e) = opts.executor {
            d.set_executor(e);
        }
        d.set_shield(opts.shield);
        d.set_q_select(opts.q_select)?;
        Ok(d)
    };
    let first = load()?;
    let method = opts.method.clone().unwrap_or_else(|| first.algorithm().to_owned());
    let env_cfg = EnvConfig::default();
    let jobs = opts.jobs.max(1).min(specs.len());
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Vec<ResultSlot> = specs.iter().map(|_| Mutex::new(None)).collect();
    let times = Mutex::new(InferenceTimes::default());
    let first = Mutex::new(Some(first));
    std::thread::scope(|s| -> anyhow::Result<()> {
        let mut handles = Vec::new();
        for _ in 0..jobs {
            handles.push(s.spawn(|| -> anyhow::Result<()> {
                single_threaded_torch();
                let taken = first.lock().ok().and_then(|mut f| f.take());
                let mut driver = match taken {
                    Some(d) => d,
                    None => load()?,
                };
                let lidar = Lidar::new(LidarConfig::default())?;
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= specs.len() {
                        break;
                    }
                    let r = run_policy_episode_with(&env_cfg, &lidar, &mut driver, specs[i], opts.record, opts.shadow);
                    if let Ok((ep, _)) = &r {
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, ep);
                    }
                    if let Ok(mut slot) = results[i].lock() {
                        *slot = Some(r);
                    }
                }
                if let Ok(mut t) = times.lock() {
                    t.extend(driver.times());
                }
                Ok(())
            }));
        }
        for h in handles {
            h.join().map_err(|_| anyhow::anyhow!("an evaluation thread panicked"))??;
        }
        Ok(())
    })?;
    let mut episodes = Vec::with_capacity(specs.len());
    let mut records = Vec::with_capacity(specs.len());
    for (slot, spec) in results.into_iter().zip(&specs) {
        let r =
            slot.into_inner().ok().flatten().unwrap_or_else(|| Err(anyhow::anyhow!("episode {spec:?} was not run")))?;
        episodes.push(r.0);
        records.push(r.1);
    }
    let times = times.into_inner().unwrap_or_default();
    Ok(EvalRun { method, episodes, records, times })
}

/// Where the episodes fail, per (task type, slot) cell, as Markdown: outcomes; the
/// collisions by what the EV touched (a wall, the car in slot N, the OV) with the median
/// distance from the target then; the timeouts with the median distance at the end
/// (far: the car never set off or stalled early; near: it stopped short in the slot).
pub fn breakdown(episodes: &[EvalEpisode]) -> String {
    use std::collections::BTreeMap;
    use std::fmt::Write as _;
    let median = |v: &mut Vec<f64>| -> String {
        if v.is_empty() {
            return "-".to_owned();
        }
        v.sort_by(f64::total_cmp);
        format!("{:.1}", v[v.len() / 2])
    };
    let mut cells: BTreeMap<(TaskType, u8), Vec<&EvalEpisode>> = BTreeMap::new();
    for e in episodes {
        cells.entry((e.task_type, e.slot)).or_default().push(e);
    }
    let mut s = String::from(
        "| type | slot | episodes | success | target failure | collision | collided with (count) | collision distance m (median) | timeout | timeout distance m (median) |\n\
         |---|---|---:|---:|---:|---:|---|---:|---:|---:|\n",
    );
    for ((t, slot), eps) in &cells {
        let n = eps.len();
        let count = |o: seg_world::Outcome| eps.iter().filter(|e| e.result.outcome == o).count();
        let mut with: BTreeMap<String, usize> = BTreeMap::new();
        let (mut d_coll, mut d_to) = (Vec::new(), Vec::new());
        for e in eps {
            match e.result.outcome {
                seg_world::Outcome::Collision => {
                    let what = e.result.collision.as_ref().map_or_else(
                        || "?".to_owned(),
                        |c| match c.with {
                            seg_world::ObstacleKind::Wall => "wall".to_owned(),
                            seg_world::ObstacleKind::ParkedCar { slot } => format!("car in S{slot}"),
                            seg_world::ObstacleKind::Vehicle(_) => "the OV".to_owned(),
                        },
                    );
                    *with.entry(what).or_insert(0) += 1;
                    d_coll.push(e.result.position_error_m);
                }
                seg_world::Outcome::Timeout => d_to.push(e.result.position_error_m),
                _ => {}
            }
        }
        let with = if with.is_empty() {
            "-".to_owned()
        } else {
            let mut v: Vec<(String, usize)> = with.into_iter().collect();
            v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
            v.iter().map(|(k, c)| format!("{k} ({c})")).collect::<Vec<_>>().join(", ")
        };
        let _ = writeln!(
            s,
            "| {t} | S{slot} | {n} | {} | {} | {} | {with} | {} | {} | {} |",
            count(seg_world::Outcome::Success),
            count(seg_world::Outcome::TargetFailure),
            count(seg_world::Outcome::Collision),
            median(&mut d_coll),
            count(seg_world::Outcome::Timeout),
            median(&mut d_to),
        );
    }
    s
}

/// The shadow expert's view ([`EvalOptions::shadow`]) as Markdown: per (task type, slot)
/// and outcome, the mean absolute difference between the policy's action and the
/// shadow expert's proposal in acceleration and steering, and the share of ticks with
/// the other gear, over whole episodes and over their last 3 s (30 ticks). `None` when
/// no episode has shadow rows.
pub fn shadow_summary(episodes: &[EvalEpisode]) -> Option<String> {
    use std::collections::BTreeMap;
    use std::fmt::Write as _;
    /// Sums over ticks: count, |accel diff|, |steer diff|, ticks in the other gear.
    #[derive(Default)]
    struct Sums {
        n: usize,
        accel: f64,
        steer: f64,
        gear: usize,
    }
    impl Sums {
        fn add(&mut self, da: f64, ds: f64, gear: usize) {
            self.n += 1;
            self.accel += da;
            self.steer += ds;
            self.gear += gear;
        }
        fn means(&self) -> (f64, f64, f64) {
            let n = self.n.max(1) as f64;
            (self.accel / n, self.steer / n, 100.0 * self.gear as f64 / n)
        }
    }
    /// A cell: its episodes, every tick, the last 3 s of each episode.
    #[derive(Default)]
    struct Acc {
        episodes: usize,
        all: Sums,
        last: Sums,
    }
    if episodes.iter().all(|e| e.shadow.is_empty()) {
        return None;
    }
    let mut cells: BTreeMap<(TaskType, u8, &'static str), Acc> = BTreeMap::new();
    for e in episodes.iter().filter(|e| !e.shadow.is_empty()) {
        let acc = cells.entry((e.task_type, e.slot, e.result.outcome.as_str())).or_default();
        acc.episodes += 1;
        let last_from = e.shadow.len().saturating_sub(30);
        for (i, r) in e.shadow.iter().enumerate() {
            let (da, ds) = (f64::from((r[0] - r[3]).abs()), f64::from((r[1] - r[4]).abs()));
            let gear = usize::from((r[2] >= 0.0) != (r[5] >= 0.0));
            acc.all.add(da, ds, gear);
            if i >= last_from {
                acc.last.add(da, ds, gear);
            }
        }
    }
    let mut s = String::from(
        "| type | slot | outcome | episodes | mean abs accel diff | mean abs steer diff | other gear (%) | last 3 s: accel | steer | other gear (%) |\n\
         |---|---|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for ((t, slot, outcome), a) in &cells {
        let ((aa, sa, ga), (al, sl, gl)) = (a.all.means(), a.last.means());
        let _ = writeln!(
            s,
            "| {t} | S{slot} | {outcome} | {} | {aa:.3} | {sa:.3} | {ga:.1} | {al:.3} | {sl:.3} | {gl:.1} |",
            a.episodes
        );
    }
    Some(s)
}

/// Fails if any evaluation episode's scenario seed is one of `dataset_seeds`.
pub fn check_disjoint(specs: &[EpisodeSpec], dataset_seeds: &[u64]) -> anyhow::Result<()> {
    let set: std::collections::HashSet<u64> = dataset_seeds.iter().copied().collect();
    let shared: Vec<&EpisodeSpec> = specs.iter().filter(|s| set.contains(&s.seed)).collect();
    anyhow::ensure!(
        shared.is_empty(),
        "{} evaluation episodes use scenario seeds of the data set, e.g. type {} S{} index {} seed {}",
        shared.len(),
        shared[0].task_type,
        shared[0].slot,
        shared[0].index,
        shared[0].seed
    );
    Ok(())
}

/// Writes one top-view PNG per recorded episode into `dir` (trajectory coloured by
/// speed, key frames every 5 s); returns the files.
pub fn render_episodes(dir: &Path, method: &str, records: &[EpisodeRecord]) -> anyhow::Result<Vec<PathBuf>> {
    seg_eval::scene::render_episodes(dir, Some(method), &EnvConfig::default(), records)
}

/// How [`evaluate_graph`] runs the graph.
#[derive(Clone, Debug)]
pub struct GraphOptions {
    /// The `seg-launch` executable.
    pub launcher: PathBuf,
    /// The graph file (`launch/eval.toml`).
    pub graph_file: PathBuf,
    /// The run directory (logs, params, the recording, the sim's summary).
    pub run_dir: PathBuf,
}

impl GraphOptions {
    /// `seg-launch` beside the running executable, `launch/eval.toml` of the working
    /// directory (else of the source tree), and `run_dir`.
    pub fn beside_current_exe(run_dir: PathBuf) -> anyhow::Result<Self> {
        let launcher = seg_common::bins::sibling_binary("seg-launch")?;
        let local = PathBuf::from("launch/eval.toml");
        let graph_file =
            if local.is_file() { local } else { Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/eval.toml") };
        Ok(Self { launcher, graph_file, run_dir })
    }
}

/// Runs `opts`' episodes through the graph (`seg-launch launch/eval.toml`: sim,
/// lidar, the policy node, the OV expert, the recorder) and reads the results back:
/// outcome and metrics from the recording's END events, the executed actions from
/// the sim's summary.
pub fn evaluate_graph(ckpt: &Path, opts: &EvalOptions, graph: &GraphOptions) -> anyhow::Result<EvalRun> {
    anyhow::ensure!(
        opts.shield.is_none(),
        "the shield runs in-process only: the graph's policy node has no shield (drop --graph or --shield)"
    );
    anyhow::ensure!(
        opts.q_select.is_none(),
        "--q-select runs in-process only: the graph's policy node does not load critics (drop --graph or --q-select)"
    );
    let ckpt = crate::driver::resolve_checkpoint(ckpt)?;
    let ckpt = std::fs::canonicalize(&ckpt).with_context(|| format!("resolving {}", ckpt.display()))?;
    // The method name comes from the checkpoint's metadata (cheap: the header only).
    let meta = seg_nets::Checkpoint::read(&ckpt).with_context(|| format!("reading {}", ckpt.display()))?.meta;
    let method = opts.method.clone().unwrap_or(meta.algorithm);
    std::fs::create_dir_all(&graph.run_dir).with_context(|| format!("creating {}", graph.run_dir.display()))?;
    let run_dir = std::fs::canonicalize(&graph.run_dir)?;
    let summary_path = run_dir.join("summary.json");
    let _ = std::fs::remove_file(&summary_path);
    let toml_list = |v: Vec<String>| format!("[{}]", v.join(", "));
    let types = toml_list(opts.types.iter().map(|t| format!("\"{t}\"")).collect());
    let slots = toml_list(opts.target_slots().iter().map(u8::to_string).collect());
    let sets = [
        format!("policy.ckpt={:?}", ckpt.display().to_string()),
        format!("sim.task_types={types}"),
        format!("sim.slots={slots}"),
        format!("sim.episodes_per_cell={}", opts.episodes_per_cell),
        format!("sim.seed={}", opts.seed),
        format!("sim.summary_path={:?}", summary_path.display().to_string()),
    ];
    let mut sets = sets.to_vec();
    if let Some(e) = opts.executor {
        let name = serde_json::to_value(e)?.as_str().unwrap_or("nearest").to_owned();
        sets.push(format!("policy.executor={name:?}"));
    }
    let mut cmd = std::process::Command::new(&graph.launcher);
    cmd.arg(&graph.graph_file).arg("--run-dir").arg(&run_dir);
    for s in &sets {
        cmd.arg("--set").arg(s);
    }
    let status = cmd.status().with_context(|| format!("running {}", graph.launcher.display()))?;
    anyhow::ensure!(
        status.success(),
        "the evaluation graph failed ({status}); logs in {}",
        run_dir.join("logs").display()
    );
    let episodes = read_graph_results(&summary_path, &run_dir.join("eval.mcap"))?;
    let want = opts.specs();
    anyhow::ensure!(episodes.len() == want.len(), "the graph ran {} episodes, expected {}", episodes.len(), want.len());
    for (e, s) in episodes.iter().zip(&want) {
        anyhow::ensure!(
            (e.task_type, e.slot, e.index, e.seed) == (s.task_type, s.slot, s.index, s.seed),
            "the graph's episode order differs from the specs at seed {}",
            e.seed
        );
    }
    Ok(EvalRun { method, episodes, records: Vec::new(), times: InferenceTimes::default() })
}

/// The sim's summary (`summary_path`) and the END events of the recording.
pub fn read_graph_results(summary_path: &Path, mcap: &Path) -> anyhow::Result<Vec<EvalEpisode>> {
    let text = std::fs::read_to_string(summary_path).with_context(|| format!("reading {}", summary_path.display()))?;
    let summary: seg_eval::summary::RunSummary =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", summary_path.display()))?;
    let events = read_episode_events(mcap)?;
    let mut out = Vec::with_capacity(summary.episodes.len());
    for s in &summary.episodes {
        let end = events
            .iter()
            .find(|e| e.episode == s.episode && e.kind == seg_msgs::EpisodeEvent::KIND_END)
            .with_context(|| format!("{}: no END event of episode {}", mcap.display(), s.episode))?;
        let outcome = match end.outcome() {
            Ok(Some(o)) => world_outcome(o).with_context(|| format!("episode {}: outcome {o:?}", s.episode))?,
            other => anyhow::bail!("episode {}: END event without an outcome ({other:?})", s.episode),
        };
        anyhow::ensure!(
            outcome.as_str() == s.outcome,
            "episode {}: the recording says {outcome}, the sim's summary {}",
            s.episode,
            s.outcome
        );
        let m = &end.metrics;
        let result = EpisodeResult {
            seed: s.seed,
            task_type: s.task_type,
            ev_slot: s.slot,
            outcome,
            collision: None,
            position_error_m: m.position_error_m,
            yaw_error_deg: m.yaw_error_deg,
            lateral_error_m: m.lateral_error_m,
            longitudinal_error_m: m.longitudinal_error_m,
            strict_success: m.strict_success,
            duration_s: m.duration_s,
        };
        out.push(EvalEpisode {
            task_type: s.task_type,
            slot: s.slot,
            index: s.index,
            seed: s.seed,
            ticks: s.ticks,
            result,
            ev_actions: s.ev_actions.clone(),
            shadow: Vec::new(),
            shadow_context: Vec::new(),
            shield_braked: 0,
            q_overrides: 0,
        });
    }
    Ok(out)
}

/// Every `/episode` event of an MCAP recording (the recorder strips the namespace), read
/// with `seg-bag`'s reader like every other reader of recordings.
pub fn read_episode_events(mcap: &Path) -> anyhow::Result<Vec<seg_msgs::EpisodeEvent>> {
    let bag = seg_bag::Bag::open(mcap).with_context(|| format!("opening {}", mcap.display()))?;
    let events = bag
        .read_all::<seg_msgs::EpisodeEvent>("/episode")
        .with_context(|| format!("{}: reading the /episode events", mcap.display()))?;
    Ok(events.into_iter().map(|m| m.msg).collect())
}

fn world_outcome(o: seg_msgs::Outcome) -> Option<seg_world::Outcome> {
    use seg_world::Outcome as W;
    match o {
        seg_msgs::Outcome::Success => Some(W::Success),
        seg_msgs::Outcome::TargetFailure => Some(W::TargetFailure),
        seg_msgs::Outcome::Collision => Some(W::Collision),
        seg_msgs::Outcome::Timeout => Some(W::Timeout),
        seg_msgs::Outcome::Aborted => None,
    }
}

/// Whether two runs' episodes agree: the same episodes, outcomes, tick counts and
/// executed actions, and the same metrics tables. `Err` names the first difference.
pub fn compare_runs(a: &[EvalEpisode], b: &[EvalEpisode]) -> anyhow::Result<()> {
    anyhow::ensure!(a.len() == b.len(), "{} vs {} episodes", a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        let id = format!("type {} S{} index {} seed {}", x.task_type, x.slot, x.index, x.seed);
        anyhow::ensure!(
            (x.task_type, x.slot, x.index, x.seed) == (y.task_type, y.slot, y.index, y.seed),
            "{id}: other episode"
        );
        anyhow::ensure!(x.result.outcome == y.result.outcome, "{id}: {} vs {}", x.result.outcome, y.result.outcome);
        anyhow::ensure!(x.ticks == y.ticks, "{id}: {} vs {} ticks", x.ticks, y.ticks);
        if let Some(k) = x.ev_actions.iter().zip(&y.ev_actions).position(|(p, q)| p != q) {
            anyhow::bail!("{id}: tick {k}: actions {:?} vs {:?}", x.ev_actions[k], y.ev_actions[k]);
        }
        anyhow::ensure!(x.result == y.result, "{id}: results differ: {:?} vs {:?}", x.result, y.result);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An episode of `(type, slot)` that ended `outcome`, `with` what (collisions), at
    /// `d` m from the target.
    fn ended(t: &str, slot: u8, index: u32, outcome: &str, with: &serde_json::Value, d: f64) -> EvalEpisode {
        let collision = (outcome == "collision")
            .then(|| serde_json::json!({"agent": "Ego", "with": with, "substep": 3, "time_s": 20.0}));
        serde_json::from_value(serde_json::json!({
            "task_type": t, "slot": slot, "index": index, "seed": 1000 + u64::from(index), "ticks": 200,
            "result": {
                "seed": 1000 + u64::from(index), "task_type": t, "ev_slot": slot, "outcome": outcome,
                "collision": collision, "position_error_m": d, "yaw_error_deg": 1.0, "lateral_error_m": 0.1,
                "longitudinal_error_m": 0.1, "strict_success": outcome == "success", "duration_s": 20.0
            },
            "ev_actions": []
        }))
        .unwrap()
    }

    #[test]
    fn breakdown_counts_outcomes_and_what_was_hit_per_cell() {
        use serde_json::json;
        let eps = vec![
            ended("iii", 16, 0, "success", &json!(null), 0.2),
            ended("iii", 16, 1, "collision", &json!("Wall"), 2.5),
            ended("iii", 16, 2, "collision", &json!({"Vehicle": "Ov"}), 9.1),
            ended("iii", 16, 3, "collision", &json!("Wall"), 1.5),
            ended("iii", 16, 4, "timeout", &json!(null), 30.0),
            ended("i", 15, 0, "success", &json!(null), 0.3),
            ended("i", 15, 1, "collision", &json!({"ParkedCar": {"slot": 14}}), 3.0),
            ended("i", 15, 2, "target_failure", &json!(null), 1.2),
        ];
        seg_common::snapshot::assert_snapshot(env!("CARGO_MANIFEST_DIR"), "breakdown.md", &breakdown(&eps));
    }

    /// `launch/collect.toml`'s sim base seed.
    fn collect_seed() -> u64 {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/collect.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let v: toml::Value = toml::from_str(&text).unwrap();
        let nodes = v["node"].as_array().unwrap();
        let sim = nodes.iter().find(|n| n["name"].as_str() == Some("sim")).unwrap();
        u64::try_from(sim["params"]["seed"].as_integer().unwrap()).unwrap()
    }

    #[test]
    fn evaluation_seeds_never_overlap_the_data_sets() {
        // Every scenario seed a collection with collect.toml's base seed (or any small
        // base seed) can use: all types, all slots, the first 1000 episodes per cell.
        let mut data = Vec::new();
        for base in [collect_seed(), 0, 1, 2, 3, 42] {
            data.extend(
                episode_specs(&TaskType::ALL, &(1..=32).collect::<Vec<u8>>(), 1000, base).iter().map(|s| s.seed),
            );
        }
        let opts = EvalOptions { episodes_per_cell: 1000, ..EvalOptions::default() };
        let eval = opts.specs();
        assert_eq!(eval.len(), 3 * 4 * 1000);
        check_disjoint(&eval, &data).unwrap();
        // And the check does catch an overlap.
        let clash = episode_specs(&[TaskType::I], &[15], 1, collect_seed());
        let err = check_disjoint(&clash, &data).unwrap_err().to_string();
        assert!(err.contains("1 evaluation episodes use scenario seeds of the data set"), "{err}");
        // The evaluation's own seeds differ per cell and index.
        let mut seeds: Vec<u64> = eval.iter().map(|s| s.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), eval.len());
    }

    #[test]
    fn splits_and_specs_follow_the_paper() {
        assert_eq!(Split::Id.slots(), vec![15, 16]);
        assert_eq!(Split::Ood.slots(), vec![11, 12]);
        assert_eq!(Split::All.groups(), vec![vec![15, 16], vec![11, 12]]);
        let opts = EvalOptions { split: Split::All, episodes_per_cell: 2, ..EvalOptions::default() };
        let specs = opts.specs();
        assert_eq!(specs.len(), 3 * 4 * 2);
        // The same seeds as the sim node's episode list for these params.
        assert_eq!(specs, episode_specs(&TaskType::ALL, &[15, 16, 11, 12], 2, EVAL_SEED));
        let cfg = EnvConfig::default();
        for (t, limit) in [(TaskType::I, 45.0), (TaskType::Ii, 45.0), (TaskType::Iii, 60.0)] {
            assert_eq!(cfg.scenario.time_limit_s(t), limit);
        }
    }
}
