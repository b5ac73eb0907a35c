//! In-process closed-loop episodes: the world ([`seg_world::Env`]) driven by the expert
//! for the EV and, where the task type has one, a noise-free expert for the OV.
//!
//! The same seeds give the same episodes here and through the node graph: scenario and
//! noise seeds are derived from `(base seed, task type, slot, episode index)` by
//! [`scenario_seed`], and every driver sees exactly what the graph's nodes receive.

use anyhow::Context;
use seg_expert::{ExpertConfig, ExpertOutput, ExpertPair, Path};
use seg_world::{Env, EnvConfig, EpisodeResult, Scenario, StepStatus, TaskType, VehicleState};

/// One episode to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeSpec {
    pub task_type: TaskType,
    pub slot: u8,
    /// Index of the episode within its (task type, slot) cell.
    pub index: u32,
    /// The scenario seed.
    pub seed: u64,
}

pub use seg_world::seeds::{ego_noise_seed, scenario_seed};

/// Every episode of `types x slots x episodes_per_cell`, in that nesting order.
pub fn episode_specs(types: &[TaskType], slots: &[u8], episodes_per_cell: u32, base_seed: u64) -> Vec<EpisodeSpec> {
    let mut out = Vec::new();
    for &task_type in types {
        for &slot in slots {
            for index in 0..episodes_per_cell {
                out.push(EpisodeSpec {
                    task_type,
                    slot,
                    index,
                    seed: scenario_seed(base_seed, task_type, slot, index),
                });
            }
        }
    }
    out
}

/// What a rollout needs besides the episode.
#[derive(Clone, Debug, Default)]
pub struct RolloutConfig {
    pub env: EnvConfig,
    /// The EV's expert (its `epsilon` is the behaviour noise); the OV's is the same with
    /// `epsilon = 0`.
    pub expert: ExpertConfig,
}

/// One tick of an episode, as recorded for pictures and comparisons.
#[derive(Clone, Debug)]
pub struct TickRecord {
    pub tick: u64,
    pub time_s: f64,
    /// States before the step.
    pub ev: VehicleState,
    pub ov: Option<VehicleState>,
    pub ev_out: ExpertOutput,
    pub ov_out: Option<ExpertOutput>,
    /// The result of the step.
    pub status: StepStatus,
}

/// A finished episode.
#[derive(Clone, Debug)]
pub struct EpisodeRecord {
    pub spec: EpisodeSpec,
    pub scenario: Scenario,
    pub result: EpisodeResult,
    /// Final states.
    pub ev_final: VehicleState,
    pub ov_final: Option<VehicleState>,
    /// Every tick (empty unless recording was asked for).
    pub ticks: Vec<TickRecord>,
    /// The EV's plans in the order they were made (first plan, then replans).
    pub ev_paths: Vec<Path>,
    pub ov_paths: Vec<Path>,
}

impl EpisodeRecord {
    /// The record of `spec`'s episode, `env` at its end, from what [`crate::episode::drive`]
    /// returned.
    pub fn new(spec: EpisodeSpec, scenario: Scenario, env: &Env, driven: crate::episode::Driven) -> Self {
        Self {
            spec,
            scenario,
            result: driven.result,
            ev_final: *env.ev(),
            ov_final: env.ov().copied(),
            ticks: driven.ticks,
            ev_paths: driven.ev_paths,
            ov_paths: driven.ov_paths,
        }
    }
}

/// Runs one episode to its end with the expert driving both cars
/// ([`crate::episode::drive`]). With `record`, every tick and every plan is kept.
pub fn run_expert_episode(cfg: &RolloutConfig, spec: EpisodeSpec, record: bool) -> anyhow::Result<EpisodeRecord> {
    let scenario = Scenario::generate(&cfg.env, spec.seed, spec.task_type, spec.slot)
        .with_context(|| format!("scenario type {} slot S{} seed {}", spec.task_type, spec.slot, spec.seed))?;
    let mut env = Env::with_scenario(cfg.env.clone(), &scenario)?;
    let mut d = ExpertPair::new(&env, &cfg.expert, ego_noise_seed(spec.seed)).context("building the experts")?;
    let driven = crate::episode::drive(&mut env, &mut d.ev, d.ov.as_mut(), record, |_, _| {})?;
    Ok(EpisodeRecord::new(spec, scenario, &env, driven))
}

/// Runs `specs` on `jobs` threads; results come back in the order of `specs` whatever
/// the thread count (each episode is independent and deterministic).
pub fn run_many(
    cfg: &RolloutConfig,
    specs: &[EpisodeSpec],
    record: bool,
    jobs: usize,
    progress: &(dyn Fn(usize, &EpisodeRecord) + Sync),
) -> anyhow::Result<Vec<EpisodeRecord>> {
    let jobs = jobs.max(1).min(specs.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<anyhow::Result<EpisodeRecord>>>> =
        specs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= specs.len() {
                        break;
                    }
                    let r = run_expert_episode(cfg, specs[i], record);
                    if let Ok(rec) = &r {
                        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        progress(n, rec);
                    }
                    if let Ok(mut slot) = results[i].lock() {
                        *slot = Some(r);
                    }
                }
            });
        }
    });
    results
        .into_iter()
        .map(|m| m.into_inner().ok().flatten().unwrap_or_else(|| Err(anyhow::anyhow!("episode was not run"))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_per_cell_and_index_and_are_stable() {
        let specs = episode_specs(&[TaskType::I, TaskType::Iii], &[15, 16], 3, 7);
        assert_eq!(specs.len(), 12);
        let mut seeds: Vec<u64> = specs.iter().map(|s| s.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), 12, "every episode gets its own seed");
        assert_eq!(scenario_seed(7, TaskType::I, 15, 0), specs[0].seed);
        assert_ne!(scenario_seed(8, TaskType::I, 15, 0), specs[0].seed);
    }
}
