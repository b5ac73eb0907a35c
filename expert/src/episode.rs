//! The two expert drivers of one [`Env`] episode, wired by task type (DESIGN.md §2, §4):
//! type i: the EV alone (`Go`); type ii: EV `Go`, OV `WaitForOther`; type iii: OV `Go`,
//! EV `WaitForOther`, holding short of the OV's [`sweep_zone`] (with
//! [`ExpertConfig::hold_short`], the default). The OV's driver never explores (epsilon 0).
//!
//! ```text
//! let mut pair = ExpertPair::new(&env, &cfg, seed)?;
//! while !env.done() {
//!     let (ev, ov) = pair.act(&env);
//!     env.step(ev.executed, ov.map(|o| o.executed));
//! }
//! ```

use crate::driver::{DriverInput, ExpertConfig, ExpertDriver, ExpertError, ExpertOutput, OtherVehicle, Priority};
use seg_world::Region;
use seg_world::{Env, Lot, Obb, Pose2, TaskType};
use std::sync::Arc;

/// The EV's and (types ii, iii) the OV's expert drivers for one episode.
#[derive(Debug)]
pub struct ExpertPair {
    pub ev: ExpertDriver,
    pub ov: Option<ExpertDriver>,
}

impl ExpertPair {
    /// Drivers for the episode `env` was just reset to. `cfg` drives the EV (its
    /// `epsilon` is the dataset's noise, seeded with `seed`); the OV gets
    /// [`ExpertConfig::ov`] whatever `cfg` says: the OV is part of the scene, and the
    /// graph's `ov_expert` node runs the default expert too.
    pub fn new(env: &Env, cfg: &ExpertConfig, seed: u64) -> Result<Self, ExpertError> {
        let params = &env.config().vehicle;
        let world = Arc::new(env.world().clone());
        let task = env.scenario().task_type;
        let (ev_prio, ov_prio) = match task {
            TaskType::I | TaskType::Ii => (Priority::Go, Priority::WaitForOther),
            TaskType::Iii => (Priority::WaitForOther, Priority::Go),
        };
        let ev_goal = params.rear_axle_from_center(&env.ev_target());
        let mut ev = ExpertDriver::new(cfg.clone(), params, world.clone(), ev_goal, ev_prio, seed)?;
        if let (Some(hold), Some(ov_slot), TaskType::Iii) = (cfg.hold_short, env.scenario().ov_slot, task) {
            let zone = sweep_zone(env.lot(), ov_slot, &env.lot().ov_start_region(), hold.clearance_m)
                .map_err(|e| ExpertError::Config(format!("hold zone: {e}")))?;
            ev.set_hold_zone(zone);
        }
        let ov = match env.ov_target() {
            Some(t) => {
                let ov_cfg = ExpertConfig::ov();
                let goal = params.rear_axle_from_center(&t);
                Some(ExpertDriver::new(ov_cfg, params, world, goal, ov_prio, seed ^ 0x9e37_79b9_7f4a_7c15)?)
            }
            None => None,
        };
        Ok(Self { ev, ov })
    }

    /// The driver of `agent` for the episode loaded in `env`, built as the in-process
    /// rollout builds it (noise seed [`seg_world::seeds::ego_noise_seed`] of the
    /// scenario's seed; `epsilon` is the EV's noise, the OV's driver runs without), as
    /// the expert nodes and the policy's evaluation (the OV, the shadow expert) use it.
    /// `None` for the OV of an episode without one.
    pub fn driver_for(agent: seg_world::Agent, env: &Env, epsilon: f64) -> Result<Option<ExpertDriver>, ExpertError> {
        Self::driver_with(agent, env, &ExpertConfig { epsilon, ..ExpertConfig::default() })
    }

    /// [`Self::driver_for`] with the EV's driver configured by `cfg` (e.g.
    /// [`ExpertConfig::labeller`]); the OV's is built from it as in [`Self::new`].
    pub fn driver_with(
        agent: seg_world::Agent,
        env: &Env,
        cfg: &ExpertConfig,
    ) -> Result<Option<ExpertDriver>, ExpertError> {
        let pair = Self::new(env, cfg, seg_world::seeds::ego_noise_seed(env.scenario().seed))?;
        Ok(match agent {
            seg_world::Agent::Ego => Some(pair.ev),
            seg_world::Agent::Ov => pair.ov,
        })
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

/// The region a car sweeps from its start `region` into `slot` (for the other car to
/// hold short of): along the aisle from the slot's and the start region's extents,
/// `clearance_m` further each way; across, the whole aisle and the slot's row.
pub fn sweep_zone(lot: &Lot, slot: u8, region: &Region, clearance_m: f64) -> Result<Obb, seg_world::SimError> {
    let s = lot.slot(slot)?;
    let corners = s.area().corners();
    let (sx0, sx1) = corners.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| (a.min(c[0]), b.max(c[0])));
    let (sy0, sy1) = corners.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| (a.min(c[1]), b.max(c[1])));
    let x0 = sx0.min(region.min[0]) - clearance_m;
    let x1 = sx1.max(region.max[0]) + clearance_m;
    let half_aisle = 0.5 * lot.config.aisle_width_m;
    let (y0, y1) = if s.center.y_m < 0.0 { (sy0, half_aisle) } else { (-half_aisle, sy1) };
    Ok(Obb::new(Pose2::new(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0), 0.5 * (x1 - x0), 0.5 * (y1 - y0)))
}
