//! `seg-train fit`: stage 1 (BC pretraining of the encoder and action head) then stage 2
//! (the chosen algorithm), with a progress bar, per-epoch metrics (CSV), curves (PNG)
//! and checkpoints.
//!
//! Output folder:
//!
//! - `config.toml`: the resolved configuration;
//! - `metrics.csv`: one row per epoch of each stage (means over the epoch's steps);
//! - `curves.png`: one chart per metric;
//! - `pretrain.safetensors` (+ `.json`): the stage 1 encoder and action head (a usable
//!   BC policy, and `--pretrained` input for the other algorithms; with `bc.ema` the
//!   moving average of its weights; `pretrain-epoch-NNN.safetensors` too with
//!   `checkpoint_every_epoch`);
//! - `checkpoint.safetensors` (+ `.json`): the final networks (`epoch-NNN.safetensors`
//!   too with `checkpoint_every_epoch`);
//! - `summary.json`: steps, wall time, steps per second, final metrics.

use crate::TrainError;
use crate::algo::{Algo, Learner, Metric, StepStats, check_net, device_of};
use crate::config::{LrSchedule, TrainConfig};
use crate::data::{Dataset, Sampler};
use crate::plot::{self, Curve};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use seg_nets::{Checkpoint, DatasetRef, Normaliser};
use seg_policy::select::{SnapshotStage, snapshot_name};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to train and where.
#[derive(Clone, Debug)]
pub struct FitOptions {
    /// The algorithm.
    pub algo: Algo,
    /// Data set file.
    pub data: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Configuration.
    pub cfg: TrainConfig,
    /// Cap on the total gradient steps of both stages (smoke runs), split between the
    /// stages in proportion to their full lengths.
    pub max_steps: Option<u64>,
    /// Skip stage 1 and start from this `pretrain.safetensors` (same data and sizes).
    pub pretrained: Option<PathBuf>,
    /// Draw a progress bar (on a terminal).
    pub progress: bool,
}

/// One row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpochRow {
    /// `bc` (stage 1) or the algorithm's name.
    pub stage: String,
    /// Epoch within its stage, from 1.
    pub epoch: usize,
    /// Gradient steps so far, both stages.
    pub steps: u64,
    /// Wall time so far, seconds.
    pub wall_s: f64,
    /// Gradient steps per second in this epoch.
    pub steps_per_s: f64,
    /// Epoch means of the metrics, in [`Metric::ALL`] order.
    pub values: Vec<Option<f64>>,
}

/// What a run did (`summary.json` of its folder).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FitSummary {
    /// Algorithm name.
    pub algo: String,
    /// Stage 1 gradient steps.
    pub steps_bc: u64,
    /// Stage 2 gradient steps.
    pub steps_rl: u64,
    /// Transitions in the data set.
    pub transitions: usize,
    /// Gradient steps per epoch.
    pub steps_per_epoch: u64,
    /// Stage 1 wall time, seconds.
    pub wall_bc_s: f64,
    /// Stage 2 wall time, seconds.
    pub wall_rl_s: f64,
    /// Stage 1 steps per second.
    pub steps_per_s_bc: f64,
    /// Stage 2 steps per second.
    pub steps_per_s_rl: f64,
    /// libtorch intra-op threads.
    pub threads: i32,
    /// The last epoch's metrics, by name.
    pub final_metrics: std::collections::BTreeMap<String, f64>,
    /// The final checkpoint.
    pub checkpoint: PathBuf,
}

impl FitSummary {
    /// The `summary.json` of the run folder `dir` (a finished `fit`).
    pub fn read(dir: &Path) -> Result<Self, TrainError> {
        let p = dir.join("summary.json");
        let text = std::fs::read_to_string(&p).map_err(io_err(&p))?;
        serde_json::from_str(&text).map_err(|source| TrainError::Json { path: p.clone(), source })
    }
}

#[derive(Default)]
struct Acc {
    sum: [f64; 9],
    count: [u32; 9],
}

impl Acc {
    fn add(&mut self, s: &StepStats) {
        for (i, m) in Metric::ALL.iter().enumerate() {
            if let Some(v) = s.get(*m) {
                self.sum[i] += v;
                self.count[i] += 1;
            }
        }
    }
    fn means(&self) -> Vec<Option<f64>> {
        (0..9).map(|i| (self.count[i] > 0).then(|| self.sum[i] / f64::from(self.count[i]))).collect()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io { path: path.to_path_buf(), source: e }
}

/// Step budgets `(stage 1, stage 2)`: the full schedules, or a cap split in proportion.
pub fn budgets(full_bc: u64, full_rl: u64, cap: Option<u64>) -> (u64, u64) {
    match cap {
        Some(cap) if cap < full_bc + full_rl => {
            let bc = ((cap as f64 * full_bc as f64 / (full_bc + full_rl).max(1) as f64).round() as u64).min(full_bc);
            (bc, (cap - bc).min(full_rl))
        }
        _ => (full_bc, full_rl),
    }
}

struct Csv {
    path: PathBuf,
    file: std::fs::File,
}

impl Csv {
    fn create(path: PathBuf) -> Result<Self, TrainError> {
        let mut file = std::fs::File::create(&path).map_err(io_err(&path))?;
        let cols: Vec<&str> = Metric::ALL.iter().map(|m| m.name()).collect();
        writeln!(file, "stage,epoch,steps,wall_s,steps_per_s,{}", cols.join(",")).map_err(io_err(&path))?;
        Ok(Self { path, file })
    }
    fn row(&mut self, r: &EpochRow) -> Result<(), TrainError> {
        let vals: Vec<String> = r.values.iter().map(|v| v.map_or(String::new(), |x| format!("{x:.6}"))).collect();
        writeln!(
            self.file,
            "{},{},{},{:.3},{:.3},{}",
            r.stage,
            r.epoch,
            r.steps,
            r.wall_s,
            r.steps_per_s,
            vals.join(",")
        )
        .map_err(io_err(&self.path))?;
        self.file.flush().map_err(io_err(&self.path))
    }
}

struct Run<'a> {
    ds: &'a Dataset,
    sampler: Sampler,
    rng: ChaCha8Rng,
    csv: Csv,
    rows: Vec<EpochRow>,
    start: Instant,
    total_steps: u64,
    steps_per_epoch: u64,
    batch: usize,
    progress: bool,
}

impl Run<'_> {
    /// Runs `steps` updates of `learner` in epochs of `steps_per_epoch`.
    fn stage(
        &mut self,
        learner: &mut Learner,
        name: &str,
        steps: u64,
        schedule: LrSchedule,
        mut on_epoch: impl FnMut(&Learner, usize) -> Result<(), TrainError>,
    ) -> Result<f64, TrainError> {
        let t0 = Instant::now();
        let pb = if self.progress { ProgressBar::new(steps) } else { ProgressBar::hidden() };
        pb.set_style(
            ProgressStyle::with_template("{prefix:>7} [{bar:28}] {pos}/{len} {per_sec:>9} eta {eta:>4} {msg}")
                .map_err(|e| TrainError::Other(e.to_string()))?
                .progress_chars("=> "),
        );
        pb.set_prefix(name.to_owned());
        let cache = if steps > 0 { learner.state_cache(self.ds) } else { None };
        if cache.is_some() {
            tracing::info!(
                "{name}: encoder frozen (rl.encoder_lr = 0), states of {} transitions cached",
                self.ds.len()
            );
        }
        let mut done = 0u64;
        let mut epoch = 0usize;
        while done < steps {
            epoch += 1;
            let n = self.steps_per_epoch.min(steps - done);
            let mut acc = Acc::default();
            let te = Instant::now();
            for i in 0..n {
                if schedule != LrSchedule::Constant {
                    learner.scale_lr(schedule.factor(done + i, steps));
                }
                let idx = self.ds.sample_indices(&self.sampler, &mut self.rng, self.batch);
                let b = match &cache {
                    Some(c) => c.batch(self.ds, &idx),
                    None => self.ds.batch(&idx),
                };
                let s = learner.update(&b)?;
                for m in [Metric::BcLoss, Metric::CriticLoss, Metric::ActorLoss] {
                    if let Some(v) = s.get(m).filter(|v| !v.is_finite()) {
                        return Err(TrainError::Diverged { step: learner.steps, what: m.name(), value: v });
                    }
                }
                acc.add(&s);
                pb.inc(1);
                if i % 20 == 0 {
                    pb.set_message(progress_message(&s));
                }
            }
            done += n;
            self.total_steps += n;
            let row = EpochRow {
                stage: name.to_owned(),
                epoch,
                steps: self.total_steps,
                wall_s: self.start.elapsed().as_secs_f64(),
                steps_per_s: n as f64 / te.elapsed().as_secs_f64().max(1e-9),
                values: acc.means(),
            };
            self.csv.row(&row)?;
            tracing::info!("{name} epoch {epoch}: {} ({:.1} steps/s)", describe(&row.values), row.steps_per_s);
            self.rows.push(row);
            on_epoch(learner, epoch)?;
        }
        pb.finish_and_clear();
        Ok(t0.elapsed().as_secs_f64())
    }
}

fn progress_message(s: &StepStats) -> String {
    let mut parts = Vec::new();
    for m in [Metric::BcLoss, Metric::CriticLoss, Metric::ActorLoss, Metric::CqlGap, Metric::QData] {
        if let Some(v) = s.get(m) {
            parts.push(format!("{} {v:.3}", m.name()));
        }
    }
    parts.join(" ")
}

fn describe(values: &[Option<f64>]) -> String {
    Metric::ALL
        .iter()
        .zip(values)
        .filter_map(|(m, v)| v.map(|v| format!("{} {v:.4}", m.name())))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Curves of `rows`, one per metric that has values.
pub fn curves(rows: &[EpochRow]) -> Vec<Curve> {
    let bc_epochs = rows.iter().filter(|r| r.stage == "bc").count();
    let stage_break = (bc_epochs > 0 && bc_epochs < rows.len()).then_some(bc_epochs as f64 + 0.5);
    let mut out = Vec::new();
    for (i, m) in Metric::ALL.iter().enumerate() {
        let points: Vec<(f64, f64)> =
            rows.iter().enumerate().filter_map(|(x, r)| r.values[i].map(|v| ((x + 1) as f64, v))).collect();
        if !points.is_empty() {
            out.push(Curve { title: m.name().to_owned(), points, stage_break });
        }
    }
    out
}

/// Trains per `opts` and writes the outputs (see the module docs).
pub fn fit(opts: &FitOptions) -> Result<FitSummary, TrainError> {
    let mut cfg = opts.cfg.clone();
    if cfg.threads > 0 {
        tch::set_num_threads(cfg.threads as i32);
    }
    tch::manual_seed(cfg.seed as i64);
    let ds = Dataset::load(&opts.data)?;
    let ds = ds.to_device(device_of(&cfg)?);
    cfg.net.k = ds.meta.k;
    cfg.net.motion_compensate = ds.meta.motion_compensate;
    cfg.net.l = ds.meta.l;
    cfg.net.grid = ds.meta.action_grid;
    cfg.net.validate()?;
    std::fs::create_dir_all(&opts.out).map_err(io_err(&opts.out))?;
    let cfg_path = opts.out.join("config.toml");
    std::fs::write(&cfg_path, cfg.to_toml()?).map_err(io_err(&cfg_path))?;
    let dataset_ref = DatasetRef { path: opts.data.display().to_string(), hash: ds.file_hash.clone() };
    tracing::info!(
        "{}: {} transitions, {} episodes, K = {}, L = {}; {} on {} threads",
        opts.data.display(),
        ds.len(),
        ds.meta.episodes,
        ds.meta.k,
        ds.meta.l,
        opts.algo.name(),
        tch::get_num_threads()
    );

    let steps_per_epoch = ds.len().div_ceil(cfg.batch_size) as u64;
    let pre_ck = opts.pretrained.as_deref().map(Checkpoint::read).transpose()?;
    let full_bc = if pre_ck.is_some() { 0 } else { cfg.epochs_bc as u64 * steps_per_epoch };
    let full_rl = cfg.epochs_rl as u64 * steps_per_epoch;
    let (steps_bc, steps_rl) = budgets(full_bc, full_rl, opts.max_steps);

    let normaliser = match &pre_ck {
        Some(ck) => ck.meta.normaliser.clone(),
        None => Normaliser::fit(&ds.frames, &ds.diff_sample(8192), &ds.pose, &ds.motion)?,
    };
    let sampler = ds.sampler(&cfg.sampling)?;
    let mut run = Run {
        ds: &ds,
        sampler,
        rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        csv: Csv::create(opts.out.join("metrics.csv"))?,
        rows: Vec::new(),
        start: Instant::now(),
        total_steps: 0,
        steps_per_epoch,
        batch: cfg.batch_size,
        progress: opts.progress,
    };

    // Stage 1.
    let mut pre = Learner::pretrain(&cfg, normaliser.clone())?;
    let wall_bc_s = if let Some(ck) = &pre_ck {
        check_net(ck, &cfg.net)?;
        pre.load(ck)?;
        tracing::info!("stage 1 skipped: encoder and action head from {}", ck.path.display());
        0.0
    } else {
        let every = cfg.checkpoint_every_epoch;
        let out = opts.out.clone();
        let dref = dataset_ref.clone();
        let w = run.stage(&mut pre, "bc", steps_bc, cfg.bc.schedule, |l, epoch| {
            if every {
                l.save_averaged(&out.join(snapshot_name(SnapshotStage::Pretrain, epoch)), Some(dref.clone()), l.steps)?;
            }
            Ok(())
        })?;
        pre.adopt_average()?;
        pre.save(&opts.out.join("pretrain.safetensors"), Some(dataset_ref.clone()), run.total_steps)?;
        w
    };

    // Stage 2.
    let mut learner = Learner::rl(opts.algo, &cfg, normaliser, Some(&pre))?;
    drop(pre);
    let name = opts.algo.name();
    let every = cfg.checkpoint_every_epoch;
    let out = opts.out.clone();
    let dref = dataset_ref.clone();
    let steps_before = run.total_steps;
    let wall_rl_s = run.stage(&mut learner, name, steps_rl, LrSchedule::Constant, |l, epoch| {
        if every {
            let steps = steps_before + l.steps;
            l.save_averaged(&out.join(snapshot_name(SnapshotStage::Rl, epoch)), Some(dref.clone()), steps)?;
        }
        Ok(())
    })?;
    learner.adopt_average()?;
    let ck_path = opts.out.join("checkpoint.safetensors");
    learner.save(&ck_path, Some(dataset_ref), run.total_steps)?;

    let png_path = opts.out.join("curves.png");
    let png = plot::render(&curves(&run.rows)).map_err(TrainError::Other)?;
    std::fs::write(&png_path, png).map_err(io_err(&png_path))?;

    let final_metrics = run
        .rows
        .last()
        .map(|r| Metric::ALL.iter().zip(&r.values).filter_map(|(m, v)| v.map(|v| (m.name().to_owned(), v))).collect())
        .unwrap_or_default();
    let summary = FitSummary {
        algo: name.to_owned(),
        steps_bc,
        steps_rl,
        transitions: ds.len(),
        steps_per_epoch,
        wall_bc_s,
        wall_rl_s,
        steps_per_s_bc: steps_bc as f64 / wall_bc_s.max(1e-9),
        steps_per_s_rl: steps_rl as f64 / wall_rl_s.max(1e-9),
        threads: tch::get_num_threads(),
        final_metrics,
        checkpoint: ck_path,
    };
    let sum_path = opts.out.join("summary.json");
    let json =
        serde_json::to_string_pretty(&summary).map_err(|source| TrainError::Json { path: sum_path.clone(), source })?;
    std::fs::write(&sum_path, json + "\n").map_err(io_err(&sum_path))?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budgets_split_a_cap_in_proportion() {
        assert_eq!(budgets(200, 800, None), (200, 800));
        assert_eq!(budgets(200, 800, Some(5000)), (200, 800));
        assert_eq!(budgets(200, 800, Some(300)), (60, 240));
        assert_eq!(budgets(0, 800, Some(300)), (0, 300));
        assert_eq!(budgets(200, 0, Some(50)), (50, 0));
    }
}
