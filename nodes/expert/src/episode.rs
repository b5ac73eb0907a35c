//! The two expert drivers of one [`Env`] episode, wired by task type (DESIGN.md §2, §4):
//! type i: the EV alone (`Go`); type ii: EV `Go`, OV `WaitForOther`; type iii: OV `Go`,
//! EV `WaitForOther`. The OV's driver never explores (epsilon 0).
//!
//! ```text
//! let mut pair = ExpertPair::new(&env, &cfg, seed)?;
//! while !env.done() {
//!     let (ev, ov) = pair.act(&env);
//!     env.step(ev.executed, ov.map(|o| o.executed));
//! }
//! ```

use crate::driver::{DriverInput, ExpertConfig, ExpertDriver, ExpertError, ExpertOutput, OtherVehicle, Priority};
use seg_world::{Env, EpisodeResult, TaskType};
use std::sync::Arc;

/// The EV's and (types ii, iii) the OV's expert drivers for one episode.
#[derive(Debug)]
pub struct ExpertPair {
    pub ev: ExpertDriver,
    pub ov: Option<ExpertDriver>,
}

impl ExpertPair {
    /// Drivers for the episode `env` was just reset to. `cfg` drives the EV (its
    /// `epsilon` is the dataset's noise, seeded with `seed`); the OV gets `cfg` with
    /// epsilon 0 and, in type ii, waits from the first tick (`yield_on_motion_mps` none).
    pub fn new(env: &Env, cfg: &ExpertConfig, seed: u64) -> Result<Self, ExpertError> {
        let params = &env.config().vehicle;
        let world = Arc::new(env.world().clone());
        let task = env.scenario().task_type;
        let (ev_prio, ov_prio) = match task {
            TaskType::I | TaskType::Ii => (Priority::Go, Priority::WaitForOther),
            TaskType::Iii => (Priority::WaitForOther, Priority::Go),
        };
        let ev_goal = params.rear_axle_from_center(&env.ev_target());
        let ev = ExpertDriver::new(cfg.clone(), params, world.clone(), ev_goal, ev_prio, seed)?;
        let ov = match env.ov_target() {
            Some(t) => {
                let ov_cfg = ExpertConfig { epsilon: 0.0, yield_on_motion_mps: None, ..cfg.clone() };
                let goal = params.rear_axle_from_center(&t);
                Some(ExpertDriver::new(ov_cfg, params, world, goal, ov_prio, seed ^ 0x9e37_79b9_7f4a_7c15)?)
            }
            None => None,
        };
        Ok(Self { ev, ov })
    }

    /// The inputs of this tick, from the environment's state.
    pub fn inputs(env: &Env) -> (DriverInput, Option<DriverInput>) {
        let tick = u32::try_from(env.tick()).unwrap_or(u32::MAX);
        let time_s = env.time_s();
        let ev_state = *env.ev();
        let ov = env.ov().copied().zip(env.ov_footprint());
        let ev_in = DriverInput {
            tick,
            time_s,
            own: ev_state,
            other: ov.map(|(state, footprint)| OtherVehicle { state, footprint, parked: env.ov_parked() }),
        };
        let ov_in = ov.map(|(state, _)| DriverInput {
            tick,
            time_s,
            own: state,
            other: Some(OtherVehicle {
                state: ev_state,
                footprint: env.ev_footprint(),
                parked: env.status().ev_parked,
            }),
        });
        (ev_in, ov_in)
    }

    /// Both drivers' outputs for this tick.
    pub fn act(&mut self, env: &Env) -> (ExpertOutput, Option<ExpertOutput>) {
        let (ev_in, ov_in) = Self::inputs(env);
        let ev = self.ev.act(&ev_in);
        let ov = match (self.ov.as_mut(), ov_in) {
            (Some(d), Some(i)) => Some(d.act(&i)),
            _ => None,
        };
        (ev, ov)
    }
}

/// Runs the episode `env` was reset to until it ends, with expert drivers; calls
/// `on_tick` after every step with both outputs. Returns the episode's result.
pub fn run_episode(
    env: &mut Env,
    cfg: &ExpertConfig,
    seed: u64,
    mut on_tick: impl FnMut(&Env, &ExpertOutput, Option<&ExpertOutput>),
) -> Result<EpisodeResult, ExpertError> {
    let mut pair = ExpertPair::new(env, cfg, seed)?;
    loop {
        if let Some(r) = env.episode_result() {
            return Ok(r.clone());
        }
        let (ev, ov) = pair.act(env);
        env.step(ev.executed, ov.map(|o| o.executed));
        on_tick(env, &ev, ov.as_ref());
    }
}
