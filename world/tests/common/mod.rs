//! Helpers shared by the integration tests.
#![allow(dead_code)]

use seg_world::{Env, EnvConfig, Lot, Obb, Pose2, Scenario, TaskType};

/// A scenario with every non-target slot holding a car exactly at its slot centre,
/// nose-in, and the cars' *centres* at the given poses.
pub fn exact_scenario(
    cfg: &EnvConfig,
    task_type: TaskType,
    ev_slot: u8,
    ev_center: Pose2,
    ov: Option<(u8, Pose2)>,
) -> Scenario {
    let lot = Lot::new(cfg.lot.clone()).unwrap();
    let v = &cfg.vehicle;
    let parked = lot
        .slots()
        .iter()
        .filter(|s| s.index != ev_slot && Some(s.index) != ov.map(|o| o.0))
        .map(|s| (s.index, s.center))
        .collect();
    Scenario {
        seed: 0,
        task_type,
        ev_slot,
        ov_slot: ov.map(|o| o.0),
        ev_start: v.rear_axle_from_center(&ev_center),
        ov_start: ov.map(|o| v.rear_axle_from_center(&o.1)),
        parked,
        time_limit_s: cfg.scenario.time_limit_s(task_type),
    }
}

pub fn env_with(cfg: &EnvConfig, sc: &Scenario) -> Env {
    Env::with_scenario(cfg.clone(), sc).unwrap()
}

/// Slot centre pose of slot `s` in the default lot.
pub fn slot_center(cfg: &EnvConfig, s: u8) -> Pose2 {
    Lot::new(cfg.lot.clone()).unwrap().slot(s).unwrap().center
}

/// FNV-1a over 64-bit words.
#[derive(Debug)]
pub struct Fnv(pub u64);

impl Fnv {
    pub fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    pub fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    pub fn f(&mut self, x: f64) {
        self.word(x.to_bits());
    }
}

/// Distance a box `car` must travel straight ahead (along its heading) until it first
/// touches the convex box `obstacle`, which must lie ahead of it and not overlap it.
/// Computed in the car's frame: the front face `x = hl, |y| <= hw` meets the obstacle's
/// leftmost boundary point over `|y| <= hw`.
pub fn straight_contact_distance(car: &Obb, obstacle: &Obb) -> f64 {
    let (hl, hw) = (car.half_length_m, car.half_width_m);
    let pts: Vec<[f64; 2]> = obstacle.corners().iter().map(|&c| car.center.inverse_transform_point(c)).collect();
    let mut best = f64::INFINITY;
    for i in 0..4 {
        let (p, q) = (pts[i], pts[(i + 1) % 4]);
        if p[1].abs() <= hw {
            best = best.min(p[0]);
        }
        for yl in [-hw, hw] {
            let (lo, hi) = (p[1].min(q[1]), p[1].max(q[1]));
            if lo < yl && yl < hi {
                let t = (yl - p[1]) / (q[1] - p[1]);
                best = best.min(p[0] + t * (q[0] - p[0]));
            }
        }
    }
    assert!(best.is_finite(), "obstacle is not ahead of the car");
    best - hl
}

/// Time to cover `s` metres from rest at `accel_frac * max_accel`, capped at `v_max`.
pub fn time_to_cover(s: f64, accel_frac: f64, max_accel: f64, v_max: f64) -> f64 {
    let a = accel_frac * max_accel;
    let s_lim = v_max * v_max / (2.0 * a);
    if s <= s_lim { (2.0 * s / a).sqrt() } else { v_max / a + (s - s_lim) / v_max }
}

/// Speed after covering `s` metres from rest under the same profile.
pub fn speed_after(s: f64, accel_frac: f64, max_accel: f64, v_max: f64) -> f64 {
    (2.0 * accel_frac * max_accel * s).sqrt().min(v_max)
}
