//! Planning fixtures shared by the planner's tests and benchmark (and handy for anyone who
//! wants a full lot without a scenario): a lot with a parked car in every other slot,
//! start and goal poses, and an independent dense collision check of a finished path with
//! the world's own parry2d test.

use crate::path::Path;
use seg_world::env::{Env, EnvConfig};
use seg_world::scenario::{Scenario, TaskType};
use seg_world::{Lot, LotConfig, Obb, Pose2, SimError, VehicleParams, World, wrap_angle};

/// A small deterministic generator (splitmix64) for jitter, so fixtures need no RNG crate:
/// the state steps by the golden-ratio constant, each output is the project's one
/// `SplitMix64` finaliser ([`seg_world::seeds::mix64`]) of the state before the step.
#[derive(Clone, Debug)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        let out = seg_world::seeds::mix64(self.0);
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        out
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// The default lot.
pub fn default_lot() -> Lot {
    // The default configuration is valid by construction (tested in seg-world).
    Lot::new(LotConfig::default()).unwrap_or_else(|e| unreachable!("default lot: {e}"))
}

/// The world with a car parked in every slot except `empty`. With `jitter_seed`, each
/// parked car is displaced by up to 0.15 m along and 0.1 m across its slot and turned
/// by up to 2 deg (DESIGN.md §2: "small random pose jitter").
pub fn parked_world(lot: &Lot, params: &VehicleParams, empty: &[u8], jitter_seed: Option<u64>) -> World {
    let mut rng = jitter_seed.map(SplitMix);
    let parked: Vec<(u8, Obb)> = lot
        .slots()
        .iter()
        .filter(|s| !empty.contains(&s.index))
        .map(|s| {
            let mut c = s.center;
            if let Some(r) = rng.as_mut() {
                let along = r.uniform(-0.15, 0.15);
                let across = r.uniform(-0.1, 0.1);
                let (sy, cy) = c.yaw_rad.sin_cos();
                c = Pose2::new(
                    c.x_m + along * cy - across * sy,
                    c.y_m + along * sy + across * cy,
                    c.yaw_rad + r.uniform(-2f64.to_radians(), 2f64.to_radians()),
                );
            }
            (s.index, params.footprint(&params.rear_axle_from_center(&c)))
        })
        .collect();
    World::new(lot.clone(), &parked)
}

/// The planner goal of slot `index`: the rear axle of a car centred in the slot, nose in.
pub fn slot_goal(lot: &Lot, params: &VehicleParams, index: u8) -> Option<Pose2> {
    lot.slot(index).ok().map(|s| params.rear_axle_from_center(&s.center))
}

/// `nu x nv` rear-axle start poses whose car centres span the EV start region (facing
/// east), corners included.
pub fn ev_starts(lot: &Lot, params: &VehicleParams, nu: usize, nv: usize) -> Vec<Pose2> {
    region_starts(&lot.ev_start_region(), params, nu, nv)
}

/// The same for the OV start region (facing west).
pub fn ov_starts(lot: &Lot, params: &VehicleParams, nu: usize, nv: usize) -> Vec<Pose2> {
    region_starts(&lot.ov_start_region(), params, nu, nv)
}

fn region_starts(region: &seg_world::Region, params: &VehicleParams, nu: usize, nv: usize) -> Vec<Pose2> {
    let frac = |i: usize, n: usize| if n <= 1 { 0.5 } else { i as f64 / (n - 1) as f64 };
    let mut out = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            let c = region.lerp(frac(i, nu), frac(j, nv));
            out.push(params.rear_axle_from_center(&Pose2::new(c[0], c[1], region.yaw_rad)));
        }
    }
    out
}

/// One planning problem of a world scenario.
#[derive(Clone, Debug)]
pub struct Problem {
    /// What is planned, e.g. `"seed 3 type ii: EV -> S16 (OV waiting)"`.
    pub what: String,
    pub world: World,
    /// Other vehicles standing still meanwhile (footprints).
    pub extra: Vec<Obb>,
    /// Rear-axle poses.
    pub start: Pose2,
    pub goal: Pose2,
}

/// The plans an expert makes in the scenario `(seed, task_type, ev_slot)` of the world
/// crate, in the order they happen: type i, the EV alone; type ii, the EV while the OV
/// waits at its start, then the OV with the EV parked; type iii, the OV while the EV
/// waits at its start, then the EV with the OV parked.
pub fn scenario_problems(
    cfg: &EnvConfig,
    seed: u64,
    task_type: TaskType,
    ev_slot: u8,
) -> Result<Vec<Problem>, SimError> {
    let sc = Scenario::generate(cfg, seed, task_type, ev_slot)?;
    let env = Env::with_scenario(cfg.clone(), &sc)?;
    let v = &cfg.vehicle;
    let world = env.world().clone();
    let ev_goal = v.rear_axle_from_center(&env.ev_target());
    let tag = format!("seed {seed} type {}", task_type.as_str());
    let ev = |extra: Vec<Obb>, note: &str| Problem {
        what: format!("{tag}: EV -> S{ev_slot}{note}"),
        world: world.clone(),
        extra,
        start: sc.ev_start,
        goal: ev_goal,
    };
    let (Some(ov_start), Some(ov_target), Some(ov_slot)) = (sc.ov_start, env.ov_target(), sc.ov_slot) else {
        return Ok(vec![ev(Vec::new(), "")]);
    };
    let ov_goal = v.rear_axle_from_center(&ov_target);
    let ov = |extra: Vec<Obb>, note: &str| Problem {
        what: format!("{tag}: OV -> S{ov_slot}{note}"),
        world: world.clone(),
        extra,
        start: ov_start,
        goal: ov_goal,
    };
    Ok(if task_type.ov_has_priority() {
        vec![ov(vec![v.footprint(&sc.ev_start)], " (EV waiting)"), ev(vec![v.footprint(&ov_goal)], " (OV parked)")]
    } else {
        vec![ev(vec![v.footprint(&ov_start)], " (OV waiting)"), ov(vec![v.footprint(&ev_goal)], " (EV parked)")]
    })
}

/// Where a path fails the dense check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathViolation {
    /// Index of the path point after which the violation lies.
    pub index: usize,
    /// The colliding (interpolated) rear-axle pose.
    pub pose: Pose2,
}

/// Checks a path's *uninflated* footprint against the world (parry2d, via
/// [`World::collides`]) and the extra boxes at every point and at interpolated poses at
/// most `max_step_m` apart between points. Between two points the pose is interpolated
/// linearly in x, y and (wrapped) yaw, which for 0.1 m steps on a >= 3.8 m radius is
/// within 0.3 mm of the true arc.
pub fn check_path(
    world: &World,
    extra: &[Obb],
    params: &VehicleParams,
    path: &Path,
    max_step_m: f64,
) -> Result<(), PathViolation> {
    let hits = |p: &Pose2| {
        let fp = params.footprint(p);
        world.collides(&fp) || extra.iter().any(|e| e.intersects(&fp))
    };
    for (i, pt) in path.points.iter().enumerate() {
        if hits(&pt.pose) {
            return Err(PathViolation { index: i, pose: pt.pose });
        }
        let Some(next) = path.points.get(i + 1) else { break };
        let a = pt.pose;
        let b = next.pose;
        let dyaw = wrap_angle(b.yaw_rad - a.yaw_rad);
        let span = a.distance(&b).max(dyaw.abs() * params.length_m);
        let n = (span / max_step_m).ceil() as usize;
        for k in 1..n {
            let t = k as f64 / n as f64;
            let p = Pose2::new(a.x_m + t * (b.x_m - a.x_m), a.y_m + t * (b.y_m - a.y_m), a.yaw_rad + t * dyaw);
            if hits(&p) {
                return Err(PathViolation { index: i, pose: p });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::SplitMix;

    /// The first outputs of splitmix64 seeded with 0 (its reference values), the same
    /// as before the generator used the shared finaliser.
    #[test]
    fn splitmix_gives_the_reference_sequence() {
        let mut r = SplitMix(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.0, 0x9E37_79B9_7F4A_7C15u64.wrapping_mul(2));
    }
}
