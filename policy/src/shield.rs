//! [`Shield`]: a lidar safety check between the policy and the car, off by default.
//!
//! Each tick, before the policy's grid action is executed, the shield asks: after one
//! tick of this action and then full braking (same gear and steering command) until
//! the car stands, does the car's footprint, inflated by a margin, cover a point of this
//! tick's lidar scan (a point already within the margin: the bare footprint)? If so, the tick's action becomes full braking (acceleration -1,
//! the action's steering and gear). The scan's points are taken as static: the check
//! sees a moving car where it is now.
//!
//! The shield only ever replaces an action with braking: it never steers, never
//! chooses a gear, and cannot make the car leave a state; a car it holds still moves on
//! when the policy picks an action whose stopping path is clear (another gear, another
//! steering). It is a layer of the product's driver, not of the learned policy: the
//! evaluation reports which one it measured (`seg-policy eval --shield`).

use seg_lidar::Scan;
use seg_world::{Action, ActionGrid, Pose2, VehicleParams, VehicleState, vehicle};

/// The shield's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShieldConfig {
    /// Clearance kept around the footprint, metres.
    pub margin_m: f64,
    /// Control period (the world's `dt_s`).
    pub dt_s: f64,
    /// Integration step of the checked path, seconds.
    pub step_s: f64,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        Self { margin_m: 0.1, dt_s: seg_world::EnvConfig::default().dt_s, step_s: 0.02 }
    }
}

/// The lidar shield of one car ([`ShieldConfig`]); counts the ticks it braked in the
/// current episode.
#[derive(Clone, Debug)]
pub struct Shield {
    cfg: ShieldConfig,
    vehicle: VehicleParams,
    /// This tick's scan points: all, then those the checked path could reach, split by
    /// whether they already lie within the margin (buffers kept across ticks).
    points: Vec<[f64; 2]>,
    clear: Vec<[f64; 2]>,
    close: Vec<[f64; 2]>,
    interventions: u32,
}

impl Shield {
    /// A shield for a car with `vehicle`'s body and kinematics.
    pub fn new(cfg: ShieldConfig, vehicle: VehicleParams) -> Self {
        Self { cfg, vehicle, points: Vec::new(), clear: Vec::new(), close: Vec::new(), interventions: 0 }
    }

    /// Ticks braked since the episode started ([`Self::start_episode`]).
    pub fn interventions(&self) -> u32 {
        self.interventions
    }

    /// A new episode: the braked-tick count starts at 0.
    pub fn start_episode(&mut self) {
        self.interventions = 0;
    }

    /// The scan's hits as world points: beam `i` at `angle_min + i * increment` from the
    /// car's heading, from the box centre (where the lidar sits); beams at the largest
    /// range hit nothing and give no point.
    pub fn scan_points(scan: &Scan, ego_center: &Pose2, out: &mut Vec<[f64; 2]>) {
        out.clear();
        let max = f64::from(scan.range_max_m);
        for (i, &r) in scan.ranges_m.iter().enumerate() {
            let r = f64::from(r);
            if !r.is_finite() || r >= max {
                continue;
            }
            let a = ego_center.yaw_rad + f64::from(scan.angle_min_rad) + i as f64 * f64::from(scan.angle_increment_rad);
            out.push([ego_center.x_m + r * a.cos(), ego_center.y_m + r * a.sin()]);
        }
    }

    /// Whether the stopping path of `action` (one tick of it, then full braking) brings
    /// the inflated footprint over one of `points`.
    pub fn path_hits(&mut self, ego: &VehicleState, action: Action, points: &[[f64; 2]]) -> bool {
        let reach = self.reach_m(ego);
        let centre = self.vehicle.center_from_rear_axle(&ego.pose);
        // Points already within the margin are held to the bare footprint: a car that is
        // close may still move away, or along, but not into them.
        let start = self.vehicle.footprint(&ego.pose).inflated(self.cfg.margin_m);
        self.clear.clear();
        self.close.clear();
        for &p in points {
            if (p[0] - centre.x_m).hypot(p[1] - centre.y_m) <= reach {
                if start.contains_point(p) { self.close.push(p) } else { self.clear.push(p) }
            }
        }
        if self.clear.is_empty() && self.close.is_empty() {
            return false;
        }
        let hits = |s: &VehicleState| {
            let bare = self.vehicle.footprint(&s.pose);
            let fp = bare.inflated(self.cfg.margin_m);
            self.clear.iter().any(|&p| fp.contains_point(p)) || self.close.iter().any(|&p| bare.contains_point(p))
        };
        let mut s = *ego;
        let h = self.cfg.step_s.min(self.cfg.dt_s);
        let n = (self.cfg.dt_s / h).round().max(1.0) as usize;
        for _ in 0..n {
            vehicle::substep(&self.vehicle, &mut s, action, h);
            if hits(&s) {
                return true;
            }
        }
        let brake = Action::new(-1.0, action.steer, action.gear);
        // Full braking stops from any speed within |v| / max_accel; a bound on the steps.
        let steps = ((s.speed_mps.abs() / self.vehicle.max_accel_mps2) / h).ceil() as usize + 1;
        for _ in 0..steps {
            if s.speed_mps == 0.0 {
                break;
            }
            vehicle::substep(&self.vehicle, &mut s, brake, h);
            if hits(&s) {
                return true;
            }
        }
        false
    }

    /// The action to execute: `action` (grid index and atoms) where its stopping path is
    /// clear of the scan's points, else full braking with its steering and gear.
    pub fn filter(
        &mut self,
        grid: &ActionGrid,
        scan: &Scan,
        ego: &VehicleState,
        index: u16,
        action: Action,
    ) -> (u16, Action) {
        // Full braking already: nothing to check, and never counted.
        if action.accel <= -1.0 {
            return (index, action);
        }
        let centre = self.vehicle.center_from_rear_axle(&ego.pose);
        let mut points = std::mem::take(&mut self.points);
        Self::scan_points(scan, &centre, &mut points);
        let hit = self.path_hits(ego, action, &points);
        self.points = points;
        if !hit {
            return (index, action);
        }
        self.interventions = self.interventions.saturating_add(1);
        grid.project(Action::new(-1.0, action.steer, action.gear))
    }

    /// How far any footprint point can get from the box centre on a checked path, plus
    /// the margin: a bound for the points worth testing.
    fn reach_m(&self, ego: &VehicleState) -> f64 {
        let v = self.vehicle.max_abs_speed_mps();
        // One tick at up to full acceleration, then braking from at most max speed.
        let travel = (ego.speed_mps.abs() + v) * self.cfg.dt_s + v * v / (2.0 * self.vehicle.max_accel_mps2);
        let half_diag = (0.5 * self.vehicle.length_m).hypot(0.5 * self.vehicle.width_m);
        self.vehicle.footprint_sweep_bound_m(travel, ego.steer_rad) + half_diag + self.cfg.margin_m + 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seg_lidar::{Lidar, LidarConfig};
    use seg_world::Obb;

    fn wall_ahead(gap_m: f64, car: &VehicleState, params: &VehicleParams) -> (Obb, Scan) {
        let centre = params.center_from_rear_axle(&car.pose);
        // A wall across the road, `gap_m` ahead of the front bumper.
        let x = centre.x_m + 0.5 * params.length_m + gap_m + 0.5;
        let wall = Obb::new(Pose2::new(x, centre.y_m, 0.0), 0.5, 10.0);
        let lidar = Lidar::new(LidarConfig::default()).unwrap();
        let scan = lidar.scan_boxes(&[wall], &centre);
        (wall, scan)
    }

    #[test]
    fn scan_points_lie_on_what_the_lidar_hit() {
        let params = VehicleParams::default();
        let car = VehicleState { pose: Pose2::new(2.0, -1.0, 0.3), ..VehicleState::default() };
        let (wall, scan) = wall_ahead(1.0, &car, &params);
        let mut pts = Vec::new();
        Shield::scan_points(&scan, &params.center_from_rear_axle(&car.pose), &mut pts);
        assert!(pts.len() > 20, "{} points", pts.len());
        for p in &pts {
            assert!(wall.inflated(1e-3).contains_point(*p), "{p:?} is not on the wall");
        }
    }

    #[test]
    fn the_shield_brakes_before_a_wall_and_lets_the_clear_and_the_reverse_through() {
        let params = VehicleParams::default();
        let grid = ActionGrid::new([11, 11, 2]).unwrap();
        let mut shield = Shield::new(ShieldConfig::default(), params.clone());
        let go = grid.project(Action::new(1.0, 0.0, 1.0));
        // At 2 m/s, 1.0 m from a wall: full braking needs 1 m, so going on hits it.
        let fast = VehicleState { pose: Pose2::new(0.0, 0.0, 0.0), speed_mps: 2.0, ..VehicleState::default() };
        let (_, scan) = wall_ahead(1.0, &fast, &params);
        let (_, a) = shield.filter(&grid, &scan, &fast, go.0, go.1);
        assert_eq!((a.accel, a.gear), (-1.0, 1.0), "did not brake: {a:?}");
        assert_eq!(shield.interventions(), 1);
        // The same wall 4 m ahead: the action passes unchanged.
        let (_, far) = wall_ahead(4.0, &fast, &params);
        assert_eq!(shield.filter(&grid, &far, &fast, go.0, go.1), go);
        // Standing 1 cm from the wall: forward (2 cm to a stop) is held, reverse goes.
        let still = VehicleState { pose: Pose2::new(0.0, 0.0, 0.0), ..VehicleState::default() };
        let (_, near) = wall_ahead(0.01, &still, &params);
        assert_eq!(shield.filter(&grid, &near, &still, go.0, go.1).1.accel, -1.0);
        let back = grid.project(Action::new(1.0, 0.0, -1.0));
        assert_eq!(shield.filter(&grid, &near, &still, back.0, back.1), back);
        assert_eq!(shield.interventions(), 2);
        // Braking itself is never counted as an intervention.
        let brake = grid.project(Action::new(-1.0, 0.0, 1.0));
        assert_eq!(shield.filter(&grid, &scan, &fast, brake.0, brake.1), brake);
        assert_eq!(shield.interventions(), 2);
        // The count is the episode's.
        shield.start_episode();
        assert_eq!(shield.interventions(), 0);
    }
}
