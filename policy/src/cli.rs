//! The `eval` and `init` commands, as a library so that `seg-train eval` forwards to
//! the same code.

use crate::eval::{
    DEFAULT_EPISODES_PER_CELL, EVAL_SEED, EvalOptions, EvalRun, GraphOptions, Split, evaluate, evaluate_graph,
    render_episodes,
};
use anyhow::Context;
use seg_eval::report::Table;
use seg_world::TaskType;
use std::path::{Path, PathBuf};

/// `eval`: closed-loop evaluation of a checkpoint, the paper's tables.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// The checkpoint: a `.safetensors` file or a training run folder (its
    /// `checkpoint.safetensors`).
    #[arg(long)]
    pub ckpt: PathBuf,
    /// Target slots: id = {15, 16}, ood = {11, 12}, all = both (one table each).
    #[arg(long, value_enum, default_value = "all")]
    pub split: Split,
    /// Episodes per (task type, slot) cell: 120 (240 per task type and split, enough for
    /// a 99 % claim); the paper's count is 24.
    #[arg(long, default_value_t = DEFAULT_EPISODES_PER_CELL)]
    pub episodes_per_cell: u32,
    /// How the policy's continuous actions become grid actions: `nearest` (the paper's
    /// `Pi`) or `error-diffusion`; default: the checkpoint's (`executor` of its training
    /// config).
    #[arg(long, value_parser = parse_executor)]
    pub executor: Option<seg_world::Executor>,
    /// Run a shadow expert beside the policy (fed the policy's states, never driving) and
    /// keep both actions per tick in `episodes.json` (`shadow`), a diagnostic of where
    /// the policy's error grows; `--out` then also writes `shadow.md`.
    #[arg(long)]
    pub shadow: bool,
    /// Put the lidar shield between the policy and the car: an action whose stopping path
    /// (one tick of it, then full braking) brings the footprint within `--shield-margin-m`
    /// of a scan point is executed as full braking. Not the paper's method: the tables
    /// then measure the policy with the shield.
    #[arg(long)]
    pub shield: bool,
    /// The shield's clearance around the footprint, metres.
    #[arg(long, default_value_t = 0.1, requires = "shield")]
    pub shield_margin_m: f64,
    /// Let the checkpoint's trained critics choose among the grid actions next to the
    /// policy's (within `--q-radius` atoms of acceleration and steering, same gear): the
    /// best valued is executed when it beats the policy's by more than `--q-margin`.
    /// Needs a single policy with critics (CQL, TD3-BC, SAC); not the paper's method.
    #[arg(long)]
    pub q_select: bool,
    /// Atoms either side for --q-select.
    #[arg(long, default_value_t = 1, requires = "q_select")]
    pub q_radius: u16,
    /// The value margin for --q-select, in the critics' units.
    #[arg(long, default_value_t = 0.0, requires = "q_select")]
    pub q_margin: f64,
    /// Task types, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "i,ii,iii")]
    pub types: Vec<TaskType>,
    /// Base seed of the held-out evaluation episodes.
    #[arg(long, default_value_t = EVAL_SEED)]
    pub seed: u64,
    /// Run the episodes through the node graph (launch/eval.toml) instead of in-process.
    #[arg(long)]
    pub graph: bool,
    /// The graph's run directory (default: a temporary folder).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// The graph file for --graph.
    #[arg(long)]
    pub graph_file: Option<PathBuf>,
    /// Print one JSON object per table (the shape of `seg-sim rollout --json`) instead
    /// of Markdown.
    #[arg(long)]
    pub json: bool,
    /// Write a top-view PNG per episode here (in-process only).
    #[arg(long)]
    pub render_dir: Option<PathBuf>,
    /// Write the tables (Markdown, CSV, JSON), every episode and the inference times here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Name of the method in the tables (default: the checkpoint's algorithm).
    #[arg(long)]
    pub method: Option<String>,
    /// Worker threads of the in-process evaluation (results do not depend on it).
    #[arg(long, default_value_t = std::thread::available_parallelism().map_or(1, std::num::NonZero::get))]
    pub jobs: usize,
    /// No per-episode progress lines.
    #[arg(long)]
    pub quiet: bool,
}

impl EvalArgs {
    /// The evaluation options of these args.
    pub fn options(&self) -> EvalOptions {
        EvalOptions {
            types: self.types.clone(),
            split: self.split,
            slots: None,
            episodes_per_cell: self.episodes_per_cell,
            seed: self.seed,
            jobs: self.jobs,
            record: self.render_dir.is_some(),
            method: self.method.clone(),
            executor: self.executor,
            shadow: self.shadow,
            shield: self
                .shield
                .then(|| crate::ShieldConfig { margin_m: self.shield_margin_m, ..crate::ShieldConfig::default() }),
            q_select: self
                .q_select
                .then_some(crate::driver::QSelectConfig { radius: self.q_radius, margin: self.q_margin }),
        }
    }
}

/// `nearest` or `error-diffusion`.
fn parse_executor(s: &str) -> Result<seg_world::Executor, String> {
    match s {
        "nearest" => Ok(seg_world::Executor::Nearest),
        "error-diffusion" => Ok(seg_world::Executor::ErrorDiffusion),
        other => Err(format!("unknown executor {other:?}: nearest or error-diffusion")),
    }
}

/// Runs an evaluation as `args` say; prints the tables; returns the run and its tables.
pub fn run_eval(args: &EvalArgs) -> anyhow::Result<(EvalRun, Vec<Table>)> {
    anyhow::ensure!(!args.types.is_empty(), "--types is empty");
    anyhow::ensure!(args.episodes_per_cell > 0, "--episodes-per-cell must be > 0");
    let opts = args.options();
    let total = opts.specs().len();
    let started = std::time::Instant::now();
    let run = if args.graph {
        anyhow::ensure!(args.render_dir.is_none(), "--render-dir needs the in-process evaluation (drop --graph)");
        let run_dir = args
            .run_dir
            .clone()
            .unwrap_or_else(|| std::env::temp_dir().join(format!("seg-policy-eval-{}", std::process::id())));
        let mut g = GraphOptions::beside_current_exe(run_dir)?;
        if let Some(f) = &args.graph_file {
            g.graph_file.clone_from(f);
        }
        evaluate_graph(&args.ckpt, &opts, &g)?
    } else {
        let quiet = args.quiet;
        let progress = move |n: usize, e: &crate::eval::EvalEpisode| {
            if !quiet {
                eprintln!(
                    "[{n:>4}/{total}] type {:<3} S{:<2} seed {:>20}  {:<14} {:>5.1} s",
                    e.task_type,
                    e.slot,
                    e.seed,
                    e.result.outcome.as_str(),
                    e.result.duration_s
                );
            }
        };
        evaluate(&args.ckpt, &opts, &progress)?
    };
    eprintln!(
        "{total} episodes in {:.1} s ({})",
        started.elapsed().as_secs_f64(),
        if args.graph { "graph" } else { "in-process" }
    );
    if opts.shield.is_some() {
        let braked: u64 = run.episodes.iter().map(|e| u64::from(e.shield_braked)).sum();
        let ticks: u64 = run.episodes.iter().map(|e| u64::from(e.ticks)).sum();
        let episodes = run.episodes.iter().filter(|e| e.shield_braked > 0).count();
        eprintln!(
            "shield: braked on {braked} of {ticks} ticks, in {episodes} of {} episodes (episodes.json: shield_braked)",
            run.episodes.len()
        );
    }
    if opts.q_select.is_some() {
        let over: u64 = run.episodes.iter().map(|e| u64::from(e.q_overrides)).sum();
        let ticks: u64 = run.episodes.iter().map(|e| u64::from(e.ticks)).sum();
        eprintln!("q-select: the critics' choice on {over} of {ticks} ticks (episodes.json: q_overrides)");
    }
    if run.times.count() > 0 {
        eprintln!("{}", run.times.summary());
    }
    if let Some(dir) = &args.render_dir {
        let files = render_episodes(dir, &run.method, &run.records)?;
        eprintln!("{} pictures in {}", files.len(), dir.display());
    }
    let tables = run.tables(&args.types, args.split);
    if let Some(dir) = &args.out {
        write_outputs(dir, &run, &tables)?;
        eprintln!("tables in {}", dir.display());
    }
    for t in &tables {
        if args.json {
            println!("{}", serde_json::to_string(t)?);
        } else {
            println!("{}", t.to_markdown());
        }
    }
    Ok((run, tables))
}

/// File stem of a table: `id` for {15, 16}, `ood` for {11, 12}, else `slots-a-b`.
pub fn table_stem(t: &Table) -> String {
    match t.split.as_str() {
        "15,16" => "id".to_owned(),
        "11,12" => "ood".to_owned(),
        s => format!("slots-{}", s.replace(',', "-")),
    }
}

/// Writes `eval-{id,ood}.md|.csv|.json`, `episodes.json` and `inference.json` into `dir`.
pub fn write_outputs(dir: &Path, run: &EvalRun, tables: &[Table]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let write = |name: String, text: String| -> anyhow::Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    for t in tables {
        let stem = table_stem(t);
        write(format!("eval-{stem}.md"), t.to_markdown())?;
        write(format!("eval-{stem}.csv"), t.to_csv())?;
        write(format!("eval-{stem}.json"), serde_json::to_string_pretty(t)? + "\n")?;
    }
    write("episodes.json".to_owned(), serde_json::to_string(&run.episodes)? + "\n")?;
    if let Some(md) = crate::eval::shadow_summary(&run.episodes) {
        write(
            "shadow.md".to_owned(),
            format!(
                "# {} against a shadow expert on its own states\n\nThe policy's continuous action against the noise-free \
                 expert's proposal for the same state (the expert tracks its own plan from the episode's start, never \
                 drives). Actions normalised to [-1, 1].\n\n{md}",
                run.method
            ),
        )?;
    }
    write(
        "breakdown.md".to_owned(),
        format!("# Where the episodes of {} end\n\n{}", run.method, crate::eval::breakdown(&run.episodes)),
    )?;
    write("inference.json".to_owned(), serde_json::to_string_pretty(&run.times.summary())? + "\n")?;
    Ok(())
}

/// `init`: a randomly initialised checkpoint (fixed seed), to try the node and the
/// evaluation without training.
#[derive(Debug, Clone, clap::Args)]
pub struct InitArgs {
    /// Output `.safetensors` file (a `.json` copy of the metadata is written beside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the weights.
    #[arg(long, default_value_t = 1)]
    pub seed: i64,
    /// The tiny test architecture instead of the default sizes.
    #[arg(long)]
    pub tiny: bool,
    /// `K` (scans per state).
    #[arg(long, default_value_t = 4)]
    pub k: usize,
    /// `L` (beams per scan).
    #[arg(long, default_value_t = 360)]
    pub l: usize,
}

/// Runs `init`.
pub fn run_init(a: &InitArgs) -> anyhow::Result<()> {
    let net = if a.tiny {
        seg_nets::NetConfig::tiny(a.k, a.l)
    } else {
        seg_nets::NetConfig { k: a.k, l: a.l, ..seg_nets::NetConfig::default() }
    };
    let range = seg_lidar::LidarConfig::default().range_max_m as f32;
    crate::random::write_random_checkpoint(&a.out, &net, a.seed, "random", range)?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

/// `select`: choose one checkpoint on validation episodes (`crate::select`).
#[derive(Clone, Debug, clap::Args)]
pub struct SelectArgs {
    /// Candidates: `.safetensors` files, or run folders (every per-epoch snapshot in
    /// them, `pretrain-epoch-NNN` and `epoch-NNN`, written with `checkpoint_every_epoch`).
    #[arg(required = true)]
    pub ckpts: Vec<PathBuf>,
    /// Output folder: `selection.json`, `selection.md` and the chosen checkpoint as
    /// `checkpoint.safetensors`.
    #[arg(long)]
    pub out: PathBuf,
    /// Validation episodes per (task type, slot) cell.
    #[arg(long, default_value_t = crate::select::VALIDATION_EPISODES_PER_CELL)]
    pub episodes_per_cell: u32,
    /// Target slots of the validation episodes, comma separated: the in-distribution
    /// pair by default; add slots the data set lacks (e.g. 13,14 for data on 15,16) to
    /// choose for generalisation too. Never 11 or 12 (held out for the evaluation).
    #[arg(long, value_delimiter = ',', default_value = "15,16")]
    pub slots: Vec<u8>,
    /// Task types, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "i,ii,iii")]
    pub types: Vec<TaskType>,
    /// Base seed of the validation episodes (never the certification's).
    #[arg(long, default_value_t = crate::select::VALIDATION_SEED)]
    pub seed: u64,
    /// Only snapshots of at least this epoch (of their stage) from run folders.
    #[arg(long, default_value_t = 1)]
    pub from_epoch: usize,
    /// Worker threads of the evaluation (results do not depend on it).
    #[arg(long, default_value_t = std::thread::available_parallelism().map_or(1, std::num::NonZero::get))]
    pub jobs: usize,
}

/// The candidate files of `args`: files as given, run folders as their snapshots (stage 1
/// first, then stage 2, each by epoch) from `from_epoch` on.
pub fn select_candidates(args: &SelectArgs) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in &args.ckpts {
        if p.is_dir() {
            use crate::select::SnapshotStage::{Pretrain, Rl};
            let snaps = crate::select::snapshots(p, &[Pretrain, Rl], args.from_epoch)?;
            anyhow::ensure!(
                !snaps.is_empty(),
                "{}: no per-epoch snapshot (pretrain-epoch-NNN / epoch-NNN.safetensors) from epoch {}; train with \
                 --set checkpoint_every_epoch=true",
                p.display(),
                args.from_epoch
            );
            out.extend(snaps);
        } else {
            anyhow::ensure!(p.is_file(), "{}: no such checkpoint file or run folder", p.display());
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Runs `select`: evaluates every candidate on the validation episodes, prints the table,
/// writes the selection.
pub fn run_select(args: &SelectArgs) -> anyhow::Result<crate::select::Selection> {
    anyhow::ensure!(!args.types.is_empty(), "--types is empty");
    anyhow::ensure!(args.episodes_per_cell > 0, "--episodes-per-cell must be > 0");
    let ckpts = select_candidates(args)?;
    let mut opts = crate::select::validation_options(&args.types, &args.slots, args.episodes_per_cell, args.jobs)?;
    opts.seed = args.seed;
    eprintln!(
        "validating {} checkpoints on {} episodes each (base seed {})",
        ckpts.len(),
        opts.specs().len(),
        opts.seed
    );
    let started = std::time::Instant::now();
    let sel = crate::select::select(&ckpts, &opts, &|s| {
        let tsr: Vec<String> = s.tsr.iter().map(|x| format!("{:.1}", 100.0 * x)).collect();
        eprintln!(
            "  {}: TSR {} % (mean {:.1}), {:.0} s",
            s.path.display(),
            tsr.join(" / "),
            100.0 * s.mean_tsr,
            started.elapsed().as_secs_f64()
        );
    })?;
    let dst = crate::select::write_selection(&args.out, &sel)?;
    print!("{}", sel.to_markdown());
    eprintln!("chose {} -> {}", sel.chosen().path.display(), dst.display());
    Ok(sel)
}
