//! Choosing one checkpoint among several (the snapshots of a run, several seeds) on
//! **validation** episodes: another base seed than the certification's
//! ([`crate::eval::EVAL_SEED`]) and than every data set's, so that the figures a chosen
//! checkpoint is certified with were never looked at to choose it.
//!
//! Why (docs/findings/2026-12-22-learning-gap.md): the closed-loop success rate of one
//! training run moves by tens of points from one epoch to the next while the training
//! loss falls smoothly, so "the last epoch" is a draw. The evaluation is closed loop in
//! the simulator: this is model selection with online episodes, said so wherever a
//! selected checkpoint is reported; no selection episode is ever training data.

use crate::eval::{EvalOptions, Split, evaluate, table};
use anyhow::Context;
use seg_world::TaskType;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Base seed of the validation episodes (the one `models/best` was chosen with).
pub const VALIDATION_SEED: u64 = 777;

/// Validation episodes per (task type, slot) cell by default: the paper's 24, i.e. 48 per
/// task type and split.
pub const VALIDATION_EPISODES_PER_CELL: u32 = 24;

/// The stage of a run's per-epoch snapshot (`seg-train fit` with
/// `checkpoint_every_epoch`), which its file name's prefix tells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SnapshotStage {
    /// Stage 1 (BC pretraining): `pretrain-epoch-NNN.safetensors`.
    Pretrain,
    /// Stage 2 (the algorithm): `epoch-NNN.safetensors`.
    Rl,
}

impl SnapshotStage {
    fn prefix(self) -> &'static str {
        match self {
            Self::Pretrain => "pretrain-epoch-",
            Self::Rl => "epoch-",
        }
    }
}

/// The file name of the snapshot of `stage` after `epoch` (from 1), as `fit` writes it.
pub fn snapshot_name(stage: SnapshotStage, epoch: usize) -> String {
    format!("{}{epoch:03}.safetensors", stage.prefix())
}

/// The stage and epoch of a snapshot file name; `None` for any other file.
pub fn parse_snapshot(name: &str) -> Option<(SnapshotStage, usize)> {
    let stem = name.strip_suffix(".safetensors")?;
    // "pretrain-epoch-" first: it ends with the stage 2 prefix.
    [SnapshotStage::Pretrain, SnapshotStage::Rl]
        .into_iter()
        .find_map(|s| stem.strip_prefix(s.prefix()).and_then(|n| n.parse().ok()).map(|n| (s, n)))
}

/// The snapshots of the run folder `dir` of the given stages from epoch `from_epoch` on:
/// stage 1 first, then stage 2, each by epoch.
pub fn snapshots(dir: &Path, stages: &[SnapshotStage], from_epoch: usize) -> anyhow::Result<Vec<PathBuf>> {
    let mut found: Vec<(SnapshotStage, usize, PathBuf)> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(Result::ok)
        .filter_map(|e| {
            let (stage, epoch) = parse_snapshot(&e.file_name().to_string_lossy())?;
            (stages.contains(&stage) && epoch >= from_epoch).then(|| (stage, epoch, e.path()))
        })
        .collect();
    found.sort();
    Ok(found.into_iter().map(|(_, _, p)| p).collect())
}

/// One candidate's validation figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scored {
    /// The checkpoint file.
    pub path: PathBuf,
    /// Success rate (0..1) per task type, in the order of the options' types.
    pub tsr: Vec<f64>,
    /// Collision rate (0..1) per task type.
    pub cr: Vec<f64>,
    /// Mean of [`Self::tsr`].
    pub mean_tsr: f64,
    /// Mean of [`Self::cr`].
    pub mean_cr: f64,
}

/// The outcome of [`select`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Index of the chosen candidate in [`Self::candidates`].
    pub best: usize,
    /// Every candidate, in the order given.
    pub candidates: Vec<Scored>,
    /// Task types evaluated.
    pub types: Vec<TaskType>,
    /// Target slots of the validation episodes.
    pub slots: Vec<u8>,
    /// Episodes per (type, slot) cell.
    pub episodes_per_cell: u32,
    /// Base seed of the validation episodes.
    pub seed: u64,
}

impl Selection {
    /// The chosen checkpoint.
    pub fn chosen(&self) -> &Scored {
        &self.candidates[self.best]
    }

    /// A Markdown table of the candidates, the chosen one in bold.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let types: Vec<String> = self.types.iter().map(ToString::to_string).collect();
        let _ = writeln!(
            s,
            "Validation: slots {:?}, {} episodes per (type, slot) cell, base seed {}; TSR / CR in % per type {}\n",
            self.slots,
            self.episodes_per_cell,
            self.seed,
            types.join(" / ")
        );
        let _ = writeln!(s, "| checkpoint | TSR | CR | mean TSR |");
        let _ = writeln!(s, "|---|---|---|---:|");
        for (i, c) in self.candidates.iter().enumerate() {
            let pct = |v: &[f64]| v.iter().map(|x| format!("{:.1}", 100.0 * x)).collect::<Vec<_>>().join(" / ");
            let name = c.path.file_name().map_or_else(|| c.path.display().to_string(), |n| n.to_string_lossy().into());
            let (a, b) = if i == self.best { ("**", "**") } else { ("", "") };
            let _ =
                writeln!(s, "| {a}{name}{b} | {} | {} | {a}{:.1}{b} |", pct(&c.tsr), pct(&c.cr), 100.0 * c.mean_tsr);
        }
        s
    }
}

/// Index of the best of `scored`: the highest mean TSR, then the lowest mean CR, then
/// the first given (deterministic).
pub fn best_of(scored: &[Scored]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, c) in scored.iter().enumerate() {
        let better = match best {
            None => true,
            Some(b) => {
                let o = &scored[b];
                c.mean_tsr > o.mean_tsr || (c.mean_tsr == o.mean_tsr && c.mean_cr < o.mean_cr)
            }
        };
        if better {
            best = Some(i);
        }
    }
    best
}

/// Evaluates every checkpoint of `ckpts` on the episodes of `opts` (set its seed to
/// [`VALIDATION_SEED`] or another base seed disjoint from the certification's) and picks
/// one ([`best_of`]). `progress` is told each candidate's figures as they come.
pub fn select(ckpts: &[PathBuf], opts: &EvalOptions, progress: &dyn Fn(&Scored)) -> anyhow::Result<Selection> {
    anyhow::ensure!(!ckpts.is_empty(), "no checkpoint to choose from");
    anyhow::ensure!(
        opts.seed != crate::eval::EVAL_SEED,
        "validation episodes must not be the certification's (base seed {})",
        crate::eval::EVAL_SEED
    );
    let slots = opts.target_slots();
    let mut candidates = Vec::with_capacity(ckpts.len());
    for ck in ckpts {
        let run = evaluate(ck, opts, &|_, _| {}).with_context(|| format!("validating {}", ck.display()))?;
        let t = table(&run.method, &opts.types, &slots, &run.episodes);
        let tsr: Vec<f64> = t.rows.iter().map(|r| r.metrics.tsr).collect();
        let cr: Vec<f64> = t.rows.iter().map(|r| r.metrics.cr).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let s = Scored { path: ck.clone(), mean_tsr: mean(&tsr), mean_cr: mean(&cr), tsr, cr };
        progress(&s);
        candidates.push(s);
    }
    let best = best_of(&candidates).context("no candidate")?;
    Ok(Selection {
        best,
        candidates,
        types: opts.types.clone(),
        slots,
        episodes_per_cell: opts.episodes_per_cell,
        seed: opts.seed,
    })
}

/// Writes `selection.json` and `selection.md` into `dir`, and copies the chosen
/// checkpoint (with its `.json` sidecar) to `dir/checkpoint.safetensors`, a folder that
/// `seg-train eval --ckpt` and the policy node take.
pub fn write_selection(dir: &Path, sel: &Selection) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = dir.join("selection.json");
    std::fs::write(&json, serde_json::to_string_pretty(sel)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let md = dir.join("selection.md");
    std::fs::write(&md, sel.to_markdown()).with_context(|| format!("writing {}", md.display()))?;
    let src = &sel.chosen().path;
    let dst = dir.join("checkpoint.safetensors");
    if src != &dst {
        std::fs::copy(src, &dst).with_context(|| format!("copying {} to {}", src.display(), dst.display()))?;
        let (src_meta, dst_meta) = (src.with_extension("json"), dst.with_extension("json"));
        if src_meta.is_file() {
            std::fs::copy(&src_meta, &dst_meta)
                .with_context(|| format!("copying {} to {}", src_meta.display(), dst_meta.display()))?;
        }
    }
    Ok(dst)
}

/// The validation options: `types`, target `slots` (the in-distribution pair
/// [`crate::eval::ID_SLOTS`], or more: slots of the lot the data set lacks tell how a
/// checkpoint generalises), `episodes_per_cell` episodes per cell from
/// [`VALIDATION_SEED`]. The out-of-distribution slots are refused: they are held out for
/// the certification.
pub fn validation_options(
    types: &[TaskType],
    slots: &[u8],
    episodes_per_cell: u32,
    jobs: usize,
) -> anyhow::Result<EvalOptions> {
    anyhow::ensure!(!slots.is_empty(), "no validation slot");
    crate::eval::refuse_held_out_slots(slots, "validation slot")?;
    let mut slots = slots.to_vec();
    slots.sort_unstable();
    slots.dedup();
    Ok(EvalOptions {
        types: types.to_vec(),
        split: Split::Id,
        slots: Some(slots),
        episodes_per_cell,
        seed: VALIDATION_SEED,
        jobs,
        ..EvalOptions::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(mean_tsr: f64, mean_cr: f64) -> Scored {
        Scored { path: PathBuf::from("x"), tsr: vec![mean_tsr], cr: vec![mean_cr], mean_tsr, mean_cr }
    }

    #[test]
    fn snapshot_names_round_trip_and_other_files_are_none() {
        for stage in [SnapshotStage::Pretrain, SnapshotStage::Rl] {
            for epoch in [1, 12, 120] {
                assert_eq!(parse_snapshot(&snapshot_name(stage, epoch)), Some((stage, epoch)));
            }
        }
        assert_eq!(snapshot_name(SnapshotStage::Pretrain, 12), "pretrain-epoch-012.safetensors");
        assert_eq!(snapshot_name(SnapshotStage::Rl, 3), "epoch-003.safetensors");
        for other in ["checkpoint.safetensors", "epoch-003.json", "pretrain.safetensors", "epoch-x.safetensors"] {
            assert_eq!(parse_snapshot(other), None, "{other}");
        }
    }

    #[test]
    fn best_is_highest_tsr_then_lowest_cr_then_first() {
        assert_eq!(best_of(&[]), None);
        assert_eq!(best_of(&[s(0.5, 0.1), s(0.9, 0.1), s(0.7, 0.0)]), Some(1));
        assert_eq!(best_of(&[s(0.9, 0.1), s(0.9, 0.05), s(0.9, 0.05)]), Some(1));
        assert_eq!(best_of(&[s(0.9, 0.1), s(0.9, 0.1)]), Some(0));
    }
}
