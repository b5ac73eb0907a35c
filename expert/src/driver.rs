//! The expert driver: plans with Hybrid A*, tracks with the LQR tracker, applies the
//! paper's epsilon noise, and follows the priority rule between the two cars
//! (DESIGN.md §4, issue 3 items 3-5).
//!
//! One [`ExpertDriver`] per car and episode; call [`ExpertDriver::act`] once per tick
//! with the car's own state and what it sees of the other car:
//!
//! ```text
//! for each tick {
//!     ev_out = ev_driver.act(&input_ev);
//!     ov_out = ov_driver.act(&input_ov);
//!     status = env.step(ev_out.executed, Some(ov_out.executed));
//! }
//! ```
//!
//! Behaviour per tick:
//! - [`Priority::WaitForOther`] with a hold zone ([`ExpertDriver::set_hold_zone`]: the
//!   region the other car sweeps on its way from its start to its slot; the type iii EV
//!   of [`crate::ExpertPair`], [`ExpertConfig::hold_short`]): plans to its target at
//!   once, cuts the path before the first footprint that comes within
//!   [`HoldShortConfig::margin_m`] of the zone, and drives that part to its end, the
//!   hold pose. There it holds (full brake, wheels unchanged) until the other car is
//!   `parked`, then drives on along the rest of that first path (planned with a run-up
//!   into the slot), or, if the parked car is in its way, plans afresh with the parked
//!   car as an obstacle. A path that never
//!   comes near the zone is driven as by `Go`. A learner sees all of it: where the car
//!   stands (its own pose) and whether the other car is still in the aisle (its scan).
//! - [`Priority::WaitForOther`] without a zone (the type ii OV): drives like `Go`
//!   until the other car moves ([`ExpertConfig::yield_on_motion_mps`]; at once when
//!   that is `None`), then holds still until the other car is `parked`, then plans
//!   afresh with the parked car as an obstacle.
//! - [`Priority::Go`]: plans at once, with the other (waiting) car's footprint, inflated by
//!   `other_inflation_m`, as a static obstacle.
//! - Replans when the lateral or heading error exceeds its bound (e.g. after noisy
//!   actions), or when the next `blocked_lookahead_m` of the path, footprint by footprint,
//!   touch the other car's current box grown by `blocked_margin_m`. A replan first brakes
//!   to a standstill and then plans from where the car stands.
//! - A planning failure holds the car and retries every `plan_retry_interval_ticks`, at
//!   most `max_plan_attempts` times in a row; then the status is `Failed` (the car holds).
//!   Nothing here panics.

use crate::hybrid_astar::{PlanError, Planner, PlannerConfig};
use crate::noise::{BehaviourPolicy, HoldNoise, NoiseError, Selection};
use crate::path::Path;
use crate::tracker::{TrackError, TrackPhase, Tracker, TrackerConfig, TrackingErrors};
use seg_world::grid::ActionGrid;
use seg_world::{Action, Gear, Obb, Pose2, VehicleParams, VehicleState, World};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What the driver needs from a planner: [`Planner`] implements it; tests use fakes.
pub trait PathPlanner {
    type Error: std::error::Error;

    /// A collision-free path of rear-axle poses from `start` to `goal` among the world and
    /// `extra_obstacles`.
    fn plan(&mut self, world: &World, extra_obstacles: &[Obb], start: Pose2, goal: Pose2) -> Result<Path, Self::Error>;
}

impl PathPlanner for Planner {
    type Error = PlanError;

    fn plan(&mut self, world: &World, extra_obstacles: &[Obb], start: Pose2, goal: Pose2) -> Result<Path, PlanError> {
        Planner::plan(self, world, extra_obstacles, start, goal)
    }
}

/// Who goes first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Priority {
    /// Drive now; the other car waits.
    Go,
    /// Hold still until the other car has parked.
    WaitForOther,
}

/// The driver's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DriverStatus {
    /// Holding still until the other car has parked.
    Waiting,
    /// Braking to a standstill to (re)plan, or waiting to retry a failed plan.
    Planning,
    /// Following a path.
    Tracking,
    /// At the goal, holding.
    Done,
    /// Planning failed too often; holding still for the rest of the episode.
    Failed,
}

/// What the driver knows of the other car this tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OtherVehicle {
    pub state: VehicleState,
    /// Its body box (`VehicleParams::footprint` of its rear axle).
    pub footprint: Obb,
    /// Whether it has parked (the simulator's flag; it no longer moves).
    pub parked: bool,
}

/// The driver's input of one tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriverInput {
    pub tick: u32,
    pub time_s: f64,
    /// The car's own state (rear axle).
    pub own: VehicleState,
    /// The other car, if the episode has one.
    pub other: Option<OtherVehicle>,
}

/// The driver's output of one tick: everything the dataset records.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertOutput {
    /// The continuous proposal `a~_t`.
    pub proposal: Action,
    /// Grid index of `a*` (the projected proposal).
    pub expert_index: u16,
    /// `a*`.
    pub expert_action: Action,
    /// Grid index of the executed action.
    pub executed_index: u16,
    /// The action to execute (`a*`, or a uniform random grid action when `noise`).
    pub executed: Action,
    pub noise: bool,
    pub status: DriverStatus,
    /// Plans made after the first one.
    pub replans: u32,
    /// Tracking errors this tick (while a path is followed).
    pub tracking: Option<TrackingErrors>,
}

/// A speed limit where the path passes close to obstacles: wherever the car's footprint
/// grown by `margin_m` touches the world or the other car, the speed is at most
/// `speed_mps`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClearanceSpeed {
    pub margin_m: f64,
    pub speed_mps: f64,
}

/// Where a waiting car holds ([`ExpertConfig::hold_short`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldShortConfig {
    /// The hold zone reaches this far past the other car's target slot and start region
    /// along the aisle, m (the other car's manoeuvre swings out of its slot's width).
    pub clearance_m: f64,
    /// The held car's footprint stays at least this far from the zone, m.
    pub margin_m: f64,
    /// The hold pose is at least this far before the turn (|curvature| above
    /// [`Self::TURN_CURVATURE_1PM`]) at or next after the cut, m: setting off
    /// from a standstill straight into a full-lock turn swings wide (a noise-free
    /// collision with the neighbour's car in 1 of 500 type iii S15 episodes with 0).
    pub run_up_m: f64,
}

impl HoldShortConfig {
    /// The curvature above which a path point counts as turning, 1/m (a 20 m radius).
    pub const TURN_CURVATURE_1PM: f64 = 0.05;
}

impl Default for HoldShortConfig {
    fn default() -> Self {
        Self { clearance_m: 3.0, margin_m: 0.5, run_up_m: 2.0 }
    }
}

/// Settings of the expert driver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    pub planner: PlannerConfig,
    pub tracker: TrackerConfig,
    /// The action grid `a*` lives on.
    pub grid: ActionGrid,
    /// Probability per tick of executing a uniform random grid action (paper eq. 3).
    pub epsilon: f64,
    /// Whether the noise also applies while waiting for the other car (the paper's
    /// behaviour policy acts at every control step).
    pub noise_while_waiting: bool,
    /// Replan when the lateral error exceeds this, m.
    pub replan_lateral_error_m: f64,
    /// Replan when the heading error exceeds this, degrees.
    pub replan_heading_error_deg: f64,
    /// How far along the path ahead the other car's box is checked, m.
    pub blocked_lookahead_m: f64,
    /// Margin around the other car's box for the blocked-path check, m.
    pub blocked_margin_m: f64,
    /// Inflation of the other car's footprint as a planning obstacle, m (the planner adds
    /// its own safety margin on top). On failure the plan is retried uninflated.
    pub other_inflation_m: f64,
    /// Consecutive planning failures before giving up.
    pub max_plan_attempts: u32,
    /// Ticks between retries of a failed plan.
    pub plan_retry_interval_ticks: u32,
    /// Replans allowed per episode before giving up.
    pub max_replans: u32,
    /// Speed limits by clearance to obstacles (slower in tight spots, where a noisy action
    /// or a steering lag matters most); the tightest matching entry applies.
    pub clearance_speeds: Vec<ClearanceSpeed>,
    /// Standing still this close to the target counts as arrived without (re)planning, m.
    pub goal_position_tolerance_m: f64,
    /// ... with the yaw this close, degrees.
    pub goal_yaw_tolerance_deg: f64,
    /// A driver that must wait for the other car ([`Priority::WaitForOther`]) drives like
    /// [`Priority::Go`] until it sees the other car move (|v| at least this, m/s); only
    /// then does it yield: brake, hold until the other car has parked, and plan afresh.
    /// `None`: it holds from the first tick. Why: a learner sees the other car's
    /// priority only through its motion. With both cars at rest at tick 0, "hold" (type
    /// iii) and "go" (type ii) were two labels of one state, and a deterministic policy
    /// that picked "hold" deadlocked type ii, where the OV waits for the EV. The OV's
    /// driver keeps `None` (it never learns, and a yielding OV that waits from tick 0 is
    /// what tells the EV "go").
    pub yield_on_motion_mps: Option<f64>,
    /// A waiting car with a hold zone ([`crate::ExpertPair`]: the type iii EV) drives to a
    /// hold pose short of the zone the other car sweeps and waits there (see the module
    /// docs) instead of [`Self::yield_on_motion_mps`]'s stop where it sees the other car
    /// move. `None`: the old way for every waiting car. Why: in the old way the type iii
    /// EV set off at tick 0 and stopped a tick later, when the far OV moved by
    /// centimetres: one state with the labels "go" and "hold", decided on a speed the
    /// EV's lidar cannot see (issue 14).
    pub hold_short: Option<HoldShortConfig>,
    /// (Re)plan from a moving car instead of braking to a standstill first; the new
    /// path's speed profile starts from the car's speed when the path sets off in the
    /// direction the car moves (else from rest: the tracker brakes first). For an
    /// expert that labels the ticks another driver drives (DAgger,
    /// [`Self::labeller`]): that car never stops for the expert to plan, and a
    /// stop-first expert would label every tick after a deviation "full brake" (the
    /// first DAgger collection: 37 % of its ticks).
    pub replan_while_moving: bool,
    /// Bursts of a held action on top of `epsilon` ([`HoldNoise`], not the paper's; a
    /// late reaction whose states the expert then answers). `None` (the default): the
    /// paper's noise alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_noise: Option<HoldNoise>,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            // 0.8 of the steering limit (0.52 rad, a grid atom) instead of the planner's own
            // default 0.9: it leaves the tracker 0.13 rad to correct with on full-lock arcs,
            // which cut the collisions of the noisy (epsilon 0.2) expert by about 3x.
            planner: PlannerConfig { steer_fraction: 0.8, ..PlannerConfig::default() },
            // No standing pre-steer: the wheels turn while the car creeps. Standing
            // (`presteer_still_ticks` 3, the tracker's default) had a slightly higher
            // noisy TSR (expert/README.md), but a learner cannot imitate it: the
            // three standing ticks and the tick the car sets off are, to the policy, one
            // state with the labels "brake" and "go", and a policy that picks "brake"
            // never leaves its start (the first CQL and BC runs: TSR 0-4 %).
            tracker: TrackerConfig { presteer_still_ticks: 0, ..TrackerConfig::default() },
            grid: ActionGrid::default(),
            epsilon: 0.2,
            noise_while_waiting: true,
            replan_lateral_error_m: 0.5,
            replan_heading_error_deg: 20.0,
            blocked_lookahead_m: 6.0,
            blocked_margin_m: 0.2,
            other_inflation_m: 0.3,
            max_plan_attempts: 5,
            plan_retry_interval_ticks: 5,
            max_replans: 40,
            clearance_speeds: vec![
                ClearanceSpeed { margin_m: 0.15, speed_mps: 0.8 },
                ClearanceSpeed { margin_m: 0.3, speed_mps: 1.3 },
            ],
            goal_position_tolerance_m: 0.3,
            goal_yaw_tolerance_deg: 5.0,
            yield_on_motion_mps: Some(0.05),
            hold_short: Some(HoldShortConfig::default()),
            replan_while_moving: false,
            hold_noise: None,
        }
    }
}

/// Errors building a driver (acting never fails: failures become [`DriverStatus::Failed`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExpertError {
    #[error("invalid expert configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Planner(#[from] PlanError),
    #[error(transparent)]
    Tracker(#[from] TrackError),
    #[error(transparent)]
    Noise(#[from] NoiseError),
}

impl ExpertConfig {
    /// The noise-free expert as a labeller of another driver's ticks: it keeps to its
    /// plan as long as it can (the tracker's corrections back to the path are the labels
    /// up to 1.5 m and 60 degrees off it, three times the driving expert's replan
    /// thresholds), and beyond that replans from the moving car
    /// ([`Self::replan_while_moving`]), with no replan budget (giving up would label the
    /// rest of the episode "brake"). Why it keeps its plan: a fresh Hybrid A* plan from a
    /// nearby state can be another manoeuvre, and labels that switch manoeuvres where the
    /// driving expert's data commits to one are labels a regression averages away (the
    /// first replanning labeller: stage 1 at 10-20 % on validation, from 79 %).
    pub fn labeller() -> Self {
        Self {
            epsilon: 0.0,
            replan_while_moving: true,
            max_replans: u32::MAX,
            replan_lateral_error_m: 1.5,
            replan_heading_error_deg: 60.0,
            ..Self::default()
        }
    }

    /// The OV's driver: the default expert without noise, and in type ii waiting from the
    /// first tick (`yield_on_motion_mps` none).
    pub fn ov() -> Self {
        Self { epsilon: 0.0, hold_noise: None, yield_on_motion_mps: None, ..Self::default() }
    }

    /// These settings with the fields of `overrides` replaced, table by table (e.g.
    /// `[tracker.profile] decel_mps2 = 0.8`: the keys of this struct, nested as in TOML),
    /// then checked. An unknown key or a bad value is an error that names it.
    pub fn with_overrides(&self, overrides: &toml::Table) -> Result<Self, ExpertError> {
        if overrides.is_empty() {
            return Ok(self.clone());
        }
        let mut tree =
            toml::Value::try_from(self).map_err(|e| ExpertError::Config(format!("serialising the settings: {e}")))?;
        seg_common::params::merge(&mut tree, toml::Value::Table(overrides.clone()));
        let cfg: Self = tree.try_into().map_err(|e| ExpertError::Config(format!("overrides {overrides}: {e}")))?;
        cfg.validate()?;
        cfg.planner.validate()?;
        Ok(cfg)
    }

    /// Checks the driver's own settings and the tracker's (the planner checks its own).
    pub fn validate(&self) -> Result<(), ExpertError> {
        self.tracker.validate()?;
        for (name, v) in [
            ("replan_lateral_error_m", self.replan_lateral_error_m),
            ("replan_heading_error_deg", self.replan_heading_error_deg),
            ("blocked_lookahead_m", self.blocked_lookahead_m),
            ("goal_position_tolerance_m", self.goal_position_tolerance_m),
            ("goal_yaw_tolerance_deg", self.goal_yaw_tolerance_deg),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ExpertError::Config(format!("{name} must be > 0, got {v}")));
            }
        }
        if let Some(v) = self.yield_on_motion_mps
            && !(v.is_finite() && v > 0.0)
        {
            return Err(ExpertError::Config(format!("yield_on_motion_mps must be > 0, got {v}")));
        }
        if let Some(h) = &self.hold_short
            && ![h.clearance_m, h.margin_m, h.run_up_m].iter().all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(ExpertError::Config(format!("hold_short: every distance must be >= 0, got {h:?}")));
        }
        for (name, v) in [("blocked_margin_m", self.blocked_margin_m), ("other_inflation_m", self.other_inflation_m)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ExpertError::Config(format!("{name} must be >= 0, got {v}")));
            }
        }
        for c in &self.clearance_speeds {
            if !(c.margin_m.is_finite() && c.margin_m >= 0.0 && c.speed_mps.is_finite() && c.speed_mps > 0.0) {
                return Err(ExpertError::Config(format!("clearance_speeds: bad entry {c:?}")));
            }
        }
        if self.max_plan_attempts == 0 {
            return Err(ExpertError::Config("max_plan_attempts must be >= 1".into()));
        }
        if !(0.0..=1.0).contains(&self.epsilon) {
            return Err(ExpertError::Noise(NoiseError::Epsilon(self.epsilon)));
        }
        if let Some(h) = &self.hold_noise {
            h.validate()?;
        }
        Ok(())
    }
}

/// Why a new plan is needed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Replan {
    Tracking,
    Blocked,
    Fault,
}

/// The expert driver of one car for one episode.
#[derive(Debug)]
pub struct ExpertDriver<P: PathPlanner = Planner> {
    cfg: ExpertConfig,
    params: VehicleParams,
    world: Arc<World>,
    target: Pose2,
    priority: Priority,
    planner: P,
    policy: BehaviourPolicy,
    tracker: Option<Tracker>,
    status: DriverStatus,
    /// The wait for the other car is over (it parked, or there is none).
    released: bool,
    /// A `WaitForOther` driver has seen the other car move and yields to it.
    yielding: bool,
    /// The region the other car sweeps (a waiting driver holds short of it), until the
    /// wait is over or the first plan shows no conflict.
    hold_zone: Option<Obb>,
    /// Where the driver holds: the end of the first plan cut short of the zone.
    hold_goal: Option<Pose2>,
    /// The rest of that first plan, from the hold pose on, driven once the wait is over.
    hold_rest: Option<Path>,
    pending: Option<Replan>,
    plans: u32,
    replans: u32,
    failures: u32,
    retry_tick: Option<u32>,
    last_error: Option<String>,
    /// Consecutive ticks the car has been still (|v| < the tracker's stop speed) before
    /// this one.
    still_ticks: u32,
}

impl ExpertDriver<Planner> {
    /// A driver with the crate's Hybrid A* planner for the car with `params`, heading for
    /// the rear-axle pose `target` in `world`, with the noise generator seeded by `seed`.
    pub fn new(
        cfg: ExpertConfig,
        params: &VehicleParams,
        world: Arc<World>,
        target: Pose2,
        priority: Priority,
        seed: u64,
    ) -> Result<Self, ExpertError> {
        let planner = Planner::new(cfg.planner.clone(), params)?;
        Self::with_planner(planner, cfg, params, world, target, priority, seed)
    }
}

impl<P: PathPlanner> ExpertDriver<P> {
    /// A driver with another planner (`cfg.planner` is then unused).
    pub fn with_planner(
        planner: P,
        cfg: ExpertConfig,
        params: &VehicleParams,
        world: Arc<World>,
        target: Pose2,
        priority: Priority,
        seed: u64,
    ) -> Result<Self, ExpertError> {
        cfg.validate()?;
        params.validate().map_err(|e| ExpertError::Config(e.to_string()))?;
        let mut policy = BehaviourPolicy::new(cfg.grid, cfg.epsilon, seed)?;
        if let Some(hold) = cfg.hold_noise {
            policy = policy.with_hold(hold)?;
        }
        Ok(Self {
            cfg,
            params: params.clone(),
            world,
            target,
            priority,
            planner,
            policy,
            tracker: None,
            status: DriverStatus::Planning,
            released: priority == Priority::Go,
            yielding: false,
            hold_zone: None,
            hold_goal: None,
            hold_rest: None,
            pending: None,
            plans: 0,
            replans: 0,
            failures: 0,
            retry_tick: None,
            last_error: None,
            still_ticks: 0,
        })
    }

    /// Makes a [`Priority::WaitForOther`] driver hold short of `zone` (the region the
    /// other car sweeps) instead of yielding where it stands (module docs). Call it
    /// before the first tick; `margin_m` of [`ExpertConfig::hold_short`] applies (its
    /// default when that is `None`).
    pub fn set_hold_zone(&mut self, zone: Obb) {
        if self.priority == Priority::WaitForOther {
            self.hold_zone = Some(zone);
        }
    }

    /// The hold zone, while the driver still holds short of it.
    pub fn hold_zone(&self) -> Option<&Obb> {
        self.hold_zone.as_ref()
    }

    /// The hold pose (rear axle), once the first plan has set it and until the wait is over.
    pub fn hold_goal(&self) -> Option<Pose2> {
        self.hold_goal
    }

    fn hold_margin(&self) -> f64 {
        self.cfg.hold_short.unwrap_or_default().margin_m
    }

    fn hold_run_up(&self) -> f64 {
        self.cfg.hold_short.unwrap_or_default().run_up_m
    }

    /// The path being followed, if any.
    pub fn path(&self) -> Option<&Path> {
        self.tracker.as_ref().map(Tracker::path)
    }

    /// The tracker of the current path, if any.
    pub fn tracker(&self) -> Option<&Tracker> {
        self.tracker.as_ref()
    }

    pub fn status(&self) -> DriverStatus {
        self.status
    }

    pub fn priority(&self) -> Priority {
        self.priority
    }

    /// The rear-axle goal.
    pub fn target(&self) -> Pose2 {
        self.target
    }

    /// Plans made after the first one.
    pub fn replans(&self) -> u32 {
        self.replans
    }

    /// The last planning or tracking error, as text.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    pub fn config(&self) -> &ExpertConfig {
        &self.cfg
    }

    /// The planner (e.g. for its statistics).
    pub fn planner(&self) -> &P {
        &self.planner
    }

    /// One control step.
    pub fn act(&mut self, input: &DriverInput) -> ExpertOutput {
        let out = self.act_inner(input);
        let still = input.own.speed_mps.abs() < self.cfg.tracker.stop_speed_mps;
        self.still_ticks = if still { self.still_ticks.saturating_add(1) } else { 0 };
        out
    }

    fn act_inner(&mut self, input: &DriverInput) -> ExpertOutput {
        let own = input.own;
        let hold = self.hold(&own);
        if self.status == DriverStatus::Failed || (self.status == DriverStatus::Done && self.tracker.is_none()) {
            return self.output(hold, true, None);
        }
        if !self.released {
            match input.other {
                Some(o) if !o.parked && self.hold_zone.is_some() => {
                    if self.at_hold(&own) {
                        self.status = DriverStatus::Waiting;
                        return self.output(self.hold(&own), self.cfg.noise_while_waiting, None);
                    }
                    // Otherwise on to the hold pose: planned and tracked below.
                }
                Some(o) if !o.parked => {
                    let moves = self.cfg.yield_on_motion_mps.is_none_or(|v| o.state.speed_mps.abs() >= v);
                    if moves && !self.yielding {
                        // From here on the car yields; whatever it planned is stale once
                        // the other car has parked.
                        self.yielding = true;
                        self.tracker = None;
                        self.pending = None;
                    }
                    if self.yielding {
                        self.status = DriverStatus::Waiting;
                        return self.output(self.hold(&own), self.cfg.noise_while_waiting, None);
                    }
                }
                _ => {
                    self.released = true;
                    if self.hold_zone.take().is_some() && self.hold_goal.take().is_some() {
                        // The path to the hold pose is spent: on along the rest of the
                        // first plan if it is clear of the other car, else plan afresh.
                        self.tracker = None;
                        self.pending = None;
                        if let Some(rest) = self.hold_rest.take() {
                            self.resume(rest, input);
                        }
                    }
                }
            }
        }

        if self.pending.is_none()
            && let Some(out) = self.track(input)
        {
            return out;
        }
        if self.plans > 0 && self.replans >= self.cfg.max_replans {
            self.status = DriverStatus::Failed;
            self.last_error = Some(format!("gave up after {} replans", self.replans));
            return self.output(hold, true, None);
        }

        // (Re)plan: stand still first (unless `replan_while_moving`), then plan from where
        // the car is.
        self.status = DriverStatus::Planning;
        if !self.cfg.replan_while_moving && own.speed_mps.abs() >= self.cfg.tracker.stop_speed_mps {
            return self.output(hold, true, None);
        }
        if self.retry_tick.is_some_and(|t| input.tick < t) {
            return self.output(hold, true, None);
        }
        if self.at_target(&own) {
            self.status = DriverStatus::Done;
            self.tracker = None;
            self.pending = None;
            return self.output(hold, true, None);
        }
        match self.plan(input) {
            Ok(()) => self.track(input).unwrap_or_else(|| self.output(hold, true, None)),
            Err(msg) => {
                self.failures += 1;
                self.last_error = Some(msg);
                if self.failures >= self.cfg.max_plan_attempts {
                    self.status = DriverStatus::Failed;
                } else {
                    self.retry_tick = Some(input.tick.saturating_add(self.cfg.plan_retry_interval_ticks));
                }
                self.output(hold, true, None)
            }
        }
    }

    /// Follows the current path; `None` when there is none or a replan is needed now.
    fn track(&mut self, input: &DriverInput) -> Option<ExpertOutput> {
        let own = input.own;
        let tracker = self.tracker.as_ref()?;
        if self.status == DriverStatus::Done || tracker.is_done() {
            self.status = DriverStatus::Done;
            let hold = tracker.hold_action(&own);
            let errors = tracker.errors(&own);
            return Some(self.output(hold, true, Some(errors)));
        }
        let e = tracker.errors(&own);
        if e.lateral_m.abs() > self.cfg.replan_lateral_error_m
            || e.heading_rad.abs() > self.cfg.replan_heading_error_deg.to_radians()
        {
            self.pending = Some(Replan::Tracking);
            return None;
        }
        if let Some(other) = &input.other
            && self.path_blocked(tracker, &other.footprint)
        {
            self.pending = Some(Replan::Blocked);
            return None;
        }
        let step = self.tracker.as_mut().map(|t| t.step(&own))?;
        match step {
            Ok(step) => {
                self.status = if step.phase == TrackPhase::Done { DriverStatus::Done } else { DriverStatus::Tracking };
                Some(self.output(step.proposal, true, Some(step.errors)))
            }
            Err(err) => {
                self.last_error = Some(err.to_string());
                self.pending = Some(Replan::Fault);
                None
            }
        }
    }

    /// Whether the car's footprints along the next `blocked_lookahead_m` of the path touch
    /// the other car's box grown by `blocked_margin_m`.
    fn path_blocked(&self, tracker: &Tracker, other: &Obb) -> bool {
        let other = other.inflated(self.cfg.blocked_margin_m);
        let pts = &tracker.path().points;
        let from = tracker.nearest_point().min(pts.len().saturating_sub(1));
        let Some(s0) = pts.get(from).map(|p| p.s_m) else { return false };
        let mut last_s = f64::NEG_INFINITY;
        for p in &pts[from..] {
            if p.s_m > s0 + self.cfg.blocked_lookahead_m {
                break;
            }
            // Every ~0.25 m: the margin covers the car's motion in between.
            if p.s_m - last_s < 0.25 {
                continue;
            }
            last_s = p.s_m;
            if self.params.footprint(&p.pose).intersects(&other) {
                return true;
            }
        }
        false
    }

    /// A driver holding short has reached its hold pose: the path to it is done, or the
    /// car stands there, or (pushed by noise) it is already at the zone's margin.
    fn at_hold(&self, own: &VehicleState) -> bool {
        let (Some(zone), Some(goal)) = (self.hold_zone, self.hold_goal) else { return false };
        let still = own.speed_mps.abs() < self.cfg.tracker.stop_speed_mps;
        self.tracker.as_ref().is_some_and(Tracker::is_done)
            || (still && own.pose.distance(&goal) < self.cfg.goal_position_tolerance_m)
            || (still && self.params.footprint(&own.pose).inflated(self.hold_margin()).intersects(&zone))
    }

    /// Cuts the first plan of a driver holding short: the prefix of `path` before the
    /// first footprint within the margin of the zone (and [`HoldShortConfig::run_up_m`]
    /// before a turn that begins earlier), and the rest from its last point on (arc
    /// length from 0 again). `None`: the path keeps clear of the zone (no hold needed).
    /// A prefix of one point: hold where the car stands.
    fn cut_short(&self, path: &Path, zone: &Obb) -> Option<(Path, Path)> {
        let margin = self.hold_margin();
        let pts = &path.points;
        let first = pts.iter().position(|p| self.params.footprint(&p.pose).inflated(margin).intersects(zone))?;
        let mut keep = first.saturating_sub(1);
        // The turn at the cut (back to where it begins) or the next one after it: the car
        // stands at least the run-up before it.
        let turning = |p: &crate::path::PathPoint| p.curvature_1pm.abs() > HoldShortConfig::TURN_CURVATURE_1PM;
        let turn = if turning(&pts[keep]) {
            Some(pts[..=keep].iter().rposition(|p| !turning(p)).map_or(0, |i| i + 1))
        } else {
            pts[keep..].iter().position(turning).map(|i| keep + i)
        };
        if let Some(t) = turn
            && pts[t].s_m - pts[keep].s_m < self.hold_run_up()
        {
            let limit = pts[t].s_m - self.hold_run_up();
            keep = pts[..=keep].iter().rposition(|p| p.s_m <= limit).unwrap_or(0);
        }
        let s0 = path.points[keep].s_m;
        let rest = path.points[keep..].iter().map(|p| crate::path::PathPoint { s_m: p.s_m - s0, ..*p }).collect();
        Some((Path { points: path.points[..=keep].to_vec() }, Path { points: rest }))
    }

    /// Drives on along `rest` (the first plan after the hold pose) when the car stands
    /// at its start and the other car's inflated box keeps clear of it; otherwise leaves
    /// the driver without a path, so that it plans afresh.
    fn resume(&mut self, rest: Path, input: &DriverInput) {
        let Some(start) = rest.points.first() else { return };
        if rest.points.len() < 2 || input.own.pose.distance(&start.pose) > self.cfg.goal_position_tolerance_m {
            return;
        }
        let other = input.other.map(|o| o.footprint.inflated(self.cfg.other_inflation_m));
        if let Some(o) = &other
            && rest.points.iter().any(|p| self.params.footprint(&p.pose).intersects(o))
        {
            return;
        }
        let caps = self.clearance_caps(&rest, input.other.map(|o| o.footprint).as_ref());
        if let Ok(mut tracker) = Tracker::with_speed_caps(rest, &self.cfg.tracker, &self.params, 0.0, Some(&caps)) {
            tracker.set_still_ticks(self.still_ticks);
            self.tracker = Some(tracker);
            self.status = DriverStatus::Tracking;
        }
    }

    fn at_target(&self, own: &VehicleState) -> bool {
        own.pose.distance(&self.target) < self.cfg.goal_position_tolerance_m
            && own.pose.yaw_error(&self.target) < self.cfg.goal_yaw_tolerance_deg.to_radians()
    }

    /// Plans from the standing car; on success installs a new tracker. A driver holding
    /// short plans to its hold pose (its first plan: to the target, cut short).
    fn plan(&mut self, input: &DriverInput) -> Result<(), String> {
        let own = input.own;
        let other = input.other.map(|o| o.footprint);
        let goal = self.hold_goal.unwrap_or(self.target);
        let inflated: Vec<Obb> = other.iter().map(|b| b.inflated(self.cfg.other_inflation_m)).collect();
        let mut result = self.planner.plan(&self.world, &inflated, own.pose, goal);
        if result.is_err()
            && self.cfg.other_inflation_m > 0.0
            && let Some(b) = other
        {
            result = self.planner.plan(&self.world, &[b], own.pose, goal);
        }
        let mut path = result.map_err(|e| format!("planning from {:?}: {e}", own.pose))?;
        if let (Some(zone), None) = (self.hold_zone, self.hold_goal) {
            if let Some((short, rest)) = self.cut_short(&path, &zone) {
                let end = short.points.last().map_or(own.pose, |p| p.pose);
                self.hold_goal = Some(end);
                self.hold_rest = Some(rest);
                if short.points.len() < 2 {
                    // Already at the zone: hold where the car stands.
                    self.tracker = None;
                    self.pending = None;
                    self.status = DriverStatus::Waiting;
                    return Ok(());
                }
                path = short;
            } else {
                // The way to the target keeps clear of the other car's: go.
                self.hold_zone = None;
                self.released = true;
            }
        }
        let caps = self.clearance_caps(&path, other.as_ref());
        let start_speed = self.start_speed(&path, &own);
        let mut tracker = Tracker::with_speed_caps(path, &self.cfg.tracker, &self.params, start_speed, Some(&caps))
            .map_err(|e| e.to_string())?;
        tracker.set_still_ticks(self.still_ticks);
        if self.plans > 0 {
            self.replans += 1;
        }
        self.plans += 1;
        self.failures = 0;
        self.retry_tick = None;
        self.pending = None;
        self.tracker = Some(tracker);
        self.status = DriverStatus::Tracking;
        Ok(())
    }

    /// The speed a new path's profile starts from: 0 (the car stands: it plans only
    /// then), or with [`ExpertConfig::replan_while_moving`] the car's speed when the path
    /// sets off the way the car moves.
    fn start_speed(&self, path: &Path, own: &VehicleState) -> f64 {
        if !self.cfg.replan_while_moving {
            return 0.0;
        }
        let forward = path.points.first().is_none_or(|p| p.gear == Gear::Forward);
        if (own.speed_mps > 0.0) == forward { own.speed_mps.abs() } else { 0.0 }
    }

    /// Speed limit per path point from [`ExpertConfig::clearance_speeds`].
    fn clearance_caps(&self, path: &Path, other: Option<&Obb>) -> Vec<f64> {
        let mut table = self.cfg.clearance_speeds.clone();
        table.sort_by(|a, b| a.margin_m.total_cmp(&b.margin_m));
        path.points
            .iter()
            .map(|p| {
                let fp = self.params.footprint(&p.pose);
                table
                    .iter()
                    .find(|c| {
                        let grown = fp.inflated(c.margin_m);
                        self.world.collides(&grown) || other.is_some_and(|o| grown.intersects(o))
                    })
                    .map_or(f64::INFINITY, |c| c.speed_mps)
            })
            .collect()
    }

    /// Full brake, wheels where they are, current gear.
    fn hold(&self, own: &VehicleState) -> Action {
        if let Some(t) = &self.tracker {
            return t.hold_action(own);
        }
        let gear = if own.speed_mps < 0.0 { -1.0 } else { 1.0 };
        Action::new(-1.0, (own.steer_rad / self.params.max_steer_rad).clamp(-1.0, 1.0), gear)
    }

    fn output(&mut self, proposal: Action, allow_noise: bool, tracking: Option<TrackingErrors>) -> ExpertOutput {
        let sel: Selection = self.policy.select_masked(proposal, allow_noise);
        ExpertOutput {
            proposal: sel.proposal,
            expert_index: sel.expert_index,
            expert_action: sel.expert_action,
            executed_index: sel.executed_index,
            executed: sel.executed,
            noise: sel.noise,
            status: self.status,
            replans: self.replans,
            tracking,
        }
    }
}

#[cfg(test)]
mod tests;
