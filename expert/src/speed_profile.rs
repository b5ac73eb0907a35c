//! Speed profile along a planned path: per gear segment a trapezoid in arc length
//! (accelerate, cruise, decelerate) that stops at every cusp and at the goal, with the
//! cruise speed lowered where the path curves hard or where its curvature changes faster
//! than the steering can follow.
//!
//! The profile also carries the reference the LQR linearises about: the steering
//! curvature `kappa = tan(delta) / L` and the feed-forward `delta_ref = atan(L kappa)` at
//! every path point. `kappa` is derived from the path's own poses
//! (`kappa = gear_sign * dyaw / ds`), so it is exactly what driving through those poses
//! takes, whatever sign convention a planner uses for `curvature_1pm` when reversing.

use crate::path::{Path, PathPoint};
use seg_world::{Gear, VehicleParams, wrap_angle};
use serde::{Deserialize, Serialize};

/// Limits of the speed profile (magnitudes, in the gear's direction).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeedProfileConfig {
    /// Cruise speed on forward segments, m/s.
    pub cruise_forward_mps: f64,
    /// Cruise speed on reverse segments, m/s.
    pub cruise_reverse_mps: f64,
    /// Acceleration limit of the profile, m/s^2. 1.6 = 0.8 of the car's 2 m/s^2: a grid atom
    /// (0.2 steps), so the projected action matches the profile without dithering.
    pub accel_mps2: f64,
    /// Deceleration limit of the profile (toward every stop), m/s^2. 1.2 (a grid atom)
    /// leaves 0.8 m/s^2 of braking for the stop law to absorb noisy actions.
    pub decel_mps2: f64,
    /// Lateral acceleration limit, m/s^2: `v <= sqrt(a_lat / |kappa|)`.
    pub max_lateral_accel_mps2: f64,
    /// Steering changes along the path may use this fraction of the car's steering rate.
    pub steer_rate_fraction: f64,
    /// Window (metres of path, centred on each point) over which the needed steering change
    /// is measured for the steering-rate cap.
    pub steer_window_m: f64,
    /// Smallest speed the tracker asks for between stops (the profile is 0 at the very start
    /// and end of a segment; the tracker creeps at this speed there), m/s.
    pub min_speed_mps: f64,
}

impl Default for SpeedProfileConfig {
    fn default() -> Self {
        Self {
            cruise_forward_mps: 2.4,
            cruise_reverse_mps: 1.4,
            accel_mps2: 1.6,
            decel_mps2: 1.2,
            max_lateral_accel_mps2: 1.0,
            steer_rate_fraction: 0.6,
            steer_window_m: 1.0,
            min_speed_mps: 0.25,
        }
    }
}

/// Errors building a profile.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileError {
    #[error("invalid speed profile configuration: {0}")]
    Config(String),
    #[error("the path has no points")]
    EmptyPath,
    #[error("path point {index} is not finite or its arc length decreases")]
    BadPoint { index: usize },
}

impl SpeedProfileConfig {
    /// Checks that every limit is finite and positive.
    pub fn validate(&self) -> Result<(), ProfileError> {
        for (name, v) in [
            ("cruise_forward_mps", self.cruise_forward_mps),
            ("cruise_reverse_mps", self.cruise_reverse_mps),
            ("accel_mps2", self.accel_mps2),
            ("decel_mps2", self.decel_mps2),
            ("max_lateral_accel_mps2", self.max_lateral_accel_mps2),
            ("steer_rate_fraction", self.steer_rate_fraction),
            ("steer_window_m", self.steer_window_m),
            ("min_speed_mps", self.min_speed_mps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ProfileError::Config(format!("{name} must be > 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// The reference at one arc length of a segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileSample {
    /// Reference speed magnitude, m/s (0 at the segment's ends).
    pub speed_mps: f64,
    /// Reference acceleration magnitude-wise (`d|v|/dt`), m/s^2.
    pub accel_mps2: f64,
    /// Steering curvature `tan(delta)/L`, 1/m.
    pub curvature_1pm: f64,
    /// Feed-forward steering angle `atan(L kappa)`, rad.
    pub steer_rad: f64,
}

/// The profile of one gear segment (points `start..end` of the path).
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentProfile {
    pub gear: Gear,
    /// Index range of the segment's points in the path.
    pub start: usize,
    pub end: usize,
    /// Arc length at each point (the path's `s_m`).
    pub s_m: Vec<f64>,
    /// Reference speed magnitude at each point.
    pub speed_mps: Vec<f64>,
    /// Steering curvature at each point.
    pub curvature_1pm: Vec<f64>,
    /// Feed-forward steering angle at each point.
    pub steer_rad: Vec<f64>,
}

impl SegmentProfile {
    /// Arc length of the segment's first point.
    pub fn s_start_m(&self) -> f64 {
        self.s_m.first().copied().unwrap_or(0.0)
    }

    /// Arc length of the segment's last point (the stop).
    pub fn s_end_m(&self) -> f64 {
        self.s_m.last().copied().unwrap_or(0.0)
    }

    /// The reference at arc length `s` (clamped to the segment; linear between points).
    pub fn sample(&self, s: f64) -> ProfileSample {
        let n = self.s_m.len();
        if n == 1 {
            return ProfileSample {
                speed_mps: 0.0,
                accel_mps2: 0.0,
                curvature_1pm: self.curvature_1pm[0],
                steer_rad: self.steer_rad[0],
            };
        }
        let s = s.clamp(self.s_m[0], self.s_m[n - 1]);
        // Index of the interval [i, i+1] holding s.
        let i = self.s_m.partition_point(|&x| x <= s).clamp(1, n - 1) - 1;
        let ds = self.s_m[i + 1] - self.s_m[i];
        let t = if ds > 1e-12 { (s - self.s_m[i]) / ds } else { 0.0 };
        let lerp = |v: &[f64]| v[i] + t * (v[i + 1] - v[i]);
        let (v0, v1) = (self.speed_mps[i], self.speed_mps[i + 1]);
        let accel = if ds > 1e-12 { (v1 * v1 - v0 * v0) / (2.0 * ds) } else { 0.0 };
        ProfileSample {
            speed_mps: lerp(&self.speed_mps),
            accel_mps2: accel,
            curvature_1pm: lerp(&self.curvature_1pm),
            steer_rad: lerp(&self.steer_rad),
        }
    }

    /// Time to drive the segment along the profile from rest (creeping at `min_speed`
    /// where the profile is slower), seconds.
    pub fn duration_s(&self, min_speed_mps: f64) -> f64 {
        self.s_m
            .windows(2)
            .zip(self.speed_mps.windows(2))
            .map(|(s, v)| (s[1] - s[0]) / (0.5 * (v[0] + v[1])).max(min_speed_mps))
            .sum()
    }
}

/// The profile of a whole path: one [`SegmentProfile`] per gear segment.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedProfile {
    pub segments: Vec<SegmentProfile>,
}

impl SpeedProfile {
    /// Builds the profile of `path`. The first segment starts at `start_speed_mps`
    /// (magnitude in its gear's direction, usually 0); every segment ends at rest.
    pub fn new(
        path: &Path,
        cfg: &SpeedProfileConfig,
        params: &VehicleParams,
        start_speed_mps: f64,
    ) -> Result<Self, ProfileError> {
        Self::with_caps(path, cfg, params, start_speed_mps, None)
    }

    /// As [`SpeedProfile::new`], with an extra speed limit per path point (e.g. from the
    /// clearance to obstacles); `caps_mps` must have one entry per point.
    pub fn with_caps(
        path: &Path,
        cfg: &SpeedProfileConfig,
        params: &VehicleParams,
        start_speed_mps: f64,
        caps_mps: Option<&[f64]>,
    ) -> Result<Self, ProfileError> {
        cfg.validate()?;
        if let Some(c) = caps_mps
            && c.len() != path.points.len()
        {
            return Err(ProfileError::Config(format!("{} speed caps for {} path points", c.len(), path.points.len())));
        }
        if path.points.is_empty() {
            return Err(ProfileError::EmptyPath);
        }
        for (i, p) in path.points.iter().enumerate() {
            let finite = p.pose.x_m.is_finite() && p.pose.y_m.is_finite() && p.pose.yaw_rad.is_finite();
            let increasing = i == 0 || p.s_m >= path.points[i - 1].s_m;
            if !(finite && p.s_m.is_finite() && increasing) {
                return Err(ProfileError::BadPoint { index: i });
            }
        }
        let mut segments = Vec::new();
        let mut start = 0;
        for seg in path.segments() {
            let v0 = if start == 0 { start_speed_mps.max(0.0) } else { 0.0 };
            let caps = caps_mps.map(|c| &c[start..start + seg.len()]);
            segments.push(segment_profile(seg, start, cfg, params, v0, caps));
            start += seg.len();
        }
        Ok(Self { segments })
    }

    /// Estimated driving time of the whole path, seconds (stops not counted).
    pub fn duration_s(&self, min_speed_mps: f64) -> f64 {
        self.segments.iter().map(|s| s.duration_s(min_speed_mps)).sum()
    }
}

fn segment_profile(
    pts: &[PathPoint],
    start: usize,
    cfg: &SpeedProfileConfig,
    params: &VehicleParams,
    v_start: f64,
    extra_caps: Option<&[f64]>,
) -> SegmentProfile {
    let n = pts.len();
    let gear = pts[0].gear;
    let sign = gear.sign();
    let s_m: Vec<f64> = pts.iter().map(|p| p.s_m).collect();
    // Steering curvature from the poses, interval i -> i+1 assigned to point i.
    let mut curvature_1pm: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = if i + 1 < n {
                (i, i + 1)
            } else if i > 0 {
                (i - 1, i)
            } else {
                (i, i)
            };
            let ds = pts[b].s_m - pts[a].s_m;
            if ds > 1e-9 {
                sign * wrap_angle(pts[b].pose.yaw_rad - pts[a].pose.yaw_rad) / ds
            } else {
                pts[i].curvature_1pm
            }
        })
        .collect();
    let kmax = params.max_steer_rad.tan() / params.wheelbase_m;
    for k in &mut curvature_1pm {
        *k = k.clamp(-kmax, kmax);
    }
    let steer_rad: Vec<f64> = curvature_1pm.iter().map(|k| (params.wheelbase_m * k).atan()).collect();

    let cruise = match gear {
        Gear::Forward => cfg.cruise_forward_mps.min(params.max_speed_mps),
        Gear::Reverse => cfg.cruise_reverse_mps.min(params.max_reverse_speed_mps),
    };
    // Caps: cruise, lateral acceleration, steering rate over a centred window.
    let half = 0.5 * cfg.steer_window_m;
    let rate = cfg.steer_rate_fraction * params.max_steer_rate_rad_s;
    let mut cap: Vec<f64> = Vec::with_capacity(n);
    let (mut lo, mut hi) = (0usize, 0usize);
    for i in 0..n {
        while s_m[lo] < s_m[i] - half {
            lo += 1;
        }
        while hi + 1 < n && s_m[hi + 1] <= s_m[i] + half {
            hi += 1;
        }
        let (mn, mx) =
            steer_rad[lo..=hi].iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &d| (a.min(d), b.max(d)));
        let dd = mx - mn;
        let rate_cap = if dd > 1e-9 { rate * cfg.steer_window_m / dd } else { f64::INFINITY };
        let k = curvature_1pm[i].abs();
        let lat_cap = if k > 1e-9 { (cfg.max_lateral_accel_mps2 / k).sqrt() } else { f64::INFINITY };
        let extra = extra_caps.map_or(f64::INFINITY, |c| c[i]);
        cap.push(cruise.min(rate_cap).min(lat_cap).min(extra).max(cfg.min_speed_mps));
    }
    // Forward pass (acceleration limit), backward pass (deceleration to the stop).
    let mut v = vec![0.0; n];
    v[0] = v_start.min(cap[0]);
    for i in 1..n {
        let ds = s_m[i] - s_m[i - 1];
        v[i] = cap[i].min((v[i - 1] * v[i - 1] + 2.0 * cfg.accel_mps2 * ds).sqrt());
    }
    v[n - 1] = 0.0;
    for i in (0..n - 1).rev() {
        let ds = s_m[i + 1] - s_m[i];
        v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * cfg.decel_mps2 * ds).sqrt());
    }
    SegmentProfile { gear, start, end: start + n, s_m, speed_mps: v, curvature_1pm, steer_rad }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path_builder::PathBuilder;
    use seg_world::Pose2;

    #[test]
    fn trapezoid_on_a_straight_with_a_cusp() {
        let cfg = SpeedProfileConfig::default();
        let params = VehicleParams::default();
        let path =
            PathBuilder::new(Pose2::default()).straight(20.0, Gear::Forward).straight(6.0, Gear::Reverse).build();
        let prof = SpeedProfile::new(&path, &cfg, &params, 0.0).expect("profile");
        assert_eq!(prof.segments.len(), 2);
        let f = &prof.segments[0];
        assert_eq!(f.speed_mps[0], 0.0);
        assert_eq!(*f.speed_mps.last().expect("points"), 0.0);
        let vmax = f.speed_mps.iter().copied().fold(0.0, f64::max);
        assert!((vmax - cfg.cruise_forward_mps).abs() < 1e-12, "{vmax}");
        // v^2 = 2 a s on the ramps.
        let mid = f.sample(1.0);
        assert!((mid.speed_mps - (2.0 * cfg.accel_mps2).sqrt()).abs() < 0.02, "{mid:?}");
        assert!((mid.accel_mps2 - cfg.accel_mps2).abs() < 0.05, "{mid:?}");
        let end = f.sample(f.s_end_m() - 1.0);
        assert!((end.speed_mps - (2.0 * cfg.decel_mps2).sqrt()).abs() < 0.02, "{end:?}");
        assert!((end.accel_mps2 + cfg.decel_mps2).abs() < 0.1, "{end:?}");
        let r = &prof.segments[1];
        assert_eq!(r.gear, Gear::Reverse);
        let rmax = r.speed_mps.iter().copied().fold(0.0, f64::max);
        assert!((rmax - cfg.cruise_reverse_mps).abs() < 1e-12, "{rmax}");
        assert!(r.s_start_m() > f.s_end_m() - 1e-9);
        // Accelerations stay within the limits everywhere.
        for seg in &prof.segments {
            for w in seg.s_m.windows(2).zip(seg.speed_mps.windows(2)) {
                let ((s0, s1), (v0, v1)) = ((w.0[0], w.0[1]), (w.1[0], w.1[1]));
                let a = (v1 * v1 - v0 * v0) / (2.0 * (s1 - s0));
                assert!(a <= cfg.accel_mps2 + 1e-9 && a >= -cfg.decel_mps2 - 1e-9, "{a}");
            }
        }
    }

    #[test]
    fn curvature_from_poses_and_slower_in_curves() {
        let cfg = SpeedProfileConfig::default();
        let params = VehicleParams::default();
        let r = params.min_turning_radius_m() * 1.1;
        let path = PathBuilder::new(Pose2::default())
            .straight(10.0, Gear::Forward)
            .arc(r, std::f64::consts::PI, Gear::Forward)
            .straight(10.0, Gear::Forward)
            .arc(-r, 1.0, Gear::Reverse)
            .build();
        let prof = SpeedProfile::new(&path, &cfg, &params, 0.0).expect("profile");
        let f = &prof.segments[0];
        let s_arc_mid = 10.0 + 0.5 * r * std::f64::consts::PI;
        let arc = f.sample(s_arc_mid);
        assert!((arc.curvature_1pm - 1.0 / r).abs() < 1e-6, "{arc:?}");
        assert!((arc.steer_rad - (params.wheelbase_m / r).atan()).abs() < 1e-6);
        assert!(arc.speed_mps < cfg.cruise_forward_mps - 0.1, "{arc:?}");
        assert!(arc.speed_mps <= (cfg.max_lateral_accel_mps2 * r).sqrt() + 1e-9);
        // The curvature step is approached slowly enough for the steering rate.
        let step = f.sample(10.0);
        let dd = (params.wheelbase_m / r).atan();
        let rate_cap = cfg.steer_rate_fraction * params.max_steer_rate_rad_s * cfg.steer_window_m / dd;
        assert!(step.speed_mps <= rate_cap + 1e-9 && rate_cap < cfg.cruise_forward_mps, "{step:?}");
        // Reversing with a right turn of the wheels (negative curvature) in reverse.
        let rev = prof.segments[1].sample(prof.segments[1].s_start_m() + 0.5 * r);
        assert!((rev.curvature_1pm + 1.0 / r).abs() < 1e-6, "{rev:?}");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cfg = SpeedProfileConfig::default();
        let params = VehicleParams::default();
        assert_eq!(SpeedProfile::new(&Path::default(), &cfg, &params, 0.0), Err(ProfileError::EmptyPath));
        let mut path = PathBuilder::new(Pose2::default()).straight(1.0, Gear::Forward).build();
        path.points[3].pose.x_m = f64::NAN;
        assert_eq!(SpeedProfile::new(&path, &cfg, &params, 0.0), Err(ProfileError::BadPoint { index: 3 }));
        let bad = SpeedProfileConfig { accel_mps2: 0.0, ..cfg };
        assert!(matches!(SpeedProfile::new(&path, &bad, &params, 0.0), Err(ProfileError::Config(_))));
    }
}
