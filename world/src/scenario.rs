//! Scenarios (paper §V, DESIGN.md §2): where the EV and the OV start, which slots they
//! target and where the static cars stand. A scenario is fully determined by
//! `(seed, task type, EV slot)` and the [`EnvConfig`].
//!
//! Random numbers come from one `ChaCha8Rng` seeded with the scenario seed, drawn in a
//! fixed order whatever the task type and slot: EV start (2 draws), OV start and target
//! (3 draws, also for type i), then 4 draws per slot S1..S32 for the parked car's
//! jitter and orientation (also for the slots left empty). So the same seed gives the
//! same EV start and the same parked cars for every task type and target slot: the
//! evaluation compares task types and slots on common random numbers.

use crate::SimError;
use crate::env::EnvConfig;
use crate::geometry::{Pose2, wrap_angle};
use crate::lot::Lot;
use crate::obstacles::World;
use crate::vehicle::VehicleParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

/// The paper's three task types (§V, Fig. 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskType {
    /// The EV alone.
    I,
    /// OV present with low priority: it waits until the EV has parked.
    Ii,
    /// OV present with high priority: it goes first, the EV must wait.
    Iii,
}

impl TaskType {
    /// All task types, in order.
    pub const ALL: [TaskType; 3] = [TaskType::I, TaskType::Ii, TaskType::Iii];

    /// Whether an OV takes part.
    pub fn has_ov(self) -> bool {
        !matches!(self, TaskType::I)
    }

    /// Whether the OV goes first (type iii).
    pub fn ov_has_priority(self) -> bool {
        matches!(self, TaskType::Iii)
    }

    /// The lowercase roman numeral: `"i"`, `"ii"`, `"iii"`.
    pub fn as_str(self) -> &'static str {
        match self {
            TaskType::I => "i",
            TaskType::Ii => "ii",
            TaskType::Iii => "iii",
        }
    }
}

impl fmt::Display for TaskType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TaskType {
    type Err = SimError;

    /// Parses `i`, `ii`, `iii` (any case).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "i" => Ok(TaskType::I),
            "ii" => Ok(TaskType::Ii),
            "iii" => Ok(TaskType::Iii),
            _ => Err(SimError::BadTaskType(s.to_string())),
        }
    }
}

/// How scenarios are drawn. Defaults follow the paper's data collection (§V).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// EV target slots that [`Scenario::sample`] draws from (the paper's in-distribution
    /// slots S15, S16). [`Scenario::generate`] takes the slot explicitly and accepts any.
    pub ev_slot_candidates: Vec<u8>,
    /// OV target slots; the OV's target is drawn uniformly from these minus the EV's slot.
    pub ov_slot_candidates: Vec<u8>,
    /// Parked cars' lateral (across the slot) offset is uniform in `±` this.
    pub parked_lateral_jitter_m: f64,
    /// Parked cars' longitudinal (along the slot) offset is uniform in `±` this.
    pub parked_longitudinal_jitter_m: f64,
    /// Parked cars' yaw offset is uniform in `±` this.
    pub parked_yaw_jitter_deg: f64,
    /// Probability that a parked car stands nose-out (else nose-in).
    pub parked_nose_out_probability: f64,
    /// Time limit of type i episodes.
    pub time_limit_i_s: f64,
    /// Time limit of type ii episodes.
    pub time_limit_ii_s: f64,
    /// Time limit of type iii episodes (longer: the EV waits for the OV).
    pub time_limit_iii_s: f64,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            ev_slot_candidates: vec![15, 16],
            ov_slot_candidates: vec![17, 18],
            parked_lateral_jitter_m: 0.15,
            parked_longitudinal_jitter_m: 0.25,
            parked_yaw_jitter_deg: 3.0,
            parked_nose_out_probability: 0.5,
            time_limit_i_s: 45.0,
            time_limit_ii_s: 45.0,
            time_limit_iii_s: 60.0,
        }
    }
}

impl ScenarioConfig {
    /// The time limit of an episode of `task_type`.
    pub fn time_limit_s(&self, task_type: TaskType) -> f64 {
        match task_type {
            TaskType::I => self.time_limit_i_s,
            TaskType::Ii => self.time_limit_ii_s,
            TaskType::Iii => self.time_limit_iii_s,
        }
    }

    /// Checks slot numbers against the lot and that every jittered parked car stays
    /// strictly inside its slot (so parked cars never touch each other or an aisle car).
    pub fn validate(&self, lot: &Lot, vehicle: &VehicleParams) -> Result<(), SimError> {
        for (name, list) in
            [("ev_slot_candidates", &self.ev_slot_candidates), ("ov_slot_candidates", &self.ov_slot_candidates)]
        {
            if list.is_empty() {
                return Err(SimError::Config(format!("scenario.{name} must not be empty")));
            }
            for (i, &s) in list.iter().enumerate() {
                lot.slot(s).map_err(|e| SimError::Config(format!("scenario.{name}: {e}")))?;
                if list[..i].contains(&s) {
                    return Err(SimError::Config(format!("scenario.{name}: S{s} is listed twice")));
                }
            }
        }
        for (name, v) in [
            ("parked_lateral_jitter_m", self.parked_lateral_jitter_m),
            ("parked_longitudinal_jitter_m", self.parked_longitudinal_jitter_m),
            ("parked_yaw_jitter_deg", self.parked_yaw_jitter_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Config(format!("scenario.{name} must be >= 0, got {v}")));
            }
        }
        let p = self.parked_nose_out_probability;
        if !(0.0..=1.0).contains(&p) {
            return Err(SimError::Config(format!("scenario.parked_nose_out_probability must be in [0, 1], got {p}")));
        }
        for t in TaskType::ALL {
            let v = self.time_limit_s(t);
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!("scenario.time_limit_{t}_s must be > 0, got {v}")));
            }
        }
        if self.parked_yaw_jitter_deg >= 45.0 {
            return Err(SimError::Config("scenario.parked_yaw_jitter_deg must be < 45".into()));
        }
        let (s, c) = self.parked_yaw_jitter_deg.to_radians().sin_cos();
        let (hl, hw) = (0.5 * vehicle.length_m, 0.5 * vehicle.width_m);
        let across = self.parked_lateral_jitter_m + hw * c + hl * s;
        let along = self.parked_longitudinal_jitter_m + hl * c + hw * s;
        let cfg = &lot.config;
        if across >= 0.5 * cfg.slot_width_m || along >= 0.5 * cfg.slot_depth_m {
            return Err(SimError::Config(format!(
                "scenario: a jittered parked car may leave its slot (half extents {across:.3} m x {along:.3} m \
                 vs slot {:.3} m x {:.3} m); reduce the jitter or enlarge the slots",
                0.5 * cfg.slot_width_m,
                0.5 * cfg.slot_depth_m
            )));
        }
        Ok(())
    }
}

/// One episode's initial conditions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The seed it was generated from (0 for hand-made scenarios, by convention).
    pub seed: u64,
    /// Task type: whether an OV takes part and who goes first.
    pub task_type: TaskType,
    /// The EV's target slot, 1-based.
    pub ev_slot: u8,
    /// The OV's target slot (`Some` exactly when the task type has an OV).
    pub ov_slot: Option<u8>,
    /// EV start, rear-axle pose (at rest, straight wheels).
    pub ev_start: Pose2,
    /// OV start, rear-axle pose (at rest, straight wheels).
    pub ov_start: Option<Pose2>,
    /// Static cars: `(slot, car centre pose)`, in slot order.
    pub parked: Vec<(u8, Pose2)>,
    /// Episode time limit.
    pub time_limit_s: f64,
}

impl Scenario {
    /// Generates the scenario of `(seed, task_type, ev_slot)`: the EV's centre uniform in
    /// the EV start region facing east, the OV's (types ii, iii) uniform in the OV start
    /// region facing west with its target drawn from the candidates other than `ev_slot`,
    /// and a jittered parked car, nose-in or nose-out, in every other slot.
    ///
    /// Any `ev_slot` of the lot works; the result is checked to be collision-free.
    pub fn generate(cfg: &EnvConfig, seed: u64, task_type: TaskType, ev_slot: u8) -> Result<Scenario, SimError> {
        let lot = Lot::new(cfg.lot.clone())?;
        Self::generate_in(&lot, cfg, seed, task_type, ev_slot)
    }

    /// As [`Scenario::generate`], with the EV slot drawn from
    /// `cfg.scenario.ev_slot_candidates` (by a separate RNG stream of the same seed, so
    /// that the rest of the scenario equals `generate` with that slot).
    pub fn sample(cfg: &EnvConfig, seed: u64, task_type: TaskType) -> Result<Scenario, SimError> {
        let c = &cfg.scenario.ev_slot_candidates;
        if c.is_empty() {
            return Err(SimError::Config("scenario.ev_slot_candidates must not be empty".into()));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        let slot = c[pick(rng.random::<f64>(), c.len())];
        Self::generate(cfg, seed, task_type, slot)
    }

    /// [`Scenario::generate`] on an already built lot (the environment's).
    pub(crate) fn generate_in(
        lot: &Lot,
        cfg: &EnvConfig,
        seed: u64,
        task_type: TaskType,
        ev_slot: u8,
    ) -> Result<Scenario, SimError> {
        let sc = &cfg.scenario;
        let veh = &cfg.vehicle;
        lot.slot(ev_slot)?;
        let ov_choices: Vec<u8> = sc.ov_slot_candidates.iter().copied().filter(|&s| s != ev_slot).collect();
        if task_type.has_ov() && ov_choices.is_empty() {
            return Err(SimError::Scenario(format!(
                "no OV target slot left: scenario.ov_slot_candidates {:?} minus the EV's S{ev_slot}",
                sc.ov_slot_candidates
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);

        let evr = lot.ev_start_region();
        let ev_c = evr.lerp(rng.random(), rng.random());
        let ev_start = veh.rear_axle_from_center(&Pose2::new(ev_c[0], ev_c[1], evr.yaw_rad));

        let ovr = lot.ov_start_region();
        let ov_c = ovr.lerp(rng.random(), rng.random());
        let ov_u: f64 = rng.random();
        let (ov_slot, ov_start) = if task_type.has_ov() {
            let slot = ov_choices[pick(ov_u, ov_choices.len())];
            (Some(slot), Some(veh.rear_axle_from_center(&Pose2::new(ov_c[0], ov_c[1], ovr.yaw_rad))))
        } else {
            (None, None)
        };

        let yaw_j = sc.parked_yaw_jitter_deg.to_radians();
        let mut parked = Vec::with_capacity(lot.slots().len());
        for slot in lot.slots() {
            let lat = (2.0 * rng.random::<f64>() - 1.0) * sc.parked_lateral_jitter_m;
            let lon = (2.0 * rng.random::<f64>() - 1.0) * sc.parked_longitudinal_jitter_m;
            let dyaw = (2.0 * rng.random::<f64>() - 1.0) * yaw_j;
            let nose_out = rng.random::<f64>() < sc.parked_nose_out_probability;
            if slot.index == ev_slot || Some(slot.index) == ov_slot {
                continue;
            }
            let p = slot.center.transform_point([lon, lat]);
            let yaw = slot.center.yaw_rad + dyaw + if nose_out { PI } else { 0.0 };
            parked.push((slot.index, Pose2::new(p[0], p[1], wrap_angle(yaw))));
        }

        let s = Scenario {
            seed,
            task_type,
            ev_slot,
            ov_slot,
            ev_start,
            ov_start,
            parked,
            time_limit_s: sc.time_limit_s(task_type),
        };
        s.validate_in(lot, veh)?;
        Ok(s)
    }

    /// Checks the scenario against a configuration: slots exist, the OV is there exactly
    /// for types ii and iii, no car stands in a target slot, and nothing collides.
    pub fn validate(&self, cfg: &EnvConfig) -> Result<(), SimError> {
        let lot = Lot::new(cfg.lot.clone())?;
        self.validate_in(&lot, &cfg.vehicle).map(|_| ())
    }

    /// [`Scenario::validate`] on a built lot; returns the world it built for the check.
    pub(crate) fn validate_in(&self, lot: &Lot, veh: &VehicleParams) -> Result<World, SimError> {
        let bad = |m: String| Err(SimError::Scenario(m));
        lot.slot(self.ev_slot)?;
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return bad(format!("time_limit_s must be > 0, got {}", self.time_limit_s));
        }
        match (self.task_type.has_ov(), self.ov_slot, self.ov_start) {
            (true, Some(s), Some(_)) => {
                lot.slot(s)?;
                if s == self.ev_slot {
                    return bad(format!("the EV and the OV both target S{s}"));
                }
            }
            (false, None, None) => {}
            _ => {
                return bad(format!(
                    "task type {} {} an OV, but ov_slot is {:?} and ov_start is {}",
                    self.task_type,
                    if self.task_type.has_ov() { "needs" } else { "has no" },
                    self.ov_slot,
                    if self.ov_start.is_some() { "set" } else { "unset" }
                ));
            }
        }
        let finite = |p: &Pose2| p.x_m.is_finite() && p.y_m.is_finite() && p.yaw_rad.is_finite();
        if !finite(&self.ev_start) || !self.ov_start.as_ref().is_none_or(finite) {
            return bad("a start pose is not finite".into());
        }
        let mut seen = vec![false; lot.slots().len() + 1];
        let mut boxes = Vec::with_capacity(self.parked.len());
        for (slot, pose) in &self.parked {
            lot.slot(*slot)?;
            if *slot == self.ev_slot || Some(*slot) == self.ov_slot {
                return bad(format!("a parked car stands in the target slot S{slot}"));
            }
            if std::mem::replace(&mut seen[usize::from(*slot)], true) {
                return bad(format!("two parked cars in S{slot}"));
            }
            if !finite(pose) {
                return bad(format!("the parked car in S{slot} has a non-finite pose"));
            }
            boxes.push((*slot, veh.footprint_at_center(pose)));
        }
        let world = World::new(lot.clone(), &boxes);
        let ev = veh.footprint(&self.ev_start);
        if let Some(o) = world.first_collision(&ev) {
            return bad(format!("the EV starts in collision with {:?}", o.kind));
        }
        if let Some(ov_start) = &self.ov_start {
            let ov = veh.footprint(ov_start);
            if let Some(o) = world.first_collision(&ov) {
                return bad(format!("the OV starts in collision with {:?}", o.kind));
            }
            if ev.intersects(&ov) {
                return bad("the EV and the OV start in collision".into());
            }
        }
        Ok(world)
    }
}

/// Index `floor(u * n)` for `u` in `[0, 1)`, clamped to `n - 1`.
fn pick(u: f64, n: usize) -> usize {
    ((u * n as f64) as usize).min(n.saturating_sub(1))
}
