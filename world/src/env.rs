//! The in-process environment: one episode of one [`Scenario`], stepped tick by tick.
//!
//! A tick advances sim time by `dt_s`; within it both cars are integrated with
//! [`vehicle::substep`] over `substeps` equal sub-steps, and after *every* sub-step the
//! footprints are tested against the world and against each other (exact oriented boxes).
//! On the first colliding sub-step integration stops, the cars stay where they touched,
//! and the episode ends in [`Outcome::Collision`]. At 2.5 m/s and the default 10
//! sub-steps a car moves 2.5 cm between tests, so it cannot pass through a 0.3 m curb,
//! and a contact is reported at most one sub-step (0.01 s) after it happens.
//!
//! Episode end (DESIGN.md §2), checked after each tick in this order: a collision of
//! either car; the EV has stood still (`|v| <` `standstill_speed_mps`) for
//! `standstill_time_s` (10 ticks by default) with its centre within
//! `near_target_radius_m` of the slot centre -> success if the position error is below
//! `success_position_m` and the yaw error below `success_yaw_deg`, else target failure;
//! the time limit -> timeout.
//!
//! The OV is "parked" by the same standstill-near-target rule (no tolerances). From then
//! on it is frozen: its speed is set to 0 and its actions are ignored; it stays an
//! obstacle for the EV.

use crate::SimError;
use crate::geometry::{Obb, Pose2};
use crate::lot::{Lot, LotConfig};
use crate::metrics::{EpisodeResult, Outcome};
use crate::obstacles::{Agent, ObstacleKind, World};
use crate::reward::{self, RewardConfig, RewardTerms};
use crate::scenario::{Scenario, ScenarioConfig, TaskType};
use crate::vehicle::{self, Action, VehicleParams, VehicleState};
use serde::{Deserialize, Serialize};

/// Episode-end thresholds (DESIGN.md §2; paper §V; strict ones from E2E-Parking).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerminationConfig {
    /// A car is still when `|v|` is below this.
    pub standstill_speed_mps: f64,
    /// How long a car must stay still near its target to count as parked.
    pub standstill_time_s: f64,
    /// "Near the target": centre within this distance of the slot centre.
    pub near_target_radius_m: f64,
    /// Success needs a position error below this.
    pub success_position_m: f64,
    /// Success needs a yaw error below this.
    pub success_yaw_deg: f64,
    /// Strict success: lateral error (slot frame) below this.
    pub strict_lateral_m: f64,
    /// Strict success: longitudinal error (slot frame) below this.
    pub strict_longitudinal_m: f64,
    /// Strict success: yaw error below this.
    pub strict_yaw_deg: f64,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        Self {
            standstill_speed_mps: 0.05,
            standstill_time_s: 1.0,
            near_target_radius_m: 3.0,
            success_position_m: 1.2,
            success_yaw_deg: 15.0,
            strict_lateral_m: 0.6,
            strict_longitudinal_m: 1.0,
            strict_yaw_deg: 10.0,
        }
    }
}

impl TerminationConfig {
    /// Checks that every threshold is finite and positive.
    pub fn validate(&self) -> Result<(), SimError> {
        for (name, v) in [
            ("standstill_speed_mps", self.standstill_speed_mps),
            ("standstill_time_s", self.standstill_time_s),
            ("near_target_radius_m", self.near_target_radius_m),
            ("success_position_m", self.success_position_m),
            ("success_yaw_deg", self.success_yaw_deg),
            ("strict_lateral_m", self.strict_lateral_m),
            ("strict_longitudinal_m", self.strict_longitudinal_m),
            ("strict_yaw_deg", self.strict_yaw_deg),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!("termination.{name} must be > 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// Everything that defines the simulated world and its episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Lot geometry.
    pub lot: LotConfig,
    /// Both cars' parameters.
    pub vehicle: VehicleParams,
    /// Scenario generation.
    pub scenario: ScenarioConfig,
    /// Control period (one tick).
    pub dt_s: f64,
    /// Integration and collision sub-steps per tick.
    pub substeps: u32,
    /// Episode-end rules.
    pub termination: TerminationConfig,
    /// Reward constants.
    pub reward: RewardConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            lot: LotConfig::default(),
            vehicle: VehicleParams::default(),
            scenario: ScenarioConfig::default(),
            dt_s: 0.1,
            substeps: 10,
            termination: TerminationConfig::default(),
            reward: RewardConfig::default(),
        }
    }
}

impl EnvConfig {
    /// Checks every part; returns the built lot.
    pub fn validate(&self) -> Result<Lot, SimError> {
        let lot = Lot::new(self.lot.clone())?;
        self.vehicle.validate()?;
        self.scenario.validate(&lot, &self.vehicle)?;
        self.termination.validate()?;
        self.reward.validate()?;
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(SimError::Config(format!("dt_s must be > 0, got {}", self.dt_s)));
        }
        if !(1..=10_000).contains(&self.substeps) {
            return Err(SimError::Config(format!("substeps must be in 1..=10000, got {}", self.substeps)));
        }
        Ok(lot)
    }

    /// Number of ticks in `secs` (rounded up; `1e-9` tolerance for `k * dt`).
    pub fn ticks_in(&self, secs: f64) -> u64 {
        ((secs / self.dt_s - 1e-9).ceil().max(1.0)) as u64
    }
}

/// A contact between a driven car and something.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Collision {
    /// The car whose footprint touched. An EV-OV contact is reported as the EV's.
    pub agent: Agent,
    /// What it touched.
    pub with: ObstacleKind,
    /// The colliding sub-step within the tick, 1-based (the cars stopped there).
    pub substep: u32,
    /// Sim time of that sub-step.
    pub time_s: f64,
}

/// What one tick produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepStatus {
    /// Ticks since reset (0 right after reset).
    pub tick: u64,
    /// Sim time since reset, `tick * dt_s`.
    pub time_s: f64,
    /// The collision of this tick, if any.
    pub collision: Option<Collision>,
    /// The EV has completed its standstill near the target (this tick ends the episode).
    pub ev_parked: bool,
    /// The OV is parked (stays true once set).
    pub ov_parked: bool,
    /// The EV's centre is within `near_target_radius_m` of its slot centre.
    pub near_target: bool,
    /// Set on the tick the episode ends.
    pub done: Option<Outcome>,
    /// `r_g`, `r_p`, `r_c` of this tick (`r_u` needs the expert: [`reward::unsafe_penalty`]).
    pub reward: RewardTerms,
    /// Distance from the EV's centre to its slot centre.
    pub distance_to_target_m: f64,
    /// The SE(2) distance `d_t` of the progress reward.
    pub se2_distance_m: f64,
}

/// Safety margin added to the per-tick sweep bound (floating-point slack), metres.
const SWEEP_SLACK_M: f64 = 1e-6;

/// What an OV without a command does: brakes to standstill, wheels straightening.
pub const HOLD: Action = Action::new(-1.0, 0.0, 1.0);

/// The environment.
#[derive(Clone, Debug)]
pub struct Env {
    cfg: EnvConfig,
    lot: Lot,
    world: World,
    scenario: Scenario,
    ev: VehicleState,
    ov: Option<VehicleState>,
    ev_target: Pose2,
    ov_target: Option<Pose2>,
    tick: u64,
    limit_ticks: u64,
    standstill_ticks: u64,
    ev_still_ticks: u64,
    ov_still_ticks: u64,
    ov_parked: bool,
    d_total_m: f64,
    status: StepStatus,
    result: Option<EpisodeResult>,
    /// Per-tick broad phase: static obstacles each car can reach this tick.
    ev_candidates: Vec<u32>,
    ov_candidates: Vec<u32>,
}

impl Env {
    /// Validates `cfg` and resets to the scenario `(seed 0, type i, first EV candidate)`,
    /// so that the environment is always in a valid state; call [`Env::reset`] next.
    pub fn new(cfg: EnvConfig) -> Result<Env, SimError> {
        let lot = cfg.validate()?;
        let slot = cfg.scenario.ev_slot_candidates[0];
        let scenario = Scenario::generate_in(&lot, &cfg, 0, TaskType::I, slot)?;
        Self::with_scenario_in(cfg, lot, &scenario)
    }

    /// Validates `cfg` and resets to `scenario`.
    pub fn with_scenario(cfg: EnvConfig, scenario: &Scenario) -> Result<Env, SimError> {
        let lot = cfg.validate()?;
        Self::with_scenario_in(cfg, lot, scenario)
    }

    fn with_scenario_in(cfg: EnvConfig, lot: Lot, scenario: &Scenario) -> Result<Env, SimError> {
        let world = scenario.validate_in(&lot, &cfg.vehicle)?;
        let mut env = Env {
            world,
            scenario: scenario.clone(),
            ev: VehicleState::default(),
            ov: None,
            ev_target: Pose2::default(),
            ov_target: None,
            tick: 0,
            limit_ticks: 1,
            standstill_ticks: cfg.ticks_in(cfg.termination.standstill_time_s),
            ev_still_ticks: 0,
            ov_still_ticks: 0,
            ov_parked: false,
            d_total_m: 0.0,
            status: StepStatus {
                tick: 0,
                time_s: 0.0,
                collision: None,
                ev_parked: false,
                ov_parked: false,
                near_target: false,
                done: None,
                reward: RewardTerms::default(),
                distance_to_target_m: 0.0,
                se2_distance_m: 0.0,
            },
            result: None,
            ev_candidates: Vec::new(),
            ov_candidates: Vec::new(),
            cfg,
            lot,
        };
        env.reset(scenario)?;
        Ok(env)
    }

    /// Starts an episode of `scenario`: builds the world with its parked cars and puts
    /// the cars at rest at their starts. On error the environment is unchanged.
    pub fn reset(&mut self, scenario: &Scenario) -> Result<(), SimError> {
        let world = scenario.validate_in(&self.lot, &self.cfg.vehicle)?;
        let target = |s: u8| self.lot.slot(s).map(|slot| slot.center);
        let ev_target = target(scenario.ev_slot)?;
        let ov_target = scenario.ov_slot.map(target).transpose()?;
        self.world = world;
        self.scenario = scenario.clone();
        self.ev = VehicleState::at_rest(scenario.ev_start);
        self.ov = scenario.ov_start.map(VehicleState::at_rest);
        self.ev_target = ev_target;
        self.ov_target = ov_target;
        self.tick = 0;
        self.limit_ticks = self.cfg.ticks_in(scenario.time_limit_s);
        self.ev_still_ticks = 0;
        self.ov_still_ticks = 0;
        self.ov_parked = false;
        let center = self.ev_center();
        let d = reward::se2_distance(&self.cfg.reward, &center, &ev_target);
        self.d_total_m = d;
        let dist = center.distance(&ev_target);
        self.status = StepStatus {
            tick: 0,
            time_s: 0.0,
            collision: None,
            ev_parked: false,
            ov_parked: false,
            near_target: dist < self.cfg.termination.near_target_radius_m,
            done: None,
            reward: RewardTerms { goal: 0.0, progress: reward::progress(&self.cfg.reward, d, d), collision: 0.0 },
            distance_to_target_m: dist,
            se2_distance_m: d,
        };
        self.result = None;
        Ok(())
    }

    /// Advances one tick: the EV under `ev`, the OV (if any, and not yet parked) under
    /// `ov` (`None`: [`HOLD`]). After the episode has ended this changes nothing and
    /// returns the final status again.
    pub fn step(&mut self, ev: Action, ov: Option<Action>) -> StepStatus {
        if self.status.done.is_some() {
            return self.status.clone();
        }
        let params = &self.cfg.vehicle;
        let n = self.cfg.substeps;
        let h = self.cfg.dt_s / f64::from(n);
        let ov_action = ov.unwrap_or(HOLD);
        let ov_driven = self.ov.is_some() && !self.ov_parked;
        let (ev_v0, ov_v0) = (self.ev.speed_mps, self.ov.map_or(0.0, |o| o.speed_mps));
        let t0 = self.tick as f64 * self.cfg.dt_s;

        // Broad phase, once per tick: each footprint stays within its start AABB grown by
        // the sweep bound, so only obstacles overlapping that box can be touched, and the
        // EV-OV test is needed only if the two grown boxes overlap. The narrow phase per
        // sub-step below then gives exactly what testing every obstacle would.
        let sweep = params.footprint_sweep_bound_m(params.max_abs_speed_mps() * self.cfg.dt_s, self.ev.steer_rad)
            + SWEEP_SLACK_M;
        let grow = |b: ([f64; 2], [f64; 2]), m: f64| ([b.0[0] - m, b.0[1] - m], [b.1[0] + m, b.1[1] + m]);
        let ev_box = grow(params.footprint(&self.ev.pose).aabb(), sweep);
        let mut ev_cands = std::mem::take(&mut self.ev_candidates);
        let mut ov_cands = std::mem::take(&mut self.ov_candidates);
        self.world.candidates_into(ev_box.0, ev_box.1, &mut ev_cands);
        ov_cands.clear();
        let mut pair = false;
        if let Some(o) = &self.ov {
            let m = if ov_driven {
                params.footprint_sweep_bound_m(params.max_abs_speed_mps() * self.cfg.dt_s, o.steer_rad) + SWEEP_SLACK_M
            } else {
                0.0
            };
            let ov_box = grow(params.footprint(&o.pose).aabb(), m);
            if ov_driven {
                self.world.candidates_into(ov_box.0, ov_box.1, &mut ov_cands);
            }
            pair = !(ev_box.0[0] > ov_box.1[0]
                || ov_box.0[0] > ev_box.1[0]
                || ev_box.0[1] > ov_box.1[1]
                || ov_box.0[1] > ev_box.1[1]);
        }

        let mut collision = None;
        let mut done_substeps = n;
        for k in 1..=n {
            vehicle::substep(params, &mut self.ev, ev, h);
            if ov_driven && let Some(o) = self.ov.as_mut() {
                vehicle::substep(params, o, ov_action, h);
            }
            if let Some((agent, with)) = self.contact(&ev_cands, &ov_cands, pair) {
                collision = Some(Collision { agent, with, substep: k, time_s: t0 + f64::from(k) * h });
                done_substeps = k;
                break;
            }
        }
        self.ev_candidates = ev_cands;
        self.ov_candidates = ov_cands;
        let elapsed = f64::from(done_substeps) * h;
        self.ev.accel_mps2 = (self.ev.speed_mps - ev_v0) / elapsed;
        if ov_driven && let Some(o) = self.ov.as_mut() {
            o.accel_mps2 = (o.speed_mps - ov_v0) / elapsed;
        }
        self.tick += 1;
        let time_s = self.tick as f64 * self.cfg.dt_s;

        let term = &self.cfg.termination;
        let center = self.ev_center();
        let dist = center.distance(&self.ev_target);
        let near = dist < term.near_target_radius_m;
        let mut done = collision.map(|_| Outcome::Collision);
        let mut ev_parked = false;
        if done.is_none() {
            let still = self.ev.speed_mps.abs() < term.standstill_speed_mps;
            self.ev_still_ticks = if near && still { self.ev_still_ticks + 1 } else { 0 };
            if self.ev_still_ticks >= self.standstill_ticks {
                ev_parked = true;
                let ok = dist < term.success_position_m
                    && center.yaw_error(&self.ev_target).to_degrees() < term.success_yaw_deg;
                done = Some(if ok { Outcome::Success } else { Outcome::TargetFailure });
            }
            if ov_driven && let (Some(o), Some(t)) = (self.ov.as_mut(), self.ov_target) {
                let c = params.center_from_rear_axle(&o.pose);
                let ov_ok = c.distance(&t) < term.near_target_radius_m && o.speed_mps.abs() < term.standstill_speed_mps;
                self.ov_still_ticks = if ov_ok { self.ov_still_ticks + 1 } else { 0 };
                if self.ov_still_ticks >= self.standstill_ticks {
                    self.ov_parked = true;
                    o.speed_mps = 0.0;
                    o.accel_mps2 = 0.0;
                }
            }
            if done.is_none() && self.tick >= self.limit_ticks {
                done = Some(Outcome::Timeout);
            }
        }

        let rc = &self.cfg.reward;
        let d = reward::se2_distance(rc, &center, &self.ev_target);
        let ev_hit = collision.is_some_and(|c| c.agent == Agent::Ego);
        self.status = StepStatus {
            tick: self.tick,
            time_s,
            collision,
            ev_parked,
            ov_parked: self.ov_parked,
            near_target: near,
            done,
            reward: RewardTerms {
                goal: reward::goal(rc, done == Some(Outcome::Success)),
                progress: reward::progress(rc, d, self.d_total_m),
                collision: reward::collision(rc, ev_hit),
            },
            distance_to_target_m: dist,
            se2_distance_m: d,
        };
        if let Some(outcome) = done {
            self.result = Some(self.make_result(outcome, collision, time_s));
        }
        self.status.clone()
    }

    /// The first contact in the current state: EV vs world, EV vs OV, then OV vs world,
    /// over the tick's broad-phase candidates (`pair`: whether EV-OV contact is possible;
    /// a frozen OV has no candidates: it was clear when it stopped).
    fn contact(&self, ev_cands: &[u32], ov_cands: &[u32], pair: bool) -> Option<(Agent, ObstacleKind)> {
        if ev_cands.is_empty() && ov_cands.is_empty() && !pair {
            return None;
        }
        let p = &self.cfg.vehicle;
        let ev = p.footprint(&self.ev.pose);
        if let Some(o) = self.world.first_collision_among(&ev, ev_cands) {
            return Some((Agent::Ego, o.kind));
        }
        if let Some(ov) = &self.ov
            && (pair || !ov_cands.is_empty())
        {
            let ov = p.footprint(&ov.pose);
            if pair && ev.intersects(&ov) {
                return Some((Agent::Ego, ObstacleKind::Vehicle(Agent::Ov)));
            }
            if let Some(o) = self.world.first_collision_among(&ov, ov_cands) {
                return Some((Agent::Ov, o.kind));
            }
        }
        None
    }

    fn make_result(&self, outcome: Outcome, collision: Option<Collision>, time_s: f64) -> EpisodeResult {
        let term = &self.cfg.termination;
        let center = self.ev_center();
        let rel = self.ev_target.relative(&center);
        let yaw_error_deg = center.yaw_error(&self.ev_target).to_degrees();
        EpisodeResult {
            seed: self.scenario.seed,
            task_type: self.scenario.task_type,
            ev_slot: self.scenario.ev_slot,
            outcome,
            collision,
            position_error_m: center.distance(&self.ev_target),
            yaw_error_deg,
            lateral_error_m: rel.y_m,
            longitudinal_error_m: rel.x_m,
            strict_success: outcome == Outcome::Success
                && rel.y_m.abs() < term.strict_lateral_m
                && rel.x_m.abs() < term.strict_longitudinal_m
                && yaw_error_deg < term.strict_yaw_deg,
            duration_s: time_s,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The lot (slots, walls, start regions).
    pub fn lot(&self) -> &Lot {
        &self.lot
    }

    /// The static world of the current episode (walls and parked cars).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The current episode's scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The EV's state (rear axle).
    pub fn ev(&self) -> &VehicleState {
        &self.ev
    }

    /// The OV's state, if the episode has one.
    pub fn ov(&self) -> Option<&VehicleState> {
        self.ov.as_ref()
    }

    /// The EV's box-centre pose.
    pub fn ev_center(&self) -> Pose2 {
        self.cfg.vehicle.center_from_rear_axle(&self.ev.pose)
    }

    /// The EV's footprint.
    pub fn ev_footprint(&self) -> Obb {
        self.cfg.vehicle.footprint(&self.ev.pose)
    }

    /// The OV's footprint, if the episode has one.
    pub fn ov_footprint(&self) -> Option<Obb> {
        self.ov.map(|o| self.cfg.vehicle.footprint(&o.pose))
    }

    /// The EV's target: car centre at the slot centre, nose-in heading.
    pub fn ev_target(&self) -> Pose2 {
        self.ev_target
    }

    /// The OV's target, if the episode has an OV.
    pub fn ov_target(&self) -> Option<Pose2> {
        self.ov_target
    }

    /// Sim time since reset.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.cfg.dt_s
    }

    /// Ticks since reset.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Whether the episode has ended.
    pub fn done(&self) -> bool {
        self.status.done.is_some()
    }

    /// How the episode ended, once it has.
    pub fn outcome(&self) -> Option<Outcome> {
        self.status.done
    }

    /// Whether the EV has parked (its standstill completed; the episode is over).
    pub fn ev_parked(&self) -> bool {
        self.status.ev_parked
    }

    /// Whether the OV has parked (what the EV's expert waits for in type iii).
    pub fn ov_parked(&self) -> bool {
        self.ov_parked
    }

    /// The last tick's status (after reset: tick 0).
    pub fn status(&self) -> &StepStatus {
        &self.status
    }

    /// `d_total`: the SE(2) distance at the episode start.
    pub fn initial_distance_m(&self) -> f64 {
        self.d_total_m
    }

    /// The finished episode's result; `None` while it runs.
    pub fn episode_result(&self) -> Option<&EpisodeResult> {
        self.result.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_env_runs_an_episode_to_its_end() {
        let mut env = Env::new(EnvConfig::default()).unwrap();
        let cfg = env.config().clone();
        let sc = Scenario::generate(&cfg, 7, TaskType::Iii, 15).unwrap();
        env.reset(&sc).unwrap();
        assert_eq!(env.tick(), 0);
        assert!(env.ov().is_some());
        let mut last = env.status().clone();
        while !env.done() {
            last = env.step(Action::new(0.3, 0.0, 1.0), Some(Action::new(0.3, 0.0, 1.0)));
        }
        assert!(last.done.is_some());
        assert!(env.episode_result().is_some());
        // Stepping after the end changes nothing.
        assert_eq!(env.step(Action::new(1.0, 0.0, 1.0), None), last);
    }

    #[test]
    fn config_serde_defaults_and_validation() {
        let d = EnvConfig::default();
        let json = serde_json::to_string(&d).unwrap();
        assert_eq!(serde_json::from_str::<EnvConfig>(&json).unwrap(), d);
        // Partial configs fill in the defaults; unknown keys are errors naming the key.
        let c: EnvConfig = serde_json::from_str(r#"{"dt_s": 0.05, "reward": {"c_goal": 50.0}}"#).unwrap();
        assert_eq!((c.dt_s, c.reward.c_goal, c.substeps), (0.05, 50.0, 10));
        let e = serde_json::from_str::<EnvConfig>(r#"{"termination": {"standstill_s": 2.0}}"#).unwrap_err();
        assert!(e.to_string().contains("standstill_s"), "{e}");
        for (bad, key) in [
            (EnvConfig { dt_s: 0.0, ..d.clone() }, "dt_s"),
            (EnvConfig { substeps: 0, ..d.clone() }, "substeps"),
            (
                EnvConfig {
                    termination: TerminationConfig { success_yaw_deg: -1.0, ..TerminationConfig::default() },
                    ..d.clone()
                },
                "success_yaw_deg",
            ),
        ] {
            let e = Env::new(bad).unwrap_err();
            assert!(e.to_string().contains(key), "{e}");
        }
        assert_eq!(d.ticks_in(1.0), 10);
        assert_eq!(d.ticks_in(45.0), 450);
        assert_eq!(d.ticks_in(60.0), 600);
    }
}
