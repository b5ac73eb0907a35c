//! The one in-process episode loop of the stack, and the [`Driver`] trait the EV's
//! drivers implement: the expert ([`ExpertDriver`]), the learned policy
//! (`seg_policy::eval`'s episode driver) and any future one.
//!
//! Every in-process episode runs through [`drive`]: the expert rollout
//! ([`crate::rollout::run_expert_episode`], the reference the node graph equals tick for
//! tick), the policy's evaluation, the study's figures and the tests. Per tick, in this
//! order: the EV's driver acts on the state before the step, the OV's expert acts on the
//! same state, the world steps both actions, and the caller sees the tick. The node graph
//! runs the same order across processes (the sim node publishes the state and gathers the
//! drivers' commands over zenoh).
//!
//! ```text
//! let mut pair = ExpertPair::new(&env, &cfg, seed)?;
//! let driven = drive(&mut env, &mut pair.ev, pair.ov.as_mut(), record, |env, tick| { ... })?;
//! ```

use crate::rollout::TickRecord;
use anyhow::Context;
use seg_expert::{DriverInput, ExpertDriver, ExpertOutput, ExpertPair, Path};
use seg_world::{Env, EpisodeResult};

/// What drives the EV through an episode.
pub trait Driver {
    /// The EV's output for the tick `env` is at (the state before the step); `input` is
    /// that state as the expert reads it (its own car, the other car, the tick). Its
    /// `executed` action is what the world steps; the other fields are what a recording
    /// keeps of the tick (the expert's label, the proposal, the status).
    fn act(&mut self, env: &Env, input: &DriverInput) -> anyhow::Result<ExpertOutput>;

    /// The planner behind the driver, if it plans: a recorded episode keeps each of its
    /// new plans ([`Driven::ev_paths`]). None by default.
    fn planner(&self) -> Option<&ExpertDriver> {
        None
    }
}

impl Driver for ExpertDriver {
    fn act(&mut self, _env: &Env, input: &DriverInput) -> anyhow::Result<ExpertOutput> {
        Ok(ExpertDriver::act(self, input))
    }

    fn planner(&self) -> Option<&ExpertDriver> {
        Some(self)
    }
}

/// What [`drive`] returns.
#[derive(Clone, Debug)]
pub struct Driven {
    /// The episode's result.
    pub result: EpisodeResult,
    /// Every tick (empty unless recording was asked for).
    pub ticks: Vec<TickRecord>,
    /// The EV's plans in the order they were made (first plan, then replans; recording
    /// only, and only for a driver with a [`Driver::planner`]).
    pub ev_paths: Vec<Path>,
    /// The OV's plans, likewise.
    pub ov_paths: Vec<Path>,
}

/// Runs the episode `env` was reset to until it ends: `ev` drives the EV, `ov` (the
/// OV's expert, for task types with an OV) the OV. `on_tick` sees the world after each
/// step and the tick's record; with `record` every tick and every new plan is kept.
pub fn drive(
    env: &mut Env,
    ev: &mut dyn Driver,
    mut ov: Option<&mut ExpertDriver>,
    record: bool,
    mut on_tick: impl FnMut(&Env, &TickRecord),
) -> anyhow::Result<Driven> {
    let mut ticks = Vec::new();
    let (mut ev_paths, mut ov_paths) = (Vec::new(), Vec::new());
    let (mut ev_plans, mut ov_plans) = (0usize, 0usize);
    while !env.done() {
        let (ev_in, ov_in) = ExpertPair::inputs(env);
        let ev_out = ev.act(env, &ev_in)?;
        let ov_out = ov.as_deref_mut().zip(ov_in.as_ref()).map(|(d, i)| d.act(i));
        if record {
            if let Some(p) = ev.planner() {
                note_new_plan(p, &mut ev_plans, &mut ev_paths);
            }
            if let Some(p) = ov.as_deref() {
                note_new_plan(p, &mut ov_plans, &mut ov_paths);
            }
        }
        let status = env.step(ev_out.executed, ov_out.map(|o| o.executed));
        let tick = TickRecord {
            tick: ev_in.tick.into(),
            time_s: ev_in.time_s,
            ev: ev_in.own,
            ov: ov_in.map(|i| i.own),
            ev_out,
            ov_out,
            status,
        };
        on_tick(env, &tick);
        if record {
            ticks.push(tick);
        }
    }
    let result = env.episode_result().cloned().context("the episode ended without a result")?;
    Ok(Driven { result, ticks, ev_paths, ov_paths })
}

/// Keeps a copy of the driver's path whenever it has planned anew.
fn note_new_plan(driver: &ExpertDriver, seen: &mut usize, paths: &mut Vec<Path>) {
    let plans = driver.replans() as usize + usize::from(driver.path().is_some());
    if plans > *seen {
        if let Some(p) = driver.path() {
            paths.push(p.clone());
        }
        *seen = plans;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seg_expert::{DriverStatus, ExpertConfig};
    use seg_world::{Action, EnvConfig, Outcome, Scenario, TaskType};

    fn env(task: TaskType, slot: u8, seed: u64) -> Env {
        let cfg = EnvConfig::default();
        let sc = Scenario::generate(&cfg, seed, task, slot).unwrap();
        Env::with_scenario(cfg, &sc).unwrap()
    }

    /// A driver that stands still: the episode runs to its time limit.
    struct Stand(u32);
    impl Driver for Stand {
        fn act(&mut self, _env: &Env, _input: &DriverInput) -> anyhow::Result<ExpertOutput> {
            self.0 += 1;
            let stand = Action::new(0.0, 0.0, 1.0);
            Ok(ExpertOutput {
                proposal: stand,
                expert_index: 0,
                expert_action: stand,
                executed_index: 0,
                executed: stand,
                noise: false,
                status: DriverStatus::Tracking,
                replans: 0,
                tracking: None,
            })
        }
    }

    #[test]
    fn the_expert_parks_and_every_tick_is_seen_once_in_order() {
        let mut e = env(TaskType::Iii, 15, 3);
        let mut pair = ExpertPair::new(&e, &ExpertConfig::default(), 3).unwrap();
        let mut seen = Vec::new();
        let d = drive(&mut e, &mut pair.ev, pair.ov.as_mut(), true, |env, t| {
            assert_eq!(env.tick(), t.tick + 1, "on_tick sees the world after the step");
            seen.push(t.tick);
        })
        .unwrap();
        assert_eq!(d.result.outcome, Outcome::Success);
        assert_eq!(seen, (0..seen.len() as u64).collect::<Vec<_>>());
        assert_eq!(d.ticks.len(), seen.len());
        assert!(d.ticks.iter().all(|t| t.ov.is_some() && t.ov_out.is_some()), "type iii has an OV every tick");
        assert!(!d.ev_paths.is_empty() && !d.ov_paths.is_empty(), "the experts' plans are kept");
    }

    #[test]
    fn without_recording_nothing_is_kept_and_a_non_planner_has_no_paths() {
        let mut e = env(TaskType::I, 16, 5);
        let mut stand = Stand(0);
        let mut n = 0u32;
        let d = drive(&mut e, &mut stand, None, false, |_, t| {
            assert_eq!((t.ev_out.executed.accel, t.ev_out.executed.steer), (0.0, 0.0));
            n += 1;
        })
        .unwrap();
        assert_eq!(d.result.outcome, Outcome::Timeout);
        assert_eq!(stand.0, n, "one act per tick");
        assert!(d.ticks.is_empty() && d.ev_paths.is_empty() && d.ov_paths.is_empty());
    }
}
