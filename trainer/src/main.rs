//! `seg-train`: the SEG-Parking offline RL trainer (see the crate README).

use anyhow::Context;
use clap::{Parser, Subcommand};
use seg_train::config::TrainConfig;
use seg_train::fit::{FitOptions, fit};
use seg_train::synthetic::{SynthConfig, generate};
use seg_train::{Algo, data};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "seg-train",
    version,
    about = "SEG-Parking offline RL trainer (BC-pretrained encoder + CQL, and baselines)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Train: stage 1 BC pretraining of the encoder, stage 2 the algorithm.
    Fit(FitArgs),
    /// Write a small synthetic data set in the real file layout (tests, benchmarks).
    Synth(SynthArgs),
    /// Build a data set from MCAP recordings (`dataset RECORDINGS... --out FILE`), or
    /// print a data set's summary (`dataset --info FILE`).
    Dataset(seg_train::dataset::DatasetArgs),
    /// Closed-loop evaluation of a checkpoint: the paper's table per split (`seg-policy eval`).
    Eval(seg_policy::cli::EvalArgs),
    /// Choose one of several checkpoints (a run's per-epoch snapshots, several seeds) on
    /// validation episodes (`seg-policy select`); certify the choice with `eval`.
    Select(seg_policy::cli::SelectArgs),
    /// Combine the policies of several checkpoints trained on the same data set (other
    /// seeds) into one that acts with the mean of their actions (or `--combine
    /// gear-vote`); evaluate it with `eval`.
    Ensemble(EnsembleArgs),
}

#[derive(clap::Args, Debug)]
struct EnsembleArgs {
    /// Output folder: the ensemble's `checkpoint.safetensors` (and `.json`) go there.
    #[arg(long)]
    out: PathBuf,
    /// The members: checkpoint files or training run folders (their
    /// `checkpoint.safetensors`); an ensemble brings all its members. At least two
    /// policies in all (one ensemble alone: to change its `--combine`).
    #[arg(required = true, num_args = 1..)]
    members: Vec<PathBuf>,
    /// How the ensemble acts: `mean` (every member's action averaged, per dimension) or
    /// `gear-vote` (the gear of the mean, then the mean over the members in that gear
    /// only, so that a reversing member does not pull a forward manoeuvre).
    #[arg(long, default_value = "mean")]
    combine: seg_nets::EnsembleCombine,
}

#[derive(clap::Args, Debug)]
struct FitArgs {
    /// Algorithm.
    #[arg(long, value_enum)]
    algo: Algo,
    /// Data set file (from `seg-train dataset`).
    #[arg(long)]
    data: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Stage 1 epochs (default 20, the paper's).
    #[arg(long)]
    epochs_bc: Option<usize>,
    /// Stage 2 epochs (default 80, the paper's).
    #[arg(long)]
    epochs_rl: Option<usize>,
    /// Cap on the total gradient steps (split between the stages in proportion).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// libtorch intra-op threads (0: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// A TOML configuration file (applied before --set).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Configuration override `key=value` (dotted keys, e.g. `cql.alpha=0.5`), repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Skip stage 1: start from a `pretrain.safetensors` of an earlier run on the same data.
    #[arg(long)]
    pretrained: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
}

#[derive(clap::Args, Debug)]
struct SynthArgs {
    /// Output file.
    #[arg(long)]
    out: PathBuf,
    /// Episodes.
    #[arg(long, default_value_t = 8)]
    episodes: usize,
    /// Transitions per episode.
    #[arg(long, default_value_t = 40)]
    steps_per_episode: usize,
    /// Scans per state.
    #[arg(long, default_value_t = 4)]
    k: usize,
    /// Beams per scan.
    #[arg(long, default_value_t = 360)]
    l: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn main() -> anyhow::Result<()> {
    seg_common::logging::Logging { default_filter: "info,tiny_skia=error", ..Default::default() }.init();
    match Cli::parse().cmd {
        Cmd::Fit(a) => run_fit(a),
        Cmd::Eval(a) => seg_policy::cli::run_eval(&a).map(|_| ()),
        Cmd::Select(a) => seg_policy::cli::run_select(&a).map(|_| ()),
        Cmd::Ensemble(a) => run_ensemble(&a),
        Cmd::Dataset(a) => {
            print!("{}", seg_train::dataset::run_cli(&a)?);
            Ok(())
        }
        Cmd::Synth(a) => {
            let cfg = SynthConfig {
                episodes: a.episodes,
                steps_per_episode: a.steps_per_episode,
                k: a.k,
                l: a.l,
                seed: a.seed,
                ..SynthConfig::default()
            };
            let (meta, arrays) = generate(&cfg);
            data::write(&a.out, &meta, &arrays)?;
            tracing::info!("wrote {} ({} transitions, {} frames)", a.out.display(), meta.transitions, meta.frames);
            Ok(())
        }
    }
}

fn run_ensemble(a: &EnsembleArgs) -> anyhow::Result<()> {
    let members = a
        .members
        .iter()
        .map(|p| {
            let file = seg_policy::resolve_checkpoint(p)?;
            seg_nets::Checkpoint::read(&file).with_context(|| format!("reading the member {}", file.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let out = a.out.join(seg_policy::driver::CHECKPOINT_FILE);
    let meta = seg_nets::checkpoint::save_ensemble(&out, &members, a.combine).context("seg-train ensemble")?;
    tracing::info!(
        "wrote {} ({} members of {} from {} checkpoints, {} steps in all, combined by {:?})",
        out.display(),
        seg_nets::policy::ensemble_size(&meta),
        meta.algorithm,
        members.len(),
        meta.steps,
        meta.combine
    );
    Ok(())
}

fn run_fit(a: FitArgs) -> anyhow::Result<()> {
    let text = a
        .config
        .as_ref()
        .map(|p| std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display())))
        .transpose()?;
    let name = a.config.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
    let mut sets = a.sets.clone();
    // The named flags are shorthands for --set, applied last.
    if let Some(v) = a.epochs_bc {
        sets.push(format!("epochs_bc={v}"));
    }
    if let Some(v) = a.epochs_rl {
        sets.push(format!("epochs_rl={v}"));
    }
    if let Some(v) = a.seed {
        sets.push(format!("seed={v}"));
    }
    if let Some(v) = a.threads {
        sets.push(format!("threads={v}"));
    }
    let cfg = TrainConfig::resolve(text.as_deref().map(|t| (name.as_str(), t)), &sets)?;
    let opts = FitOptions {
        algo: a.algo,
        data: a.data,
        out: a.out,
        cfg,
        max_steps: a.steps,
        pretrained: a.pretrained,
        progress: !a.no_progress && std::io::stderr().is_terminal(),
    };
    let s = fit(&opts).with_context(|| format!("seg-train fit --algo {}", opts.algo.name()))?;
    tracing::info!(
        "done: {} + {} steps in {:.1} s + {:.1} s ({:.1} / {:.1} steps/s); checkpoint {}",
        s.steps_bc,
        s.steps_rl,
        s.wall_bc_s,
        s.wall_rl_s,
        s.steps_per_s_bc,
        s.steps_per_s_rl,
        s.checkpoint.display()
    );
    Ok(())
}
