//! `seg-train dataset RECORDINGS... --out FILE` and `seg-train dataset --info FILE`.

use super::build::{BuildOptions, build, write};
use super::summary::{read_summaries, render};
use super::{DatasetConfig, DatasetError};
use std::path::PathBuf;

/// Arguments of `seg-train dataset`.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct DatasetArgs {
    /// Recordings: MCAP files, or folders of them (each `*.mcap`, in name order).
    #[arg(value_name = "RECORDINGS", required_unless_present = "info", conflicts_with = "info")]
    pub recordings: Vec<PathBuf>,
    /// Output data set file (safetensors).
    #[arg(long, value_name = "FILE", required_unless_present = "info")]
    pub out: Option<PathBuf>,
    /// Print the summary of an existing data set file instead of building one.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["out", "config", "sets", "strict"])]
    pub info: Option<PathBuf>,
    /// Builder configuration, TOML (`k`, `[reward]`, `[env]`, `replay_tolerance`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Configuration override `key=value` (dotted keys, e.g. `reward.c_goal=50`), repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Fail if any episode would be dropped (cut off, inconsistent, replay diverged).
    #[arg(long)]
    pub strict: bool,
    /// Print the JSON summary instead of the text one.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

/// Runs the command; returns what to print on stdout.
pub fn run_cli(args: &DatasetArgs) -> Result<String, DatasetError> {
    if let Some(path) = &args.info {
        let (meta, build, bytes) = read_summaries(path)?;
        return Ok(if args.json {
            let v = match &build {
                Some(b) => serde_json::json!({ "seg_dataset": meta, "seg_dataset_build": b }),
                None => serde_json::json!({ "seg_dataset": meta }),
            };
            format!("{}\n", serde_json::to_string_pretty(&v).unwrap_or_default())
        } else {
            render(path, bytes, &meta, build.as_ref())
        });
    }
    let out = args.out.as_ref().ok_or_else(|| DatasetError::Config("--out FILE is required".to_owned()))?;
    let cfg = DatasetConfig::load(args.config.as_deref(), &args.sets)?;
    let progress = !args.no_progress && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let built = build(&args.recordings, &cfg, &BuildOptions { strict: args.strict, progress })?;
    let bytes = write(out, &built)?;
    tracing::info!(
        "wrote {} ({} episodes, {} transitions, {} frames, {:.1} MB) in {:.1} s",
        out.display(),
        built.meta.episodes,
        built.meta.transitions,
        built.meta.frames,
        bytes as f64 / 1e6,
        built.summary.build_s
    );
    Ok(if args.json {
        let v = serde_json::json!({ "seg_dataset": built.meta, "seg_dataset_build": built.summary });
        format!("{}\n", serde_json::to_string_pretty(&v).unwrap_or_default())
    } else {
        render(out, bytes, &built.meta, Some(&built.summary))
    })
}
