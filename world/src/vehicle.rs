//! Vehicle model: a kinematic bicycle at the rear axle with actuator limits.
//!
//! The normalised action `(accel, steer, gear)` in `[-1, 1]^3` (paper §III) maps as
//! DESIGN.md §2 says: `gear >= 0` selects forward, `< 0` reverse; `accel > 0` pushes in
//! the gear's direction at `accel * max_accel`, `accel < 0` brakes toward standstill at
//! `|accel| * max_accel` and never through zero; `steer * max_steer` is the steering
//! command, reached at most at `max_steer_rate`. Integration is exact per sub-step for
//! constant steering (circular arcs) and piecewise-constant acceleration.

use crate::SimError;
use crate::geometry::{Obb, Pose2, wrap_angle};
use serde::{Deserialize, Serialize};

/// Physical parameters and limits of a car.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Body length (bumper to bumper).
    pub length_m: f64,
    /// Body width.
    pub width_m: f64,
    /// Rear axle to front axle.
    pub wheelbase_m: f64,
    /// Distance from the rear axle to the rear bumper.
    pub rear_overhang_m: f64,
    /// Largest front-wheel angle, either side.
    pub max_steer_rad: f64,
    /// Largest rate of change of the wheel angle.
    pub max_steer_rate_rad_s: f64,
    /// Largest forward speed.
    pub max_speed_mps: f64,
    /// Largest reverse speed, as a positive number.
    pub max_reverse_speed_mps: f64,
    /// Largest acceleration and braking deceleration.
    pub max_accel_mps2: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            length_m: 4.7,
            width_m: 1.9,
            wheelbase_m: 2.875,
            rear_overhang_m: 0.5 * (4.7 - 2.875),
            max_steer_rad: 0.65,
            max_steer_rate_rad_s: 1.0,
            max_speed_mps: 2.5,
            max_reverse_speed_mps: 1.5,
            max_accel_mps2: 2.0,
        }
    }
}

impl VehicleParams {
    /// Checks that every parameter is finite and positive and the axle fits in the body.
    pub fn validate(&self) -> Result<(), SimError> {
        for (name, v) in [
            ("length_m", self.length_m),
            ("width_m", self.width_m),
            ("wheelbase_m", self.wheelbase_m),
            ("rear_overhang_m", self.rear_overhang_m),
            ("max_steer_rad", self.max_steer_rad),
            ("max_steer_rate_rad_s", self.max_steer_rate_rad_s),
            ("max_speed_mps", self.max_speed_mps),
            ("max_reverse_speed_mps", self.max_reverse_speed_mps),
            ("max_accel_mps2", self.max_accel_mps2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!("vehicle.{name} must be > 0, got {v}")));
            }
        }
        if self.rear_overhang_m + self.wheelbase_m > self.length_m {
            return Err(SimError::Config("vehicle: rear_overhang_m + wheelbase_m > length_m".into()));
        }
        if self.max_steer_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(SimError::Config("vehicle.max_steer_rad must be < pi/2".into()));
        }
        Ok(())
    }

    /// Distance from the rear axle forward to the box centre.
    pub fn center_offset_m(&self) -> f64 {
        0.5 * self.length_m - self.rear_overhang_m
    }

    /// An upper bound on how far any point of the car's footprint can move while the
    /// rear axle travels `arc_m` (arc length) with steering within `|steer| <= max(max_steer, steer_bound)`:
    /// a body point at distance `rho` from the rear axle moves at `|v| (1 + |kappa| rho)`.
    pub fn footprint_sweep_bound_m(&self, arc_m: f64, steer_bound_rad: f64) -> f64 {
        let steer = self.max_steer_rad.max(steer_bound_rad.abs()).min(1.5);
        let kappa = steer.tan() / self.wheelbase_m;
        let ahead = (self.length_m - self.rear_overhang_m).max(self.rear_overhang_m);
        let rho = ahead.hypot(0.5 * self.width_m);
        arc_m.abs() * (1.0 + kappa * rho)
    }

    /// The largest speed magnitude the model allows (forward or reverse).
    pub fn max_abs_speed_mps(&self) -> f64 {
        self.max_speed_mps.max(self.max_reverse_speed_mps)
    }

    /// Turning radius of the rear axle at full lock.
    pub fn min_turning_radius_m(&self) -> f64 {
        self.wheelbase_m / self.max_steer_rad.tan()
    }

    /// The footprint of a car whose rear axle is at `rear_axle`.
    pub fn footprint(&self, rear_axle: &Pose2) -> Obb {
        Obb::new(rear_axle.advanced(self.center_offset_m()), 0.5 * self.length_m, 0.5 * self.width_m)
    }

    /// The footprint of a car whose box centre is at `center`.
    pub fn footprint_at_center(&self, center: &Pose2) -> Obb {
        Obb::new(*center, 0.5 * self.length_m, 0.5 * self.width_m)
    }

    /// The box-centre pose of a car whose rear axle is at `rear_axle`.
    pub fn center_from_rear_axle(&self, rear_axle: &Pose2) -> Pose2 {
        rear_axle.advanced(self.center_offset_m())
    }

    /// The rear-axle pose of a car whose box centre is at `center`.
    pub fn rear_axle_from_center(&self, center: &Pose2) -> Pose2 {
        center.advanced(-self.center_offset_m())
    }
}

/// Gear selected by the action's third component.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Hash)]
pub enum Gear {
    /// Drive forward (`a3 >= 0`).
    Forward,
    /// Reverse (`a3 < 0`).
    Reverse,
}

impl Gear {
    /// `+1` forward, `-1` reverse.
    pub fn sign(self) -> f64 {
        match self {
            Gear::Forward => 1.0,
            Gear::Reverse => -1.0,
        }
    }

    /// The gear an action component `a3` selects.
    pub fn from_action(a3: f64) -> Self {
        if a3 >= 0.0 { Gear::Forward } else { Gear::Reverse }
    }
}

/// A normalised control action, each component in `[-1, 1]` (clamped on use).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// `a1`: > 0 accelerates in the gear's direction, < 0 brakes toward standstill.
    pub accel: f64,
    /// `a2`: steering command as a fraction of the largest angle (> 0 left).
    pub steer: f64,
    /// `a3`: >= 0 forward gear, < 0 reverse.
    pub gear: f64,
}

impl Action {
    /// An action from its components.
    pub const fn new(accel: f64, steer: f64, gear: f64) -> Self {
        Self { accel, steer, gear }
    }

    /// `[a1, a2, a3]`.
    pub fn to_array(self) -> [f64; 3] {
        [self.accel, self.steer, self.gear]
    }

    /// From `[a1, a2, a3]`.
    pub fn from_array(a: [f64; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }

    /// The action with every component clamped to `[-1, 1]`; NaN becomes 0.
    pub fn clamped(self) -> Self {
        let c = |v: f64| if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
        Self::new(c(self.accel), c(self.steer), c(self.gear))
    }
}

/// Kinematic state of a car.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Rear-axle pose.
    pub pose: Pose2,
    /// Signed speed along the heading (negative when reversing).
    pub speed_mps: f64,
    /// Current front-wheel steering angle.
    pub steer_rad: f64,
    /// Mean acceleration over the last step (dv/dt), for the ego-motion state `m_t`.
    pub accel_mps2: f64,
}

impl VehicleState {
    /// A car at rest at `pose` with straight wheels.
    pub fn at_rest(pose: Pose2) -> Self {
        Self { pose, ..Self::default() }
    }
}

/// Advances `state` by `h` seconds under `action` (one sub-step).
pub fn substep(params: &VehicleParams, state: &mut VehicleState, action: Action, h: f64) {
    let a = action.clamped();
    // Steering: rate-limited move toward the command; the arc uses the mean angle.
    let target = a.steer * params.max_steer_rad;
    let max_d = params.max_steer_rate_rad_s * h;
    let steer0 = state.steer_rad;
    let steer1 = steer0 + (target - steer0).clamp(-max_d, max_d);
    let steer = 0.5 * (steer0 + steer1);

    let v0 = state.speed_mps;
    let (v1, ds) = speed_update(params, v0, a, h);
    state.speed_mps = v1;
    state.steer_rad = steer1;
    state.accel_mps2 = (v1 - v0) / h;

    let kappa = steer.tan() / params.wheelbase_m;
    let p = &mut state.pose;
    let dyaw = kappa * ds;
    if dyaw.abs() > 1e-9 {
        let (s0, c0) = p.yaw_rad.sin_cos();
        let (s1, c1) = (p.yaw_rad + dyaw).sin_cos();
        p.x_m += (s1 - s0) / kappa;
        p.y_m += (c0 - c1) / kappa;
    } else {
        let (s, c) = (p.yaw_rad + 0.5 * dyaw).sin_cos();
        p.x_m += c * ds;
        p.y_m += s * ds;
    }
    p.yaw_rad = wrap_angle(p.yaw_rad + dyaw);
}

/// New speed and exact distance travelled over `h` under piecewise-constant acceleration.
fn speed_update(params: &VehicleParams, v0: f64, a: Action, h: f64) -> (f64, f64) {
    let (vmin, vmax) = (-params.max_reverse_speed_mps, params.max_speed_mps);
    let v0 = v0.clamp(vmin, vmax);
    if a.accel >= 0.0 {
        let acc = Gear::from_action(a.gear).sign() * a.accel * params.max_accel_mps2;
        let v_lim = if acc > 0.0 { vmax } else { vmin };
        if acc == 0.0 {
            return (v0, v0 * h);
        }
        let t_lim = ((v_lim - v0) / acc).max(0.0);
        if t_lim >= h {
            let v1 = v0 + acc * h;
            (v1, 0.5 * (v0 + v1) * h)
        } else {
            (v_lim, 0.5 * (v0 + v_lim) * t_lim + v_lim * (h - t_lim))
        }
    } else {
        let dec = -a.accel * params.max_accel_mps2;
        let t_stop = v0.abs() / dec;
        if t_stop >= h {
            let v1 = v0 - v0.signum() * dec * h;
            (v1, 0.5 * (v0 + v1) * h)
        } else {
            (0.0, 0.5 * v0 * t_stop)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(params: &VehicleParams, s: &mut VehicleState, a: Action, secs: f64, h: f64) {
        let n = (secs / h).round() as usize;
        for _ in 0..n {
            substep(params, s, a, h);
        }
    }

    #[test]
    fn constant_speed_straight_line() {
        let p = VehicleParams::default();
        let mut s = VehicleState { speed_mps: 2.0, ..VehicleState::at_rest(Pose2::new(1.0, 2.0, 0.3)) };
        run(&p, &mut s, Action::new(0.0, 0.0, 1.0), 3.0, 0.01);
        let d = 6.0;
        assert!((s.pose.x_m - (1.0 + d * 0.3f64.cos())).abs() < 1e-6);
        assert!((s.pose.y_m - (2.0 + d * 0.3f64.sin())).abs() < 1e-6);
        assert!((s.speed_mps - 2.0).abs() < 1e-12);
    }

    #[test]
    fn full_lock_turning_radius() {
        let p = VehicleParams::default();
        let r = p.wheelbase_m / p.max_steer_rad.tan();
        let mut s =
            VehicleState { speed_mps: 1.0, steer_rad: p.max_steer_rad, ..VehicleState::at_rest(Pose2::default()) };
        // Circle centre is at (0, r) for a left turn from the origin facing east.
        for _ in 0..2000 {
            substep(&p, &mut s, Action::new(0.0, 1.0, 1.0), 0.01);
            let rr = s.pose.x_m.hypot(s.pose.y_m - r);
            assert!((rr - r).abs() < 1e-6, "radius {rr} vs {r}");
        }
    }

    #[test]
    fn braking_stops_and_never_reverses() {
        let p = VehicleParams::default();
        let mut s = VehicleState { speed_mps: 2.5, ..VehicleState::at_rest(Pose2::default()) };
        run(&p, &mut s, Action::new(-1.0, 0.0, 1.0), 3.0, 0.01);
        assert_eq!(s.speed_mps, 0.0);
        // Stopping distance v^2 / (2a) = 6.25 / 4.
        assert!((s.pose.x_m - 1.5625).abs() < 1e-6, "{}", s.pose.x_m);
        let mut r = VehicleState { speed_mps: -1.5, ..VehicleState::at_rest(Pose2::default()) };
        run(&p, &mut r, Action::new(-0.5, 0.0, -1.0), 3.0, 0.01);
        assert_eq!(r.speed_mps, 0.0);
        assert!((r.pose.x_m + 1.125).abs() < 1e-6, "{}", r.pose.x_m);
    }

    #[test]
    fn speed_and_steer_limits() {
        let p = VehicleParams::default();
        let mut s = VehicleState::at_rest(Pose2::default());
        run(&p, &mut s, Action::new(1.0, 1.0, 1.0), 5.0, 0.01);
        assert!((s.speed_mps - p.max_speed_mps).abs() < 1e-12);
        assert!((s.steer_rad - p.max_steer_rad).abs() < 1e-12);
        let mut r = VehicleState::at_rest(Pose2::default());
        substep(&p, &mut r, Action::new(1.0, -1.0, -1.0), 0.1);
        assert!((r.steer_rad + p.max_steer_rate_rad_s * 0.1).abs() < 1e-12, "rate limit");
        run(&p, &mut r, Action::new(1.0, -1.0, -1.0), 5.0, 0.01);
        assert!((r.speed_mps + p.max_reverse_speed_mps).abs() < 1e-12);
        assert!((r.steer_rad + p.max_steer_rad).abs() < 1e-12);
    }

    proptest::proptest! {
        /// Under any action sequence: speed within its limits, wheel angle within its
        /// limit and rate-limited, braking never passes through zero, and the distance
        /// travelled matches the speed change (exact piecewise-constant acceleration).
        #[test]
        fn limits_hold_under_random_actions(
            v0 in -1.5f64..2.5,
            acts in proptest::collection::vec((-1.2f64..1.2, -1.2f64..1.2, -1.0f64..1.0), 1..60),
        ) {
            let p = VehicleParams::default();
            let h = 0.01;
            let mut s = VehicleState { speed_mps: v0, ..VehicleState::at_rest(Pose2::default()) };
            for (a1, a2, a3) in acts {
                let before = s;
                substep(&p, &mut s, Action::new(a1, a2, a3), h);
                proptest::prop_assert!(s.speed_mps <= p.max_speed_mps + 1e-12 && s.speed_mps >= -p.max_reverse_speed_mps - 1e-12);
                proptest::prop_assert!(s.steer_rad.abs() <= p.max_steer_rad + 1e-12);
                proptest::prop_assert!((s.steer_rad - before.steer_rad).abs() <= p.max_steer_rate_rad_s * h + 1e-12);
                if a1 < 0.0 {
                    proptest::prop_assert!(s.speed_mps * before.speed_mps >= 0.0, "braking reversed: {} -> {}", before.speed_mps, s.speed_mps);
                    proptest::prop_assert!(s.speed_mps.abs() <= before.speed_mps.abs());
                }
                // Straight-line check of the distance: |dp| <= max(|v0|, |v1|) h.
                let moved = before.pose.distance(&s.pose);
                proptest::prop_assert!(moved <= before.speed_mps.abs().max(s.speed_mps.abs()) * h + 1e-12);
            }
        }
    }

    #[test]
    fn one_tick_of_ten_substeps_matches_the_analytic_arc() {
        // Constant speed, constant full-lock steering, over one control period as the
        // environment integrates it: the rear axle ends on the circle, at arc length v dt.
        let p = VehicleParams::default();
        let r = p.min_turning_radius_m();
        let mut s =
            VehicleState { speed_mps: 2.0, steer_rad: p.max_steer_rad, ..VehicleState::at_rest(Pose2::default()) };
        for _ in 0..10 {
            substep(&p, &mut s, Action::new(0.0, 1.0, 1.0), 0.01);
        }
        let phi = 0.2 / r;
        assert!((s.pose.x_m - r * phi.sin()).abs() < 1e-6);
        assert!((s.pose.y_m - r * (1.0 - phi.cos())).abs() < 1e-6);
        assert!((s.pose.yaw_rad - phi).abs() < 1e-6);
    }
}
