//! `seg-study`: the whole study of the paper in one command (issue 6), on the data set
//! builder, learners and fit of `seg-train` and the evaluation of `seg-policy`.
//!
//! Stages, each skipped when its output is already there (so an interrupted run
//! resumes where it stopped; the settings are stored in `OUT/reproduce.toml` and a
//! resumed run must use the same):
//!
//! 1. **collect**: `seg-launch launch/collect.toml` (sim, lidar, the ego expert with
//!    epsilon 0.2, the OV expert, the recorder) -> `OUT/collect/collect.mcap`;
//! 2. **dataset**: the data set builder -> `OUT/dataset.safetensors`;
//! 3. **expert**: the expert's own table on the evaluation episodes (in-process
//!    rollout, no noise) -> `OUT/eval/expert/`;
//! 4. **train**: stage 1 once (the BC-pretrained encoder and action head) ->
//!    `OUT/train/stage1/`, then every method's stage 2 from it, `train.parallel`
//!    `seg-train fit` processes at a time -> `OUT/train/<algo>/` (output in
//!    `OUT/train/<algo>.log`);
//! 5. **eval** each method on both splits (in-process, `seg_policy::eval`) ->
//!    `OUT/eval/<algo>/`;
//! 6. **figures**: the paper's two qualitative episodes (type ii on S15, type iii on
//!    S11) of CQL -> `OUT/figures/`;
//! 7. **report**: `OUT/report.md` — both tables with the paper's numbers beside ours,
//!    the expert's table, the training curves and the figures.

use anyhow::Context;
use seg_eval::report::Table;
use seg_policy::eval::{EVAL_SEED, EvalOptions, EvalRun, OOD_SLOTS, Split, check_disjoint, render_episodes};
use seg_policy::select::{SnapshotStage, snapshots};
use seg_train::Algo;
use seg_train::config::TrainConfig;
use seg_train::fit::{FitOptions, FitSummary, fit};
use seg_world::{SLOT_COUNT, TaskType};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Data collection settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectSettings {
    /// Episodes per (task type, slot) cell (paper: 50 on 2 slots, 100 per task type).
    pub episodes_per_cell: u32,
    /// Base seed of the collection episodes.
    pub seed: u64,
    /// Target slots of the collection (paper: S15, S16). Never S11 or S12, the
    /// out-of-distribution split.
    #[serde(default = "paper_slots")]
    pub slots: Vec<u8>,
    /// Further `--set` arguments for the main collection's graph, after the study's own
    /// (e.g. `"ego_expert.config={ tracker = { profile = { decel_mps2 = 0.8 } } }"`:
    /// another expert for the data; none in the presets).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sets: Vec<String>,
    /// Further collections through the same graph, each its own recording, all of them
    /// built into the one data set (`[[collect.extra]]`; none in the presets).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra: Vec<ExtraCollect>,
}

/// A further collection ([`CollectSettings::extra`]): some task types on some slots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraCollect {
    /// Task types of this collection.
    pub types: Vec<TaskType>,
    /// Target slots (never S11 or S12).
    pub slots: Vec<u8>,
    /// Episodes per (task type, slot) cell.
    pub episodes_per_cell: u32,
    /// Base seed (another than the main collection's, or its episodes repeat).
    pub seed: u64,
    /// DAgger: a checkpoint (file or run folder) whose policy drives the EV while the
    /// noise-free expert labels each tick (`launch/collect-dagger.toml`), so the data
    /// set holds the states the learner reaches, with the expert's answers. None: the
    /// noisy expert drives (`launch/collect.toml`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<PathBuf>,
    /// Further `--set` arguments for this collection's graph, after the study's own
    /// (e.g. `"ego_expert.hold_rate=0.03"`: another behaviour noise for these episodes).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sets: Vec<String>,
    /// Build only this collection's episodes in which the EV holds (e.g. `keep = {
    /// min_s = 3.0, far_m = 8.0 }`: a standstill of 3 s or more beginning farther than
    /// 8 m from the target; [`seg_train::dataset::KeepHolds`]); the others are collected
    /// and left out of the data set. None: every episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep: Option<seg_train::dataset::KeepHolds>,
}

impl ExtraCollect {
    /// The task types as the sim's params name them (`"i"`, `"ii"`, `"iii"`).
    fn type_names(&self) -> Vec<&'static str> {
        self.types.iter().map(|t| t.as_str()).collect()
    }
}

/// The paper's collection slots.
fn paper_slots() -> Vec<u8> {
    vec![15, 16]
}

/// The training settings every preset changes from the paper's text, each with why
/// (docs/findings/2026-12-22-learning-gap.md has the measurements).
pub const ADAPTATIONS: &[(&str, &str)] = &[
    (
        "bc.target=proposal",
        "stage 1 imitates the expert's continuous proposal, not its grid action: a regression of grid atoms learns their \
         mean and rounds the expert's fine steering away",
    ),
    ("bc.lr=1e-3", "stage 1 learning rate (the paper gives none for BC)"),
    (
        "executor=error-diffusion",
        "the continuous action is projected onto the paper's grid with error diffusion (every executed action a grid \
         action; the rounding error carried to the next tick) instead of nearest-atom rounding",
    ),
    ("rl.actor_init=bc-head", "the RL actor starts from the stage 1 head instead of fresh weights"),
    (
        "rl.actor_warmup_steps=1000",
        "for the first 1,000 stage 2 steps only the critics learn: untrained critics would push the actor off the \
         stage 1 head",
    ),
    (
        "sampling.near_target_m=8",
        "transitions within 8 m of the target are drawn more often (with the next key): the manoeuvre into the slot is a \
         small share of the ticks and the one that needs precision",
    ),
    ("sampling.near_target_weight=4", "the weight of those transitions"),
    (
        "bc.loss=squared-error",
        "stage 1 regresses the squared error, so the rare large corrections (a stop, a gear change) weigh more",
    ),
    (
        "bc.ema=0.999",
        "stage 1's result is a moving average of its weights: the closed-loop success of the raw weights moves by tens of \
         points from one epoch to the next",
    ),
    ("rl.ema=0.999", "the same average over stage 2's encoder and actor"),
    (
        "rl.encoder_lr=0",
        "every method's stage 2 keeps stage 1's encoder: in CQL the critics' gradients moved the features under the actor, \
         8 points of mean validation success in distribution (findings rows 36, 37)",
    ),
    (
        "cql.bc_alpha=0.01",
        "a strong BC term in CQL's actor (lambda = 0.01 / mean|Q|): with 2.5, 0.5 or 0.1 the critics pulled the actor \
         off the stage 1 policy at S16 and every snapshot lost 5-20 points in distribution (rows 35-40); at this \
         weight CQL parks as BC fine-tuning does",
    ),
];

/// The reward constants the presets choose (the paper leaves them open).
pub const DATASET_ADAPTATIONS: &[(&str, &str)] = &[
    ("reward.eps_action=0.15", "the unsafe-action penalty applies from 0.15 away from a* (a deviation of one atom)"),
    ("reward.c_unsafe=5", "the unsafe-action penalty's weight"),
];

/// The paper preset's settings beyond [`ADAPTATIONS`]: its data covers S15/S16 only.
pub const PAPER_ADAPTATIONS: &[(&str, &str)] = &[(
    "net.pose_scales_m=[1.0,4.0]",
    "the heads also see the target pose near the car (tanh of the offsets at 1 m and 4 m scales): trained on S15/S16 \
     only, the policy otherwise times its turn-in on what the lidar sees of the row's east end and turns in too late \
     at S11/S12 (stage 1 alone, 48 episodes per cell: 44-77 % out of distribution without, 79-100 % with; findings \
     rows 42-49)",
)];

/// Both presets' settings of one baseline's stage 2 only (`train.method_sets`): the
/// paper's baselines.
pub const METHOD_ADAPTATIONS: &[(&str, &[(&str, &str)])] = &[
    (
        "bc",
        &[(
            "bc.target=executed",
            "the BC baseline imitates the data set's executed actions, as the paper's BC does (\"it blindly mimics all \
             behaviors\"), not the expert's labels that stage 1 and the BC terms use: on those labels BC parks as \
             CQL does (99.6 / 87.1 / 97.5 % in distribution, findings row 50)",
        )],
    ),
    (
        "td3-bc",
        &[(
            "td3bc.alpha=0.1",
            "TD3-BC's BC weight (lambda = alpha / mean|Q|; its authors' 2.5): at 2.5 the critics pull the actor off the \
             labels (BC error 0.18, 46-56 % in distribution after 20 epochs, findings row 55; 0 % after 80, row 50), \
             at 0.1 it stays near them (83-94 %, row 56)",
        )],
    ),
];

fn strings(sets: &[(&str, &str)]) -> Vec<String> {
    sets.iter().map(|(s, _)| (*s).to_owned()).collect()
}

/// The main job's aim for the first method's TSR in every (type, split) cell (issue 14).
pub const AIM_TSR: f64 = 0.9;

/// Why a `--set` of a preset is there, if it is one of [`ADAPTATIONS`],
/// [`PAPER_ADAPTATIONS`], [`DATASET_ADAPTATIONS`] or [`METHOD_ADAPTATIONS`].
fn why(set: &str) -> Option<&'static str> {
    let methods = METHOD_ADAPTATIONS.iter().flat_map(|(_, sets)| sets.iter());
    ADAPTATIONS
        .iter()
        .chain(PAPER_ADAPTATIONS)
        .chain(DATASET_ADAPTATIONS)
        .chain(methods)
        .find(|(s, _)| *s == set)
        .map(|(_, w)| *w)
}

/// Every slot of the lot but the out-of-distribution pair S11/S12: the wide collection
/// of the main job and of the beyond-the-paper preset.
pub fn wide_slots() -> Vec<u8> {
    (1..=SLOT_COUNT).filter(|s| !OOD_SLOTS.contains(s)).collect()
}

/// Data set settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSettings {
    /// `seg-train dataset --set` overrides (the reward's constants).
    #[serde(default)]
    pub sets: Vec<String>,
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSettings {
    /// Methods, in order (the first is the one of the qualitative figures).
    pub algos: Vec<Algo>,
    /// Stage 1 epochs (paper: 20).
    pub epochs_bc: usize,
    /// Stage 2 epochs (paper: 80).
    pub epochs_rl: usize,
    /// Cap on the gradient steps of stage 1 and of each method's stage 2 (0: none).
    pub max_steps: u64,
    /// Cap on the stage 2 gradient steps of the methods after the first (0: as many as
    /// the first). The main job's way to give the baselines less time.
    #[serde(default)]
    pub baseline_steps: u64,
    /// libtorch intra-op threads of each training process (0: the cores shared out
    /// among the `parallel` processes).
    pub threads: usize,
    /// Methods trained at once, each in its own `seg-train fit` process (0: one per
    /// core). Stage 1 trains first, once, and every method's stage 2 starts from it.
    #[serde(default = "one")]
    pub parallel: usize,
    /// Further `seg-train fit --set` overrides.
    pub sets: Vec<String>,
    /// Overrides of one method's stage 2 only, after `sets`, keyed by its name
    /// (`[train.method_sets] bc = ["bc.target=executed"]`).
    #[serde(default)]
    pub method_sets: BTreeMap<String, Vec<String>>,
    /// Choose checkpoints on validation episodes (`seg_policy::select`, another base seed
    /// than the evaluation's): with `select.bc_from_epoch > 0` stage 1 trains once
    /// (`train/stage1`) and the method's stage 2 starts from its best snapshot; with
    /// `select.rl_from_epoch > 0` every method's evaluated checkpoint is its best stage 2
    /// snapshot from that epoch on (its last one if it trained fewer epochs).
    #[serde(default)]
    pub select: SelectSettings,
}

fn one() -> usize {
    1
}

/// The machine's cores (1 if unknown).
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
}

impl TrainSettings {
    /// The training processes at once: `parallel`, 0 meaning one per core, at most one
    /// per method.
    pub fn parallel_processes(&self) -> usize {
        if self.parallel == 0 { cores() } else { self.parallel }.min(self.algos.len()).max(1)
    }
}

/// Checkpoint selection on validation episodes ([`TrainSettings::select`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectSettings {
    /// The first stage 1 epoch to choose from (0: no stage 1 selection).
    pub bc_from_epoch: usize,
    /// The first stage 2 epoch to choose from (0: no stage 2 selection: the last epoch).
    pub rl_from_epoch: usize,
    /// Validation episodes per (type, slot) cell.
    pub episodes_per_cell: u32,
    /// Target slots of the validation episodes (default S15/S16; never S11/S12). Slots the
    /// data set lacks make the choice one for generalisation too.
    #[serde(default = "id_slots")]
    pub slots: Vec<u8>,
}

fn id_slots() -> Vec<u8> {
    seg_policy::eval::ID_SLOTS.to_vec()
}

impl Default for SelectSettings {
    fn default() -> Self {
        Self {
            bc_from_epoch: 0,
            rl_from_epoch: 0,
            episodes_per_cell: seg_policy::select::VALIDATION_EPISODES_PER_CELL,
            slots: id_slots(),
        }
    }
}

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSettings {
    /// Episodes per (task type, slot) cell (paper: 24).
    pub episodes_per_cell: u32,
    /// Task types.
    pub types: Vec<TaskType>,
    /// Worker threads (0: one per core).
    pub jobs: usize,
}

/// The study's settings (`--config FILE` overrides the preset key by key).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReproduceConfig {
    /// Data collection.
    pub collect: CollectSettings,
    /// Building the data set from the recording.
    #[serde(default)]
    pub dataset: DatasetSettings,
    /// Training.
    pub train: TrainSettings,
    /// Evaluation.
    pub eval: EvalSettings,
}

impl ReproduceConfig {
    /// The paper's protocol: 100 episodes per task type on S15/S16 (epsilon 0.2), 20 + 80
    /// epochs, five methods, with the adaptations of [`ADAPTATIONS`] and
    /// [`PAPER_ADAPTATIONS`] (each named in the report); stage 1 trains once and its
    /// snapshot of epochs 10..20 with the best validation success starts every method's
    /// stage 2, which is evaluated at its last epoch; 120 evaluation episodes per (type,
    /// slot) cell.
    pub fn paper() -> Self {
        Self {
            collect: CollectSettings {
                episodes_per_cell: 50,
                seed: 1,
                slots: paper_slots(),
                sets: Vec::new(),
                extra: Vec::new(),
            },
            dataset: DatasetSettings { sets: strings(DATASET_ADAPTATIONS) },
            train: TrainSettings {
                algos: vec![Algo::Cql, Algo::Sac, Algo::SacN, Algo::Bc, Algo::Td3Bc],
                epochs_bc: 20,
                epochs_rl: 80,
                max_steps: 0,
                baseline_steps: 0,
                threads: 0,
                parallel: 0,
                sets: strings(ADAPTATIONS).into_iter().chain(strings(PAPER_ADAPTATIONS)).collect(),
                method_sets: METHOD_ADAPTATIONS.iter().map(|(m, sets)| ((*m).to_owned(), strings(sets))).collect(),
                select: SelectSettings { bc_from_epoch: 10, ..SelectSettings::default() },
            },
            eval: EvalSettings {
                episodes_per_cell: seg_policy::eval::DEFAULT_EPISODES_PER_CELL,
                types: TaskType::ALL.to_vec(),
                jobs: 0,
            },
        }
    }

    /// The README's main command: minutes on two cores.
    ///
    /// The collection covers every slot but S11/S12 ([`wide_slots`]: beyond the
    /// paper's S15/S16, still offline, still the noisy expert), 10 episodes per (type,
    /// slot) cell (900 episodes, seed 7: `models/best`'s data). Stage 1 trains 16 epochs
    /// once, with a moving average of its weights, and the snapshot of epochs 8..16 with
    /// the best validation success starts every method's stage 2; CQL trains 10 epochs
    /// ([`ADAPTATIONS`]), the other methods at most 2,000 stage 2 gradient steps;
    /// each method is evaluated with its best stage 2 snapshot from epoch 3 on (after the
    /// actor's warm-up) on validation episodes (48 per task type, another base seed than
    /// the evaluation's); 40 evaluation episodes per cell (80 per task type and split);
    /// libtorch on both cores.
    pub fn quick() -> Self {
        let mut c = Self::paper();
        c.collect = CollectSettings {
            episodes_per_cell: 10,
            seed: 7,
            slots: wide_slots(),
            sets: Vec::new(),
            extra: Vec::new(),
        };
        c.train.epochs_bc = 16;
        c.train.epochs_rl = 10;
        c.train.baseline_steps = 2000;
        c.train.threads = 0;
        c.train.parallel = 2;
        c.train.sets = strings(ADAPTATIONS);
        c.train.select = SelectSettings { bc_from_epoch: 8, rl_from_epoch: 3, ..SelectSettings::default() };
        c.eval.episodes_per_cell = 40;
        c
    }

    /// `base` with the keys of the TOML `text` (from `name`) replaced. The preset's
    /// `train.method_sets` of a method that `text` drops from `train.algos` go with it;
    /// those `text` gives itself must name one of the study's methods ([`run_with`]).
    pub fn with_overrides(base: &Self, name: &str, text: &str) -> anyhow::Result<Self> {
        let mut tree = toml::Value::try_from(base).context("serialising the preset")?;
        let over: toml::Value = toml::from_str(text).with_context(|| format!("{name}: not valid TOML"))?;
        let own: Vec<String> = over
            .get("train")
            .and_then(|t| t.get("method_sets"))
            .and_then(toml::Value::as_table)
            .map(|t| t.keys().cloned().collect())
            .unwrap_or_default();
        seg_common::params::merge(&mut tree, over);
        let mut cfg: Self = tree.try_into().with_context(|| format!("{name}: not a valid reproduce configuration"))?;
        let algos = cfg.train.algos.clone();
        cfg.train.method_sets.retain(|m, _| own.contains(m) || algos.iter().any(|a| a.name() == m));
        Ok(cfg)
    }
}

/// `seg-study` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct ReproduceArgs {
    /// Output folder (`runs/NAME`); an existing one is resumed.
    #[arg(long)]
    pub out: PathBuf,
    /// Settings (TOML with `[collect]`, `[train]`, `[eval]` keys), over the preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The small preset (the README's main command) instead of the paper's settings.
    #[arg(long)]
    pub quick: bool,
}

/// Paths of a study's outputs.
#[derive(Clone, Debug)]
pub struct Layout {
    /// The output folder.
    pub out: PathBuf,
}

impl Layout {
    fn p(&self, rel: &str) -> PathBuf {
        self.out.join(rel)
    }
    /// The recording of the collection in folder `dir` (`collect`, `collect-extraN`).
    pub fn recording(&self, dir: &str) -> PathBuf {
        self.p(dir).join("collect.mcap")
    }
    /// The data set.
    pub fn dataset(&self) -> PathBuf {
        self.p("dataset.safetensors")
    }
    /// A method's training folder.
    pub fn train(&self, algo: Algo) -> PathBuf {
        self.out.join("train").join(algo.name())
    }
    /// The shared stage 1 run every method's stage 2 starts from.
    pub fn stage1(&self) -> PathBuf {
        self.out.join("train").join("stage1")
    }
    /// The checkpoint a method is evaluated with: its snapshot chosen on validation
    /// episodes when `select` chooses stage 2 snapshots, else its run folder (the last
    /// epoch).
    pub fn policy(&self, algo: Algo, select: &SelectSettings) -> PathBuf {
        if select.rl_from_epoch > 0 { self.train(algo).join("selected") } else { self.train(algo) }
    }
    /// A method's (or `expert`'s) evaluation folder.
    pub fn eval(&self, method: &str) -> PathBuf {
        self.out.join("eval").join(method)
    }
    /// The report.
    pub fn report(&self) -> PathBuf {
        self.p("report.md")
    }
}

fn stage(name: &str) -> Instant {
    eprintln!("==> {name}");
    Instant::now()
}

fn done(name: &str, t: Instant) {
    eprintln!("    {name} done in {:.1} s", t.elapsed().as_secs_f64());
}

/// `seg-launch` and the other node binaries: beside this executable.
fn binary(name: &str) -> anyhow::Result<PathBuf> {
    Ok(seg_common::bins::sibling_binary(name)?)
}

/// The collections of `c`, each with its folder: the main one (`collect`, every task
/// type) and `collect-extra1`, `collect-extra2`, ... for [`CollectSettings::extra`].
fn collections(c: &CollectSettings) -> Vec<(String, ExtraCollect)> {
    let main = ExtraCollect {
        keep: None,
        policy: None,
        sets: c.sets.clone(),
        types: TaskType::ALL.to_vec(),
        slots: c.slots.clone(),
        episodes_per_cell: c.episodes_per_cell,
        seed: c.seed,
    };
    std::iter::once(("collect".to_string(), main))
        .chain(c.extra.iter().enumerate().map(|(k, e)| (format!("collect-extra{}", k + 1), e.clone())))
        .collect()
}

/// `launch/<name>` of the working directory, else of the source tree.
fn graph_file(name: &str) -> PathBuf {
    let local = Path::new("launch").join(name);
    if local.is_file() { local } else { Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch").join(name) }
}

/// Runs the study; returns the report's path.
pub fn run(args: &ReproduceArgs) -> anyhow::Result<PathBuf> {
    let base = if args.quick { ReproduceConfig::quick() } else { ReproduceConfig::paper() };
    let cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            ReproduceConfig::with_overrides(&base, &p.display().to_string(), &text)?
        }
        None => base,
    };
    run_with(&cfg, &args.out)
}

/// Runs the study with `cfg` into `out`.
pub fn run_with(cfg: &ReproduceConfig, out: &Path) -> anyhow::Result<PathBuf> {
    anyhow::ensure!(!cfg.train.algos.is_empty(), "train.algos is empty");
    anyhow::ensure!(!cfg.eval.types.is_empty(), "eval.types is empty");
    anyhow::ensure!(!cfg.collect.slots.is_empty(), "collect.slots is empty");
    let names: Vec<&str> = cfg.train.algos.iter().map(|a| a.name()).collect();
    if let Some(m) = cfg.train.method_sets.keys().find(|m| !names.contains(&m.as_str())) {
        anyhow::bail!("train.method_sets: `{m}` is not one of the study's methods ({})", names.join(", "));
    }
    seg_policy::eval::refuse_held_out_slots(&cfg.collect.slots, "collect.slots: slot")?;
    for set in &cfg.collect.sets {
        // The form only (`key.path=value`); the graph's launcher checks the node names.
        seg_common::params::apply_set(&mut toml::Table::new(), set)
            .with_context(|| format!("collect.sets: `{set}`"))?;
    }
    for (k, e) in cfg.collect.extra.iter().enumerate() {
        let what = format!("collect.extra[{k}]");
        anyhow::ensure!(!e.types.is_empty() && !e.slots.is_empty(), "{what}: types and slots must not be empty");
        anyhow::ensure!(e.seed != cfg.collect.seed, "{what}: seed {} is the main collection's", e.seed);
        seg_policy::eval::refuse_held_out_slots(&e.slots, &format!("{what}.slots: slot"))?;
        if let Some(p) = &e.policy {
            seg_policy::driver::resolve_checkpoint(p).with_context(|| format!("{what}.policy"))?;
        }
        for set in &e.sets {
            // The form only (`key.path=value`); the graph's launcher checks the node names.
            seg_common::params::apply_set(&mut toml::Table::new(), set)
                .with_context(|| format!("{what}.sets: `{set}`"))?;
        }
        if let Some(k) = &e.keep {
            k.validate().map_err(|m| anyhow::anyhow!("{what}.{m}"))?;
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let l = Layout { out: out.to_path_buf() };
    let settings = toml::to_string(cfg).context("serialising the settings")?;
    let stored = l.p("reproduce.toml");
    if let Ok(old) = std::fs::read_to_string(&stored) {
        anyhow::ensure!(
            old == settings,
            "{} holds a study with other settings ({}); use another --out or delete it",
            out.display(),
            stored.display()
        );
    } else {
        std::fs::write(&stored, &settings).with_context(|| format!("writing {}", stored.display()))?;
    }
    let started = Instant::now();
    // Stage wall times, kept across resumed runs (`timings.json`).
    let timings_path = l.p("timings.json");
    let mut timings: Vec<(String, f64)> =
        std::fs::read_to_string(&timings_path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
    let mut record = |name: String, secs: f64| -> anyhow::Result<()> {
        timings.retain(|(n, _)| *n != name);
        timings.push((name, secs));
        std::fs::write(&timings_path, serde_json::to_string_pretty(&timings)? + "\n")
            .with_context(|| format!("writing {}", timings_path.display()))
    };

    // 1. collect: the main collection into collect/, each extra one into collect-extraN/.
    let collections = collections(&cfg.collect);
    let to_collect: &[(String, ExtraCollect)] = if l.dataset().is_file() {
        eprintln!("==> collect: skipped ({} exists)", l.dataset().display());
        &[]
    } else {
        &collections
    };
    for (dir, c) in to_collect {
        let stage_name = if dir == "collect" { "collect".to_string() } else { format!("collect ({dir})") };
        if l.p(dir).join("DONE").is_file() {
            eprintln!("==> {stage_name}: done before");
            continue;
        }
        let graph = if c.policy.is_some() { "collect-dagger.toml" } else { "collect.toml" };
        let t = stage(&format!("{stage_name} (seg-launch launch/{graph})"));
        // An interrupted collection left a partial recording: start it over.
        if l.p(dir).exists() {
            std::fs::remove_dir_all(l.p(dir)).with_context(|| format!("removing {}", l.p(dir).display()))?;
        }
        // The graph's output (every node's log lines) goes to a file; the nodes' own logs
        // are in DIR/logs.
        let log_path = l.p(&format!("{dir}-launch.log"));
        let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
        let mut launch = std::process::Command::new(binary("seg-launch")?);
        launch.arg(graph_file(graph));
        if let Some(p) = &c.policy {
            let p = std::fs::canonicalize(p).with_context(|| format!("{dir}: the policy {}", p.display()))?;
            launch.arg("--set").arg(format!("policy.ckpt={:?}", p.display().to_string()));
        }
        let status = launch
            .args(["--set", &format!("sim.episodes_per_cell={}", c.episodes_per_cell)])
            .args(["--set", &format!("sim.seed={}", c.seed)])
            .args(["--set", &format!("sim.slots={:?}", c.slots)])
            .args(["--set", &format!("sim.task_types={:?}", c.type_names())])
            .args(c.sets.iter().flat_map(|s| ["--set", s.as_str()]))
            .arg("--run-dir")
            .arg(l.p(dir))
            .stdout(log.try_clone()?)
            .stderr(log)
            .status()
            .context("running seg-launch")?;
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        for line in last_lines(&text, if status.success() { 7 } else { 40 }) {
            eprintln!("    {line}");
        }
        anyhow::ensure!(
            status.success(),
            "collection failed ({status}); the graph's output is in {}, the nodes' logs in {}",
            log_path.display(),
            l.p(dir).join("logs").display()
        );
        std::fs::write(l.p(dir).join("DONE"), "")?;
        record(stage_name.clone(), t.elapsed().as_secs_f64())?;
        done(&stage_name, t);
    }

    // 2. dataset.
    if l.dataset().is_file() {
        eprintln!("==> dataset: done before");
    } else {
        let t = stage("dataset");
        let dcfg = seg_train::dataset::DatasetConfig::load(None, &cfg.dataset.sets)?;
        let mcaps: Vec<PathBuf> = collections.iter().map(|(dir, _)| l.recording(dir)).collect();
        let keep: Vec<_> = collections.iter().filter_map(|(dir, c)| c.keep.map(|k| (l.recording(dir), k))).collect();
        let built =
            seg_train::dataset::build_keeping(&mcaps, &keep, &dcfg, &seg_train::dataset::BuildOptions::default())?;
        for s in built.summary.sources.iter().filter(|s| s.keep.is_some()) {
            eprintln!(
                "    {}: {} of {} episodes kept ({} left out by its `keep`)",
                s.path, s.episodes_used, s.episodes_found, s.episodes_kept_out
            );
        }
        // (written to a temporary file and renamed: an interrupted write leaves no data set)
        seg_train::dataset::write(&l.dataset(), &built)?;
        record("dataset".into(), t.elapsed().as_secs_f64())?;
        done("dataset", t);
    }
    // Evaluation (and validation) worker threads.
    let jobs = if cfg.eval.jobs == 0 { cores() } else { cfg.eval.jobs };
    let eval_opts = |method: Option<String>, record: bool| EvalOptions {
        types: cfg.eval.types.clone(),
        split: Split::All,
        slots: None,
        episodes_per_cell: cfg.eval.episodes_per_cell,
        seed: EVAL_SEED,
        jobs,
        record,
        method,
        executor: None,
        shadow: false,
        shield: None,
        q_select: None,
    };
    // The evaluation episodes never use a data set seed (the data set lists its episodes).
    let ds_seeds: Vec<u64> = dataset_seeds(&l.dataset())?;
    check_disjoint(&eval_opts(None, false).specs(), &ds_seeds)?;

    // 3. the expert's table.
    let expert_dir = l.eval("expert");
    if expert_dir.join("eval-ood.json").is_file() {
        eprintln!("==> expert: done before");
    } else {
        let t = stage("expert evaluation (in-process rollout, no noise)");
        let run = expert_run(&eval_opts(Some("expert".into()), false))?;
        let tables = run.tables(&cfg.eval.types, Split::All);
        seg_policy::cli::write_outputs(&expert_dir, &run, &tables)?;
        record("expert".into(), t.elapsed().as_secs_f64())?;
        done("expert", t);
    }

    // 4. train.
    let first = cfg.train.algos[0];
    let sel = &cfg.train.select;
    let val_opts = seg_policy::select::validation_options(&cfg.eval.types, &sel.slots, sel.episodes_per_cell, jobs)
        .context("train.select.slots")?;
    check_disjoint(&val_opts.specs(), &ds_seeds)?;
    let parallel = cfg.train.parallel_processes();
    // libtorch threads per training process: `threads`, else the cores shared out.
    let threads = if cfg.train.threads == 0 { (cores() / parallel).max(1) } else { cfg.train.threads };
    let base_sets = |epochs_rl: usize, threads: usize| -> Vec<String> {
        let mut sets = vec![
            format!("epochs_bc={}", cfg.train.epochs_bc),
            format!("epochs_rl={epochs_rl}"),
            format!("threads={threads}"),
        ];
        sets.extend(cfg.train.sets.iter().cloned());
        sets
    };
    // 4a. stage 1, once (`train/stage1`): every method's stage 2 starts from it; with
    // `select.bc_from_epoch`, from its snapshot chosen on validation episodes.
    let stage1_done = l.stage1().join("summary.json").is_file()
        && (sel.bc_from_epoch == 0 || l.stage1().join("selected/selection.json").is_file());
    if stage1_done {
        eprintln!("==> stage 1: done before");
    } else {
        if !l.stage1().join("summary.json").is_file() {
            let t = stage("train stage 1 (BC pretraining of the encoder and action head)");
            let mut sets = base_sets(0, if cfg.train.threads == 0 { cores() } else { cfg.train.threads });
            if sel.bc_from_epoch > 0 {
                sets.push("checkpoint_every_epoch=true".into());
            }
            let tcfg = TrainConfig::resolve(None, &sets)?;
            let cap = (cfg.train.max_steps > 0).then_some(cfg.train.max_steps);
            let opts = FitOptions {
                algo: Algo::Bc,
                data: l.dataset(),
                out: l.stage1(),
                cfg: tcfg,
                max_steps: cap,
                pretrained: None,
                progress: false,
            };
            let s = fit(&opts).context("training stage 1")?;
            eprintln!("    {} steps ({:.1} steps/s)", s.steps_bc, s.steps_per_s_bc);
            record("train stage 1".into(), t.elapsed().as_secs_f64())?;
            done("train stage 1", t);
        }
        if sel.bc_from_epoch > 0 {
            let t = stage("choose stage 1 on validation episodes");
            let ckpts = snapshots(&l.stage1(), &[SnapshotStage::Pretrain], sel.bc_from_epoch)?;
            let chosen = choose(&ckpts, &val_opts)?;
            seg_policy::select::write_selection(&l.stage1().join("selected"), &chosen)?;
            record("select stage 1".into(), t.elapsed().as_secs_f64())?;
            done("select stage 1", t);
        }
    }
    let stage1 = if sel.bc_from_epoch > 0 {
        l.stage1().join("selected/checkpoint.safetensors")
    } else {
        l.stage1().join("pretrain.safetensors")
    };
    // 4b. stage 2 of every method, `parallel` `seg-train fit` processes at a time. With a
    // step cap, every method gets the same stage 2 steps (`max_steps`); the methods after
    // the first at most `baseline_steps`.
    let mut todo = Vec::new();
    for (i, &algo) in cfg.train.algos.iter().enumerate() {
        if l.train(algo).join("summary.json").is_file() {
            eprintln!("==> train {}: done before", algo.name());
            continue;
        }
        let mut sets = base_sets(cfg.train.epochs_rl, threads);
        sets.extend(cfg.train.method_sets.get(algo.name()).into_iter().flatten().cloned());
        if sel.rl_from_epoch > 0 {
            sets.push("checkpoint_every_epoch=true".into());
        }
        // Checked here, so that a bad key fails before any process starts.
        TrainConfig::resolve(None, &sets).with_context(|| format!("the settings of {}", algo.name()))?;
        let caps = [cfg.train.max_steps, if i == 0 { 0 } else { cfg.train.baseline_steps }];
        let max_steps = caps.into_iter().filter(|&c| c > 0).min();
        todo.push(FitJob { algo, data: l.dataset(), out: l.train(algo), sets, max_steps, pretrained: stage1.clone() });
    }
    if !todo.is_empty() {
        // Longest first, so that the processes end close together.
        let per_epoch = FitSummary::read(&l.stage1()).map_or(1, |s| s.steps_per_epoch);
        longest_first(&mut todo, per_epoch * cfg.train.epochs_rl as u64);
        let names: Vec<&str> = todo.iter().map(|j| j.algo.name()).collect();
        let t = stage(&format!(
            "train {} ({} at a time, each a `seg-train fit` process on {threads} thread(s); logs in {})",
            names.join(", "),
            parallel.min(todo.len()),
            l.p("train").display()
        ));
        for (algo, secs) in run_fits(&binary("seg-train")?, todo, parallel)? {
            record(format!("fit {}", algo.name()), secs)?;
        }
        record("train stage 2".into(), t.elapsed().as_secs_f64())?;
        done("train", t);
    }
    for &algo in &cfg.train.algos {
        let dir = l.train(algo);
        if sel.rl_from_epoch > 0 && !dir.join("selected").join("selection.json").is_file() {
            let t = stage(&format!("choose {} on validation episodes", algo.name()));
            let mut ckpts = snapshots(&dir, &[SnapshotStage::Rl], sel.rl_from_epoch)?;
            if ckpts.is_empty() {
                // Fewer epochs than `rl_from_epoch`: the last one.
                ckpts = snapshots(&dir, &[SnapshotStage::Rl], 1)?.last().cloned().into_iter().collect();
            }
            anyhow::ensure!(!ckpts.is_empty(), "{}: no stage 2 snapshot to choose from", dir.display());
            let chosen = choose(&ckpts, &val_opts)?;
            seg_policy::select::write_selection(&dir.join("selected"), &chosen)?;
            record(format!("select {}", algo.name()), t.elapsed().as_secs_f64())?;
            done("select", t);
        }
    }

    // 5. evaluate.
    for &algo in &cfg.train.algos {
        let dir = l.eval(algo.name());
        if dir.join("eval-ood.json").is_file() {
            eprintln!("==> eval {}: done before", algo.name());
            continue;
        }
        let t = stage(&format!("eval {}", algo.name()));
        let run =
            seg_policy::evaluate(&l.policy(algo, sel), &eval_opts(Some(algo.name().to_owned()), false), &|_, _| {})?;
        let tables = run.tables(&cfg.eval.types, Split::All);
        seg_policy::cli::write_outputs(&dir, &run, &tables)?;
        eprintln!("    {}", run.times.summary());
        record(format!("eval {}", algo.name()), t.elapsed().as_secs_f64())?;
        done("eval", t);
    }

    // 6. qualitative figures (the first method: CQL).
    let figs = l.p("figures");
    let todo: Vec<(TaskType, u8)> = FIGURES
        .into_iter()
        .filter(|(t, slot)| cfg.eval.types.contains(t) && !figs.join(figure_name(first.name(), *t, *slot)).is_file())
        .collect();
    if todo.is_empty() {
        eprintln!("==> figures: done before");
    } else {
        let t = stage("figures");
        let mut driver = seg_policy::PolicyDriver::load(&l.policy(first, sel))?;
        let lidar = seg_lidar::Lidar::new(seg_lidar::LidarConfig::default())?;
        for (task, slot) in todo {
            // Episode 0 of the cell: the same scenario as the evaluation's.
            let spec = seg_eval::rollout::episode_specs(&[task], &[slot], 1, EVAL_SEED)[0];
            let (_, rec) = seg_policy::eval::run_policy_episode(
                &seg_world::EnvConfig::default(),
                &lidar,
                &mut driver,
                spec,
                true,
            )?;
            for f in render_episodes(&figs, first.name(), std::slice::from_ref(&rec))? {
                let to = figs.join(figure_name(first.name(), task, slot));
                std::fs::rename(&f, &to).with_context(|| format!("renaming {} to {}", f.display(), to.display()))?;
            }
        }
        record("figures".into(), t.elapsed().as_secs_f64())?;
        done("figures", t);
    }

    // 7. report.
    let report = write_report(&l, cfg, &timings)?;
    eprintln!("report: {} (this run {:.1} s)", report.display(), started.elapsed().as_secs_f64());
    Ok(report)
}

/// `S15, S16`, or `S1..S10, S13..S32`: runs of consecutive slots shortened.
fn slot_list(slots: &[u8]) -> String {
    let mut sorted = slots.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut runs: Vec<(u8, u8)> = Vec::new();
    for s in sorted {
        match runs.last_mut() {
            Some((_, hi)) if *hi + 1 == s => *hi = s,
            _ => runs.push((s, s)),
        }
    }
    runs.iter()
        .map(|&(a, b)| match b - a {
            0 => format!("S{a}"),
            1 => format!("S{a}, S{b}"),
            _ => format!("S{a}..S{b}"),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The last `n` lines of `text`, in order.
fn last_lines(text: &str, n: usize) -> Vec<&str> {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].to_vec()
}

/// [`seg_policy::select::select`] with a progress line per candidate.
fn choose(ckpts: &[PathBuf], opts: &EvalOptions) -> anyhow::Result<seg_policy::select::Selection> {
    let sel = seg_policy::select::select(ckpts, opts, &|s| {
        let tsr: Vec<String> = s.tsr.iter().map(|x| format!("{:.1}", 100.0 * x)).collect();
        let name = s.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        eprintln!("    {name}: validation TSR {} %", tsr.join(" / "));
    })?;
    eprintln!("    chose {}", sel.chosen().path.display());
    Ok(sel)
}

/// One `seg-train fit` of the study's stage 2, run as a child process.
#[derive(Clone, Debug)]
struct FitJob {
    algo: Algo,
    data: PathBuf,
    out: PathBuf,
    sets: Vec<String>,
    max_steps: Option<u64>,
    pretrained: PathBuf,
}

impl FitJob {
    fn command(&self, exe: &Path) -> std::process::Command {
        let mut c = std::process::Command::new(exe);
        c.args(["fit", "--algo", self.algo.name(), "--no-progress"]);
        c.arg("--data").arg(&self.data).arg("--out").arg(&self.out).arg("--pretrained").arg(&self.pretrained);
        if let Some(n) = self.max_steps {
            c.args(["--steps", &n.to_string()]);
        }
        for set in &self.sets {
            c.arg("--set").arg(set);
        }
        c
    }

    /// The process's output: `train/<algo>.log`.
    fn log(&self) -> PathBuf {
        self.out.with_extension("log")
    }
}

/// Runs `jobs`, at most `parallel` at a time, and returns each one's wall time in the
/// order they end. After a failure no further job starts; the running ones are waited
/// for, and the error names every failed method with the end of its log.
fn run_fits(exe: &Path, jobs: Vec<FitJob>, parallel: usize) -> anyhow::Result<Vec<(Algo, f64)>> {
    let mut queue: std::collections::VecDeque<FitJob> = jobs.into();
    let mut running: Vec<(FitJob, std::process::Child, Instant)> = Vec::new();
    let (mut finished, mut failed) = (Vec::new(), Vec::new());
    loop {
        while running.len() < parallel.max(1) && failed.is_empty() {
            let Some(job) = queue.pop_front() else { break };
            let log_path = job.log();
            if let Some(dir) = log_path.parent() {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
            let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
            let child = job
                .command(exe)
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .with_context(|| format!("starting {} fit --algo {}", exe.display(), job.algo.name()))?;
            eprintln!("    {}: started (pid {}, log {})", job.algo.name(), child.id(), log_path.display());
            running.push((job, child, Instant::now()));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
        let mut i = 0;
        while i < running.len() {
            let Some(status) = running[i].1.try_wait().context("waiting for a training process")? else {
                i += 1;
                continue;
            };
            let (job, _, t) = running.swap_remove(i);
            let secs = t.elapsed().as_secs_f64();
            if status.success() {
                let steps =
                    FitSummary::read(&job.out).map(|s| format!("{} stage 2 steps, ", s.steps_rl)).unwrap_or_default();
                eprintln!("    {}: done ({steps}{secs:.1} s)", job.algo.name());
                finished.push((job.algo, secs));
            } else {
                let text = std::fs::read_to_string(job.log()).unwrap_or_default();
                failed.push(format!(
                    "{} ({status}); the end of {}:\n{}",
                    job.algo.name(),
                    job.log().display(),
                    last_lines(&text, 20).join("\n")
                ));
            }
        }
    }
    anyhow::ensure!(failed.is_empty(), "training failed: {}", failed.join("\n"));
    Ok(finished)
}

/// Seconds per stage 2 gradient step of each method on one libtorch thread, two fits
/// at once, with the presets' frozen encoder (its states cached), measured on this
/// project's 2-core machine (the paper study of 2026-12-22, docs/runs/
/// 2026-12-22-paper-study-2: CQL 41, SAC 92, SAC-N 22, BC 272, TD3-BC 138 steps/s):
/// only the order of the parallel fits depends on it.
fn seconds_per_step(algo: Algo) -> f64 {
    match algo {
        Algo::SacN => 1.0 / 22.0,
        Algo::Cql => 1.0 / 41.0,
        Algo::Sac => 1.0 / 92.0,
        Algo::Td3Bc => 1.0 / 138.0,
        Algo::Bc => 1.0 / 272.0,
    }
}

/// Orders `jobs` by their expected time, longest first (each at most `full_steps`
/// stage 2 steps, or its cap); ties keep the configured order. With a pool of processes
/// the longest jobs then start first and the pool's last process ends soonest.
fn longest_first(jobs: &mut [FitJob], full_steps: u64) {
    let cost = |j: &FitJob| seconds_per_step(j.algo) * j.max_steps.unwrap_or(full_steps).min(full_steps.max(1)) as f64;
    jobs.sort_by(|a, b| cost(b).total_cmp(&cost(a)));
}

/// The paper's two qualitative episodes: type ii on S15, type iii on S11.
pub const FIGURES: [(TaskType, u8); 2] = [(TaskType::Ii, 15), (TaskType::Iii, 11)];

/// The file name of a qualitative figure.
pub fn figure_name(method: &str, task: TaskType, slot: u8) -> String {
    format!("{method}_type-{task}_S{slot}.png")
}

/// The scenario seeds of a data set's episodes (its build summary's episode table).
fn dataset_seeds(path: &Path) -> anyhow::Result<Vec<u64>> {
    let (_, build, _) = seg_train::dataset::read_summaries(path)?;
    Ok(build.map(|b| b.episode_table.iter().map(|e| e.seed).collect()).unwrap_or_default())
}

/// The expert (no noise) on the evaluation episodes, as an [`EvalRun`].
pub fn expert_run(opts: &EvalOptions) -> anyhow::Result<EvalRun> {
    let specs = opts.specs();
    // The expert of the data set without its behaviour noise (the default is 0.2).
    let mut cfg = seg_eval::rollout::RolloutConfig::default();
    cfg.expert.epsilon = 0.0;
    let recs = seg_eval::rollout::run_many(&cfg, &specs, true, opts.jobs, &|_, _| {})?;
    let episodes = recs
        .iter()
        .map(|r| seg_policy::EvalEpisode {
            task_type: r.spec.task_type,
            slot: r.spec.slot,
            index: r.spec.index,
            seed: r.spec.seed,
            ticks: u32::try_from(r.ticks.len()).unwrap_or(u32::MAX),
            result: r.result.clone(),
            ev_actions: r.ticks.iter().map(|t| t.ev_out.executed.to_array()).collect(),
            shadow: Vec::new(),
            shadow_context: Vec::new(),
            shield_braked: 0,
            q_overrides: 0,
        })
        .collect();
    Ok(EvalRun { method: "expert".into(), episodes, records: Vec::new(), times: seg_policy::InferenceTimes::default() })
}

/// The paper's tables (TSR, TFR, CR, TR in %, APE m, AOE deg, APT s), by method name.
pub const PAPER_ID: [(&str, [[f64; 7]; 3]); 5] = [
    (
        "sac",
        [
            [2.08, 64.58, 33.33, 0.00, 1.777, 30.776, 21.666],
            [0.00, 64.58, 33.33, 2.08, 1.572, 27.905, 22.409],
            [0.00, 6.25, 93.75, 0.00, 0.902, 16.537, 28.978],
        ],
    ),
    (
        "sac-n",
        [
            [37.50, 43.75, 18.75, 0.00, 1.002, 11.156, 23.038],
            [45.83, 50.00, 4.17, 0.00, 0.919, 11.810, 23.244],
            [45.83, 8.33, 45.83, 0.00, 0.816, 8.109, 37.373],
        ],
    ),
    (
        "bc",
        [
            [60.42, 0.00, 20.83, 18.75, 0.597, 7.296, 38.463],
            [62.50, 4.17, 20.83, 12.50, 0.628, 6.970, 38.357],
            [66.67, 0.00, 22.92, 10.42, 0.653, 6.160, 51.794],
        ],
    ),
    (
        "td3-bc",
        [
            [75.00, 22.92, 2.08, 0.00, 0.624, 9.674, 27.423],
            [85.42, 14.58, 0.00, 0.00, 0.535, 8.153, 27.802],
            [72.92, 4.17, 22.92, 0.00, 0.396, 6.657, 41.450],
        ],
    ),
    (
        "cql",
        [
            [97.92, 2.08, 0.00, 0.00, 0.576, 8.675, 26.165],
            [91.67, 4.17, 4.17, 0.00, 0.475, 7.925, 26.181],
            [97.92, 2.08, 0.00, 0.00, 0.526, 10.511, 40.962],
        ],
    ),
];
/// The paper's out-of-distribution table ({S11, S12}).
pub const PAPER_OOD: [(&str, [[f64; 7]; 3]); 5] = [
    (
        "sac",
        [
            [2.08, 10.42, 87.50, 0.00, 2.159, 36.915, 15.322],
            [6.25, 10.42, 83.33, 0.00, 1.859, 34.184, 20.475],
            [2.08, 2.08, 95.83, 0.00, 1.830, 30.944, 17.067],
        ],
    ),
    (
        "sac-n",
        [
            [47.92, 6.25, 45.83, 0.00, 0.588, 6.244, 17.383],
            [58.33, 22.92, 18.75, 0.00, 0.616, 9.338, 18.278],
            [16.67, 2.08, 81.25, 0.00, 0.567, 5.855, 29.941],
        ],
    ),
    (
        "bc",
        [
            [2.08, 0.00, 97.92, 0.00, 0.528, 9.743, 29.733],
            [4.17, 0.00, 93.75, 2.08, 0.885, 7.555, 33.967],
            [6.25, 0.00, 93.75, 0.00, 0.784, 5.883, 33.422],
        ],
    ),
    (
        "td3-bc",
        [
            [18.75, 0.00, 81.25, 0.00, 0.434, 5.787, 22.141],
            [39.58, 2.08, 58.33, 0.00, 0.442, 4.523, 22.925],
            [20.83, 0.00, 79.17, 0.00, 0.336, 3.810, 33.033],
        ],
    ),
    (
        "cql",
        [
            [91.67, 0.00, 8.33, 0.00, 0.302, 6.483, 22.104],
            [91.67, 0.00, 4.17, 4.17, 0.269, 4.245, 24.223],
            [97.92, 0.00, 2.08, 0.00, 0.363, 7.158, 36.299],
        ],
    ),
];

fn paper_row(split: &str, method: &str, t: TaskType) -> Option<[f64; 7]> {
    let table = match split {
        "15,16" => &PAPER_ID,
        "11,12" => &PAPER_OOD,
        _ => return None,
    };
    let i = TaskType::ALL.iter().position(|x| *x == t)?;
    table.iter().find(|(m, _)| *m == method).map(|(_, rows)| rows[i])
}

/// The paper's order of the methods in its tables (ours last); other names after.
const PAPER_ORDER: [&str; 5] = ["sac", "sac-n", "bc", "td3-bc", "cql"];

/// A method's name as the report writes it.
fn method_label(method: &str) -> String {
    match method {
        "cql" => "Ours (CQL)".to_owned(),
        "expert" => "Expert (no noise)".to_owned(),
        m => m.to_uppercase(),
    }
}

/// One split's table in the paper's layout (methods in its order, a row per task type;
/// rates in %, 2 decimals), with the paper's number beside each of ours: `ours (paper)`.
/// Methods the paper has no row for (the expert) get ours only. Columns beyond the
/// paper's: the number of episodes, and the strict TSR.
pub fn comparison_markdown(split: &str, tables: &[Table]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| Method | Task type | Episodes | TSR (%) [95 % CI] | TFR (%) [95 % CI] | CR (%) [95 % CI] | TR (%) [95 % CI] | APE (m) | AOE (deg) | APT (s) | strict TSR (%) |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut rows: Vec<&seg_eval::report::TableRow> =
        tables.iter().filter(|t| t.split == split).flat_map(|t| &t.rows).collect();
    let rank = |m: &str| PAPER_ORDER.iter().position(|x| *x == m).unwrap_or(PAPER_ORDER.len());
    // A stable sort: rows of one method stay in task type order.
    rows.sort_by_key(|r| rank(&r.method));
    for r in rows {
        let m = &r.metrics;
        let p = paper_row(split, &r.method, r.task_type);
        let with_paper = |o: String, i: usize, digits: usize| match p {
            Some(p) => format!("{o} ({:.digits$})", p[i]),
            None => o,
        };
        let cell = |ours: Option<f64>, i: usize, digits: usize| {
            with_paper(ours.map_or_else(|| "-".to_owned(), |v| format!("{v:.digits$}")), i, digits)
        };
        // A rate with its 95 % Wilson interval, the paper's value after it.
        let rate = |v: f64, ci: [f64; 2], i: usize| with_paper(seg_eval::report::rate_ci(v, ci), i, 2);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} |",
            method_label(&r.method),
            r.task_type,
            m.episodes,
            rate(m.tsr, m.tsr_ci95, 0),
            rate(m.tfr, m.tfr_ci95, 1),
            rate(m.cr, m.cr_ci95, 2),
            rate(m.tr, m.tr_ci95, 3),
            cell(m.ape_m, 4, 3),
            cell(m.aoe_deg, 5, 3),
            cell(m.apt_s, 6, 3),
            100.0 * m.strict_tsr
        );
    }
    s
}

fn read_tables(dir: &Path) -> anyhow::Result<Vec<Table>> {
    let mut out = Vec::new();
    for stem in ["id", "ood"] {
        let p = dir.join(format!("eval-{stem}.json"));
        let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        out.push(serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?);
    }
    Ok(out)
}

/// Writes `OUT/report.md` from the stage outputs.
pub fn write_report(l: &Layout, cfg: &ReproduceConfig, timings: &[(String, f64)]) -> anyhow::Result<PathBuf> {
    let mut tables = Vec::new();
    for &algo in &cfg.train.algos {
        tables.extend(read_tables(&l.eval(algo.name()))?);
    }
    let expert = read_tables(&l.eval("expert"))?;
    let mut s = String::new();
    let _ = writeln!(s, "# SEG-Parking reproduction: {}\n", l.out.display());
    let _ = writeln!(
        s,
        "Settings (`reproduce.toml`): {} collection episodes per (type, slot) cell on {} (seed {}), \
         {} + {} epochs{}, methods {}, {} evaluation episodes per (type, slot) cell from the held-out base seed \
         {EVAL_SEED:#x} (checked disjoint from the data set's seeds).\n",
        cfg.collect.episodes_per_cell,
        slot_list(&cfg.collect.slots),
        cfg.collect.seed,
        cfg.train.epochs_bc,
        cfg.train.epochs_rl,
        match (cfg.train.max_steps, cfg.train.baseline_steps) {
            (0, 0) => String::new(),
            (m, 0) => format!(" (capped at {m} gradient steps per method)"),
            (0, b) => format!(
                " (the methods after {} capped at {b} stage 2 gradient steps, to save time)",
                cfg.train.algos[0].name()
            ),
            (m, b) =>
                format!(" (capped at {m} gradient steps per method, the methods after the first at {b} in stage 2)"),
        },
        cfg.train.algos.iter().map(|a| a.name()).collect::<Vec<_>>().join(", "),
        cfg.eval.episodes_per_cell
    );
    for (dir, e) in collections(&cfg.collect).iter().skip(1) {
        let _ = writeln!(
            s,
            "Further collection `{dir}` in the same data set: {} episodes per (type, slot) cell of types {} on {} \
             (seed {}).\n",
            e.episodes_per_cell,
            e.type_names().join(", "),
            slot_list(&e.slots),
            e.seed
        );
    }
    // The main job's aim (issue 14): the first method parks >= 90 % in every cell.
    let first = cfg.train.algos[0].name();
    let cells: Vec<(&str, TaskType, f64)> = tables
        .iter()
        .flat_map(|t| {
            t.rows.iter().filter(|r| r.method == first).map(move |r| (t.split.as_str(), r.task_type, r.metrics.tsr))
        })
        .collect();
    if let Some((split, task, tsr)) = cells.iter().min_by(|a, b| a.2.total_cmp(&b.2)) {
        let _ = writeln!(
            s,
            "{}: TSR of at least {:.0} % in every cell of both splits: **{}** (lowest: type {task} on {{{}}}, {:.2} %).\n",
            method_label(first),
            100.0 * AIM_TSR,
            if *tsr >= AIM_TSR { "yes" } else { "no" },
            split.split(',').map(|x| format!("S{x}")).collect::<Vec<_>>().join(", "),
            100.0 * tsr
        );
    }
    let sets: Vec<&String> = cfg.dataset.sets.iter().chain(&cfg.train.sets).collect();
    if !sets.is_empty() || !cfg.train.method_sets.is_empty() {
        let _ = writeln!(
            s,
            "Adaptations (`dataset.sets`, `train.sets`: where we differ from, or choose what is open in, the paper's text):\n"
        );
        let reason = |set: &str| why(set).map(|w| format!(": {w}")).unwrap_or_default();
        for set in sets {
            let _ = writeln!(s, "- `{set}`{}", reason(set));
        }
        for (method, sets) in &cfg.train.method_sets {
            for set in sets {
                let _ = writeln!(s, "- {} only: `{set}`{}", method_label(method), reason(set));
            }
        }
        let _ = writeln!(s);
    }
    let sel = &cfg.train.select;
    if sel.bc_from_epoch > 0 || sel.rl_from_epoch > 0 {
        let _ = writeln!(
            s,
            "Checkpoints chosen on validation episodes (`seg_policy::select`: {} per (type, slot) cell of {} from \
             base seed {}, disjoint from the data set's and the evaluation's; closed-loop episodes used for model \
             selection only, never as training data):\n",
            sel.episodes_per_cell,
            slot_list(&sel.slots),
            seg_policy::select::VALIDATION_SEED
        );
        let mut chosen = Vec::new();
        if sel.bc_from_epoch > 0 {
            chosen.push(("stage 1 (shared)".to_owned(), l.stage1().join("selected")));
        }
        if sel.rl_from_epoch > 0 {
            chosen.extend(cfg.train.algos.iter().map(|a| (method_label(a.name()), l.train(*a).join("selected"))));
        }
        for (what, dir) in chosen {
            let text = std::fs::read_to_string(dir.join("selection.json"))
                .with_context(|| format!("reading {}", dir.join("selection.json").display()))?;
            let v: seg_policy::select::Selection = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", dir.join("selection.json").display()))?;
            let c = v.chosen();
            let name = c.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let _ = writeln!(
                s,
                "- {what}: `{name}` of {} candidates, validation TSR {} % (mean {:.1})",
                v.candidates.len(),
                c.tsr.iter().map(|x| format!("{:.1}", 100.0 * x)).collect::<Vec<_>>().join(" / "),
                100.0 * c.mean_tsr
            );
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "Cells read `ours (paper)`; the paper's numbers are its Tables I and II (CARLA). Rates in %, each of ours with \
         its 95 % Wilson interval.\n"
    );
    for (split, title) in [
        ("15,16", "In-distribution, target slots {S15, S16}"),
        ("11,12", "Out-of-distribution, target slots {S11, S12}"),
    ] {
        let _ = writeln!(s, "## {title}\n");
        s.push_str(&comparison_markdown(split, &tables));
        s.push('\n');
    }
    let first = cfg.train.algos[0].name();
    if let Ok(b) = std::fs::read_to_string(l.eval(first).join("breakdown.md")) {
        let _ = writeln!(s, "## Where {} parks and fails\n", method_label(first));
        // The breakdown's own title gives way to this section's.
        let body: Vec<&str> = b.lines().skip_while(|l| l.starts_with("# ") || l.is_empty()).collect();
        s.push_str(&body.join("\n"));
        s.push_str("\n\n");
    }
    let _ = writeln!(s, "## The expert on the same episodes\n");
    let _ = writeln!(
        s,
        "The data set's expert (Hybrid A* + LQR) without its behaviour noise, on the evaluation episodes of both splits \
         (in-process rollout, `seg-sim rollout --epsilon 0`): what the learners could reach.\n"
    );
    for (split, title) in [("15,16", "{S15, S16}"), ("11,12", "{S11, S12}")] {
        let _ = writeln!(s, "Target slots {title}:\n");
        s.push_str(&comparison_markdown(split, &expert));
        s.push('\n');
    }
    let _ = writeln!(s, "## Training curves\n");
    let _ = writeln!(
        s,
        "### stage 1 (BC pretraining, shared by every method)\n\n![stage 1 curves](train/stage1/curves.png)\n"
    );
    for &algo in &cfg.train.algos {
        let _ = writeln!(s, "### {}\n\n![{} curves](train/{}/curves.png)\n", algo.name(), algo.name(), algo.name());
    }
    let _ = writeln!(
        s,
        "## Qualitative episodes\n\nThe {} policy on episode 0 of the cell (the same episode as in its table): top view, \
         trajectory coloured by speed, key frames every 5 s.\n",
        method_label(first)
    );
    let episodes: Vec<seg_policy::EvalEpisode> = std::fs::read_to_string(l.eval(first).join("episodes.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    for (t, slot) in FIGURES {
        let name = figure_name(first, t, slot);
        if l.p("figures").join(&name).is_file() {
            let outcome = episodes
                .iter()
                .find(|e| e.task_type == t && e.slot == slot && e.index == 0)
                .map_or("?", |e| e.result.outcome.as_str());
            let _ = writeln!(s, "Type {t} on S{slot} (outcome: {outcome}):\n\n![type {t} S{slot}](figures/{name})\n");
        } else {
            let _ = writeln!(s, "Type {t} on S{slot}: not drawn (task type {t} is not among the evaluated types).\n");
        }
    }
    let _ = writeln!(s, "## Inference and wall time\n");
    for &algo in &cfg.train.algos {
        let p = l.eval(algo.name()).join("inference.json");
        if let Ok(text) = std::fs::read_to_string(&p)
            && let Ok(t) = serde_json::from_str::<seg_policy::TimeSummary>(&text)
        {
            let _ = writeln!(s, "- {}: {t}", algo.name());
        }
    }
    let _ = writeln!(s);
    // The methods' stage 2 runs in parallel processes: their own times ("fit <algo>")
    // overlap, and the stage "train stage 2" holds the wall time of them all.
    let (fits, stages): (Vec<_>, Vec<_>) = timings.iter().partition(|(n, _)| n.starts_with("fit "));
    let list = |v: &[&(String, f64)]| v.iter().map(|(n, t)| format!("{n} {t:.1}")).collect::<Vec<_>>().join(", ");
    let _ = writeln!(
        s,
        "Stage wall times (seconds, from the run that did each stage): {}; sum {:.0} s.",
        list(&stages),
        stages.iter().map(|(_, t)| t).sum::<f64>()
    );
    if !fits.is_empty() {
        let _ = writeln!(
            s,
            "\nStage 2 of the methods ran {} at a time, each a `seg-train fit` process: {}.",
            cfg.train.parallel_processes(),
            list(&fits)
        );
    }
    let _ = writeln!(
        s,
        "\nEvery method's tables (Markdown, CSV, JSON) and episodes: `eval/<method>/`; training metrics and checkpoints: \
         `train/<method>/`; the data set: `dataset.safetensors`; the recording and the graph's logs: `collect/`."
    );
    let path = l.report();
    std::fs::write(&path, s).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extra_collections_are_their_own_recordings_and_refused_when_unsafe() {
        let quick = ReproduceConfig::quick();
        // The presets have none, and write no key for them (a resumed run compares the
        // stored settings as text).
        assert!(quick.collect.extra.is_empty() && ReproduceConfig::paper().collect.extra.is_empty());
        assert!(!toml::to_string(&quick).unwrap().contains("extra"));
        assert_eq!(collections(&quick.collect).len(), 1);
        let text = "[[collect.extra]]\ntypes = [\"iii\"]\nslots = [15, 16]\nepisodes_per_cell = 20\nseed = 8\n";
        let c = ReproduceConfig::with_overrides(&quick, "x.toml", text).unwrap();
        let all = collections(&c.collect);
        assert_eq!(all.len(), 2);
        assert_eq!(all[0].0, "collect");
        assert_eq!((all[0].1.types.len(), all[0].1.seed, all[0].1.slots.len()), (3, 7, 30));
        assert_eq!(all[1].0, "collect-extra1");
        assert_eq!(
            all[1].1,
            ExtraCollect {
                types: vec![TaskType::Iii],
                slots: vec![15, 16],
                episodes_per_cell: 20,
                seed: 8,
                policy: None,
                sets: Vec::new(),
                keep: None,
            }
        );
        let kept = format!("{text}keep = {{ min_s = 3.0, far_m = 8.0 }}\n");
        let c = ReproduceConfig::with_overrides(&quick, "x.toml", &kept).unwrap();
        let k = seg_train::dataset::KeepHolds { min_s: 3.0, far_m: 8.0, still_mps: 0.25 };
        assert_eq!(collections(&c.collect)[1].1.keep, Some(k));
        assert_eq!(collections(&c.collect)[0].1.keep, None, "the main collection keeps every episode");
        let noisy = format!("{text}sets = [\"ego_expert.hold_rate=0.03\", \"ego_expert.hold_ticks=8\"]\n");
        let c = ReproduceConfig::with_overrides(&quick, "x.toml", &noisy).unwrap();
        assert_eq!(collections(&c.collect)[1].1.sets, ["ego_expert.hold_rate=0.03", "ego_expert.hold_ticks=8"]);
        assert!(collections(&c.collect)[0].1.sets.is_empty(), "the main collection keeps the preset's noise");
        assert!(toml::to_string(&c).unwrap().contains("[[collect.extra]]"));
        let dagger = format!("{text}policy = \"models/best\"\n");
        let c = ReproduceConfig::with_overrides(&quick, "x.toml", &dagger).unwrap();
        assert_eq!(collections(&c.collect)[1].1.policy.as_deref(), Some(Path::new("models/best")));
        let dir = std::env::temp_dir().join(format!("seg-study-extra-{}", std::process::id()));
        for (bad, says) in [
            (text.replace("[15, 16]", "[15, 11]"), "collect.extra[0].slots"),
            (text.replace("seed = 8", "seed = 7"), "the main collection's"),
            (text.replace("[\"iii\"]", "[]"), "must not be empty"),
            (format!("{text}policy = \"no/such/run\"\n"), "collect.extra[0].policy"),
            (format!("{text}sets = [\"ego_expert.hold_rate\"]\n"), "collect.extra[0].sets"),
            (format!("{text}keep = {{ min_s = -3.0, far_m = 8.0 }}\n"), "collect.extra[0].keep.min_s"),
        ] {
            let c = ReproduceConfig::with_overrides(&quick, "x.toml", &bad).unwrap();
            let e = run_with(&c, &dir).unwrap_err();
            assert!(format!("{e:#}").contains(says), "{e:#}");
        }
        assert!(!dir.exists(), "refused before anything was written");
    }

    #[test]
    fn the_main_collections_sets_reach_its_graph_alone_and_bad_ones_are_refused() {
        let quick = ReproduceConfig::quick();
        assert!(!toml::to_string(&quick).unwrap().contains("sets = []"), "the presets write no key for them");
        let text = "[collect]\nsets = [\"ego_expert.config={ tracker = { profile = { decel_mps2 = 0.8 } } }\"]\n\
                    [[collect.extra]]\ntypes = [\"iii\"]\nslots = [16]\nepisodes_per_cell = 2\nseed = 8\n";
        let c = ReproduceConfig::with_overrides(&quick, "x.toml", text).unwrap();
        let all = collections(&c.collect);
        assert_eq!(all[0].1.sets, ["ego_expert.config={ tracker = { profile = { decel_mps2 = 0.8 } } }"]);
        assert!(all[1].1.sets.is_empty(), "an extra collection has its own sets");
        assert_eq!(all[0].1.seed, 7, "the rest of the preset's collection stays");
        let dir = std::env::temp_dir().join(format!("seg-study-sets-{}", std::process::id()));
        let bad =
            ReproduceConfig::with_overrides(&quick, "x.toml", "[collect]\nsets = [\"ego_expert.epsilon\"]\n").unwrap();
        let e = run_with(&bad, &dir).unwrap_err();
        assert!(format!("{e:#}").contains("collect.sets"), "{e:#}");
        assert!(!dir.exists(), "refused before anything was written");
    }

    #[test]
    fn every_committed_config_reads_over_the_quick_preset() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let name = path.display().to_string();
                let c = ReproduceConfig::with_overrides(&ReproduceConfig::quick(), &name, &text)
                    .unwrap_or_else(|e| panic!("{e:#}"));
                assert!(!c.train.algos.is_empty(), "{name}");
                n += 1;
            }
        }
        assert!(n >= 20, "{n} configs in {}", dir.display());
    }

    #[test]
    fn config_file_overrides_the_preset_key_by_key() {
        let c = ReproduceConfig::with_overrides(&ReproduceConfig::quick(), "x.toml", "[eval]\nepisodes_per_cell = 7\n")
            .unwrap();
        assert_eq!(c.eval.episodes_per_cell, 7);
        assert_eq!(c.collect, ReproduceConfig::quick().collect);
        let e =
            ReproduceConfig::with_overrides(&ReproduceConfig::quick(), "x.toml", "[eval]\nepisodes = 7\n").unwrap_err();
        assert!(format!("{e:#}").contains("x.toml"), "{e:#}");
        assert_eq!(ReproduceConfig::paper().collect.episodes_per_cell, 50);
        assert_eq!(ReproduceConfig::paper().eval.episodes_per_cell, 120);
        assert_eq!(ReproduceConfig::paper().collect.slots, vec![15, 16]);
        // A configuration of before the slots and the data set settings still reads.
        let old = "[collect]\nepisodes_per_cell = 3\nseed = 2\n";
        let c = ReproduceConfig::with_overrides(&ReproduceConfig::quick(), "old.toml", old).unwrap();
        assert_eq!((c.collect.episodes_per_cell, c.collect.slots.len()), (3, 30));
        // Narrowing the methods drops the preset's settings of the others, not a file's own.
        let quick = ReproduceConfig::quick();
        assert!(quick.train.method_sets.contains_key("bc") && quick.train.method_sets.contains_key("td3-bc"));
        let c =
            ReproduceConfig::with_overrides(&quick, "cql.toml", "[train]\nalgos = [\"cql\", \"td3-bc\"]\n").unwrap();
        assert_eq!(c.train.method_sets.keys().collect::<Vec<_>>(), ["td3-bc"]);
        let own = "[train]\nalgos = [\"cql\"]\n[train.method_sets]\nsac = [\"sac.init_alpha=0.5\"]\n";
        let c = ReproduceConfig::with_overrides(&quick, "own.toml", own).unwrap();
        assert_eq!(c.train.method_sets.keys().collect::<Vec<_>>(), ["sac"], "refused later by run_with");
        // Every preset's adaptation is explained in the report.
        for p in [ReproduceConfig::paper(), ReproduceConfig::quick()] {
            assert!(p.dataset.sets.iter().chain(&p.train.sets).all(|s| why(s).is_some()));
            assert!(p.train.method_sets.values().flatten().all(|s| why(s).is_some()));
            let names: Vec<&str> = p.train.algos.iter().map(|a| a.name()).collect();
            assert!(p.train.method_sets.keys().all(|m| names.contains(&m.as_str())), "{:?}", p.train.method_sets);
            assert!(!p.collect.slots.contains(&11) && !p.collect.slots.contains(&12));
        }
    }

    #[test]
    fn slot_lists_shorten_runs() {
        assert_eq!(slot_list(&[16, 15]), "S15, S16");
        assert_eq!(slot_list(&wide_slots()), "S1..S10, S13..S32");
        assert_eq!(slot_list(&[3, 7, 8, 9]), "S3, S7..S9");
    }

    #[test]
    fn collecting_on_the_held_out_slots_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let mut cfg = ReproduceConfig::quick();
        cfg.collect.slots = vec![10, 11];
        let e = run_with(&cfg, &tmp.path().join("s")).unwrap_err();
        assert!(format!("{e:#}").contains("never 11 or 12"), "{e:#}");
    }

    #[test]
    fn comparison_tables_put_the_papers_numbers_beside_ours_in_its_order() {
        use seg_eval::report::TableRow;
        let row = |method: &str, t: TaskType, parked: u32| {
            let n = 8;
            let crashed = n - parked;
            TableRow {
                method: method.into(),
                task_type: t,
                metrics: seg_world::MetricsRow {
                    episodes: n as usize,
                    tsr: f64::from(parked) / f64::from(n),
                    tfr: 0.0,
                    cr: f64::from(crashed) / f64::from(n),
                    tr: 0.0,
                    ape_m: (parked > 0).then_some(0.25),
                    aoe_deg: (parked > 0).then_some(1.5),
                    apt_s: (parked > 0).then_some(24.0),
                    strict_tsr: f64::from(parked) / f64::from(n),
                    tsr_ci95: seg_world::wilson95(parked as usize, n as usize),
                    tfr_ci95: seg_world::wilson95(0, n as usize),
                    cr_ci95: seg_world::wilson95(crashed as usize, n as usize),
                    tr_ci95: seg_world::wilson95(0, n as usize),
                },
            }
        };
        // Methods out of the paper's order, and the expert, which the paper has no row for.
        let id = Table {
            split: "15,16".into(),
            rows: vec![row("cql", TaskType::I, 8), row("cql", TaskType::Iii, 6), row("bc", TaskType::Ii, 0)],
        };
        let ood = Table { split: "11,12".into(), rows: vec![row("sac-n", TaskType::Ii, 4)] };
        let expert = Table { split: "15,16".into(), rows: vec![row("expert", TaskType::I, 8)] };
        let tables = [id, ood, expert];
        let text = format!("{}\n{}", comparison_markdown("15,16", &tables), comparison_markdown("11,12", &tables));
        seg_common::snapshot::assert_snapshot(env!("CARGO_MANIFEST_DIR"), "comparison.md", &text);
    }

    #[test]
    fn paper_numbers_are_looked_up_by_split_method_and_type() {
        assert_eq!(paper_row("15,16", "cql", TaskType::Ii).unwrap()[0], 91.67);
        assert_eq!(paper_row("11,12", "cql", TaskType::I).unwrap()[2], 8.33);
        assert_eq!(paper_row("11,12", "td3-bc", TaskType::Iii).unwrap()[6], 33.033);
        assert!(paper_row("1,2", "cql", TaskType::I).is_none());
    }

    /// The rows of the Markdown table under the `## {title}` heading of `text`.
    fn section_rows<'a>(text: &'a str, title: &str) -> Vec<&'a str> {
        let start = text.find(&format!("## {title}\n")).unwrap_or_else(|| panic!("no section {title}:\n{text}"));
        let body = &text[start..];
        let body = &body[3..];
        let end = body.find("\n## ").unwrap_or(body.len());
        body[..end].lines().filter(|l| l.starts_with("| ") && !l.starts_with("| Method")).collect()
    }

    fn modified(p: &Path) -> std::time::SystemTime {
        std::fs::metadata(p).unwrap().modified().unwrap()
    }

    #[test]
    fn parallel_fits_start_longest_first() {
        let job = |algo, max_steps| FitJob {
            algo,
            data: PathBuf::new(),
            out: PathBuf::new(),
            sets: Vec::new(),
            max_steps,
            pretrained: PathBuf::new(),
        };
        // The main job: CQL's 7,490 steps, the baselines capped at 2,000.
        let mut jobs: Vec<FitJob> = [Algo::Cql, Algo::Sac, Algo::SacN, Algo::Bc, Algo::Td3Bc]
            .into_iter()
            .map(|a| job(a, (a != Algo::Cql).then_some(2000)))
            .collect();
        longest_first(&mut jobs, 7490);
        let order: Vec<Algo> = jobs.iter().map(|j| j.algo).collect();
        assert_eq!(order, [Algo::Cql, Algo::SacN, Algo::Sac, Algo::Td3Bc, Algo::Bc]);
        // The paper preset: the same steps for every method.
        let mut jobs: Vec<FitJob> =
            [Algo::Cql, Algo::Sac, Algo::SacN, Algo::Bc, Algo::Td3Bc].into_iter().map(|a| job(a, None)).collect();
        longest_first(&mut jobs, 31_280);
        let order: Vec<Algo> = jobs.iter().map(|j| j.algo).collect();
        assert_eq!(order, [Algo::SacN, Algo::Cql, Algo::Sac, Algo::Td3Bc, Algo::Bc]);
    }

    /// The tiny studies' collection: one episode per cell of the paper's slots.
    fn one_episode_per_cell() -> CollectSettings {
        CollectSettings { episodes_per_cell: 1, seed: 1, slots: paper_slots(), sets: Vec::new(), extra: Vec::new() }
    }

    /// With selection on: stage 1 trains once with a snapshot per epoch, the chosen one
    /// starts every method, each method is evaluated with its chosen stage 2 snapshot, and
    /// the report names the choices.
    #[test]
    fn tiny_study_with_selection_evaluates_the_chosen_snapshots() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("study");
        std::fs::create_dir_all(&out).unwrap();
        let (meta, arrays) = seg_train::synthetic::generate(&seg_train::synthetic::SynthConfig::default());
        seg_train::data::write(&out.join("dataset.safetensors"), &meta, &arrays).unwrap();
        let small = ["net.d_model=16", "net.scan_hidden=16", "net.heads=2", "net.actor_hidden=[32, 32]"];
        let cfg = ReproduceConfig {
            collect: one_episode_per_cell(),
            dataset: DatasetSettings::default(),
            train: TrainSettings {
                algos: vec![Algo::Cql, Algo::Bc],
                epochs_bc: 2,
                epochs_rl: 3,
                max_steps: 0,
                baseline_steps: 0,
                threads: 1,
                parallel: 2,
                sets: small
                    .iter()
                    .chain(&["net.critic_hidden=[32, 32]", "batch_size=64"])
                    .map(|s| (*s).to_owned())
                    .collect(),
                method_sets: BTreeMap::new(),
                select: SelectSettings { bc_from_epoch: 1, rl_from_epoch: 2, episodes_per_cell: 1, slots: id_slots() },
            },
            eval: EvalSettings { episodes_per_cell: 1, types: vec![TaskType::I], jobs: 2 },
        };
        let report = std::fs::read_to_string(run_with(&cfg, &out).unwrap()).unwrap();
        let l = Layout { out: out.clone() };
        let read = |dir: &Path| -> seg_policy::select::Selection {
            serde_json::from_str(&std::fs::read_to_string(dir.join("selection.json")).unwrap()).unwrap()
        };
        let s1 = read(&l.stage1().join("selected"));
        let names = |s: &seg_policy::select::Selection| -> Vec<String> {
            s.candidates.iter().map(|c| c.path.file_name().unwrap().to_string_lossy().into_owned()).collect()
        };
        assert_eq!(names(&s1), ["pretrain-epoch-001.safetensors", "pretrain-epoch-002.safetensors"]);
        let bytes = |p: &Path| std::fs::read(p).unwrap();
        assert_eq!(bytes(&l.stage1().join("selected/checkpoint.safetensors")), bytes(&s1.chosen().path));
        for algo in [Algo::Cql, Algo::Bc] {
            let s = read(&l.train(algo).join("selected"));
            assert_eq!(names(&s), ["epoch-002.safetensors", "epoch-003.safetensors"], "{algo:?}");
            assert_eq!(l.policy(algo, &cfg.train.select), l.train(algo).join("selected"));
            assert_eq!(
                bytes(&l.policy(algo, &cfg.train.select).join("checkpoint.safetensors")),
                bytes(&s.chosen().path)
            );
            // Stage 2 started from the chosen stage 1 (no stage 1 of its own).
            assert!(!l.train(algo).join("pretrain.safetensors").exists(), "{algo:?} trained its own stage 1");
            assert_eq!(
                FitSummary::read(&l.train(algo)).unwrap().steps_rl,
                3 * 5,
                "{algo:?}: 3 epochs of 320 / 64 steps"
            );
        }
        assert!(report.contains("Checkpoints chosen on validation episodes"), "{report}");
        assert!(report.contains("- stage 1 (shared): `pretrain-epoch-00"), "{report}");
        assert!(report.contains("- Ours (CQL): `epoch-00"), "{report}");
    }

    /// A tiny study on a synthetic data set (collection skipped: the data set is there):
    /// two methods trained a few steps with tiny networks, the expert and both methods
    /// evaluated on one episode per (type, slot) cell; the report holds both tables in
    /// the paper's layout with its numbers beside ours (ours as the evaluation wrote
    /// them), the expert's table, the curves and both qualitative figures; a second run
    /// redoes nothing; a removed stage is redone with the same result.
    #[test]
    fn tiny_study_writes_the_report_with_both_tables() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("study");
        std::fs::create_dir_all(&out).unwrap();
        let (meta, arrays) = seg_train::synthetic::generate(&seg_train::synthetic::SynthConfig::default());
        seg_train::data::write(&out.join("dataset.safetensors"), &meta, &arrays).unwrap();
        let cfg = ReproduceConfig {
            collect: one_episode_per_cell(),
            dataset: DatasetSettings::default(),
            train: TrainSettings {
                algos: vec![Algo::Cql, Algo::Bc],
                epochs_bc: 1,
                epochs_rl: 1,
                max_steps: 4,
                baseline_steps: 3,
                threads: 1,
                parallel: 2,
                sets: [
                    "net.d_model=16",
                    "net.scan_hidden=16",
                    "net.heads=2",
                    "net.actor_hidden=[32, 32]",
                    "net.critic_hidden=[32, 32]",
                    "batch_size=32",
                    "bc.target=proposal",
                ]
                .iter()
                .map(|s| (*s).to_owned())
                .collect(),
                method_sets: BTreeMap::from([("bc".to_owned(), vec!["bc.target=executed".to_owned()])]),
                select: SelectSettings::default(),
            },
            eval: EvalSettings { episodes_per_cell: 1, types: TaskType::ALL.to_vec(), jobs: 2 },
        };
        // A method that is not in the study is refused before anything runs.
        let mut bad = cfg.clone();
        bad.train.method_sets.insert("sac".into(), vec!["sac.init_alpha=0.5".into()]);
        let e = run_with(&bad, &out).unwrap_err();
        assert!(format!("{e:#}").contains("train.method_sets: `sac` is not one of the study's methods"), "{e:#}");
        assert!(!out.join("reproduce.toml").exists());
        let report = run_with(&cfg, &out).unwrap();
        assert_eq!(report, out.join("report.md"));
        let text = std::fs::read_to_string(&report).unwrap();
        // The method's own settings reach its stage 2 only, and the report names them.
        let target = |algo: Algo| {
            let c: TrainConfig = toml::from_str(
                &std::fs::read_to_string(Layout { out: out.clone() }.train(algo).join("config.toml")).unwrap(),
            )
            .unwrap();
            c.bc.target
        };
        assert_eq!(target(Algo::Bc), seg_train::config::BcTarget::Executed);
        assert_eq!(target(Algo::Cql), seg_train::config::BcTarget::Proposal);
        assert!(text.contains("- BC only: `bc.target=executed`"), "{text}");
        for (title, stem, paper) in [
            ("In-distribution, target slots {S15, S16}", "id", &PAPER_ID),
            ("Out-of-distribution, target slots {S11, S12}", "ood", &PAPER_OOD),
        ] {
            let rows = section_rows(&text, title);
            // The paper's order (BC before ours), a row per task type, 2 slots x 1 episode.
            let want: Vec<String> = ["BC", "Ours (CQL)"]
                .iter()
                .flat_map(|m| TaskType::ALL.iter().map(move |t| format!("| {m} | {t} | 2 | ")))
                .collect();
            assert_eq!(rows.len(), want.len(), "{title}:\n{text}");
            for (row, w) in rows.iter().zip(&want) {
                assert!(row.starts_with(w.as_str()), "{row} should start with {w}");
            }
            // Our TSR as the evaluation wrote it, the paper's beside it.
            for (k, (method, label)) in [("bc", "BC"), ("cql", "Ours (CQL)")].iter().enumerate() {
                let ours: Table = serde_json::from_str(
                    &std::fs::read_to_string(out.join(format!("eval/{method}/eval-{stem}.json"))).unwrap(),
                )
                .unwrap();
                let p = paper.iter().find(|(m, _)| m == method).unwrap().1;
                for (i, r) in ours.rows.iter().enumerate() {
                    let ci = r.metrics.tsr_ci95;
                    let cell = format!(
                        "| {label} | {} | 2 | {:.2} [{:.1}, {:.1}] ({:.2}) | ",
                        r.task_type,
                        100.0 * r.metrics.tsr,
                        100.0 * ci[0],
                        100.0 * ci[1],
                        p[i][0]
                    );
                    assert!(rows[3 * k + i].starts_with(&cell), "{} should start with {cell}", rows[3 * k + i]);
                }
            }
        }
        // The aim line names the first method's lowest cell, from the evaluation's tables.
        let mut lowest: Option<(f64, TaskType, String)> = None;
        for stem in ["id", "ood"] {
            let t: Table =
                serde_json::from_str(&std::fs::read_to_string(out.join(format!("eval/cql/eval-{stem}.json"))).unwrap())
                    .unwrap();
            for r in &t.rows {
                if lowest.as_ref().is_none_or(|(v, _, _)| r.metrics.tsr < *v) {
                    lowest = Some((r.metrics.tsr, r.task_type, t.split.clone()));
                }
            }
        }
        let (tsr, task, split) = lowest.unwrap();
        let slots: Vec<String> = split.split(',').map(|x| format!("S{x}")).collect();
        let line = format!(
            "Ours (CQL): TSR of at least 90 % in every cell of both splits: **{}** (lowest: type {task} on {{{}}}, {:.2} %).",
            if tsr >= AIM_TSR { "yes" } else { "no" },
            slots.join(", "),
            100.0 * tsr
        );
        assert!(text.contains(&line), "{line}\n{text}");
        let expert = section_rows(&text, "The expert on the same episodes");
        assert_eq!(expert.len(), 6, "{text}");
        // No paper numbers beside the expert's (the paper has no expert row).
        assert!(expert.iter().all(|r| r.starts_with("| Expert (no noise) |") && r.matches('(').count() == 1), "{text}");
        // The cap of 4 steps holds for stage 1 and for each method's stage 2 (both start
        // from stage 1's checkpoint); the method after the first at most baseline_steps.
        let steps = |m: &str| FitSummary::read(&out.join("train").join(m)).unwrap().steps_rl;
        assert_eq!((steps("cql"), steps("bc")), (4, 3));
        let stage1: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("train/stage1/summary.json")).unwrap()).unwrap();
        assert_eq!(stage1["steps_bc"], 4);
        for m in ["cql", "bc"] {
            let log = std::fs::read_to_string(out.join(format!("train/{m}.log"))).unwrap();
            assert!(log.contains("stage 1 skipped"), "{m} starts from train/stage1: {log}");
        }
        for m in ["cql", "bc"] {
            assert!(
                text.contains(&format!("train/{m}/curves.png")) && out.join(format!("train/{m}/curves.png")).is_file()
            );
        }
        for (t, slot) in FIGURES {
            let name = figure_name("cql", t, slot);
            assert!(text.contains(&format!("(figures/{name})")), "{text}");
            let png = std::fs::read(out.join("figures").join(&name)).unwrap();
            assert!(png.starts_with(b"\x89PNG"), "{name}");
        }
        // Resumable: a second run redoes nothing and writes the same report.
        let kept = [
            out.join("train/cql/checkpoint.safetensors"),
            out.join("eval/bc/episodes.json"),
            out.join("figures").join(figure_name("cql", TaskType::Ii, 15)),
        ];
        let before: Vec<_> = kept.iter().map(|p| modified(p)).collect();
        let again = run_with(&cfg, &out).unwrap();
        assert_eq!(std::fs::read_to_string(&again).unwrap(), text);
        assert_eq!(kept.iter().map(|p| modified(p)).collect::<Vec<_>>(), before);
        // A removed stage is redone, with the same tables (the evaluation is deterministic).
        std::fs::remove_dir_all(out.join("eval/bc")).unwrap();
        let third = std::fs::read_to_string(run_with(&cfg, &out).unwrap()).unwrap();
        let tables = |t: &str| t.split("## Inference and wall time").next().unwrap().to_owned();
        assert_eq!(tables(&third), tables(&text));
        assert_eq!(modified(&kept[0]), before[0]);
        // Other settings in the same folder are refused.
        let mut other = cfg.clone();
        other.eval.episodes_per_cell = 3;
        let e = run_with(&other, &out).unwrap_err().to_string();
        assert!(e.contains("other settings"), "{e}");
    }
}
