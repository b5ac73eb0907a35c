//! Path tracking: follows a [`Path`] segment by segment with the finite-horizon LQR of
//! [`crate::lqr`] along the [`SpeedProfile`], stops at every cusp, switches gear there and
//! stops and holds at the goal.
//!
//! Each control step:
//! 1. projects the rear axle onto the current gear segment (nearest point searched
//!    monotonically forward from the last one, never into a later segment), giving the
//!    lateral, heading and arc-length errors;
//! 2. when the car stands still within `cusp_tolerance_m` of the segment's end, moves on
//!    to the next segment (or, at the last one, holds: accel -1, wheels where they are);
//! 3. when it is slow with the wheels far from the feed-forward angle (typically just
//!    after a cusp, where the wheels flip from one lock to the other), turns them first:
//!    standing (accel -1) for up to `presteer_still_ticks` ticks, then creeping at
//!    `creep_speed_mps` (a stop of 10 ticks near the slot would count as "parked");
//! 4. otherwise rolls the nominal speed forward over the horizon (the profile, floored at
//!    `min_speed_mps` until the stop), linearises the error model at every horizon step
//!    (signed speed, curvature, feed-forward steering), runs the backward Riccati pass and
//!    applies the first input: steering command `delta + omega dt`, acceleration
//!    `a_ref + (a - a_ref)`;
//! 5. once the remaining distance is within the braking distance at
//!    `stop_brake_fraction` of the car's deceleration, plus one step of travel, brakes
//!    with the deceleration that stops the car at the end (`u^2 / 2d`; full brake past
//!    it).

use crate::lqr::{HorizonPoint, LqrError, LqrWeights, TRACK_N, TrackingModel};
use crate::path::Path;
use crate::speed_profile::{ProfileError, SegmentProfile, SpeedProfile, SpeedProfileConfig};
use nalgebra::SVector;
use seg_world::{Action, VehicleParams, VehicleState, wrap_angle};
use serde::{Deserialize, Serialize};

/// Settings of the tracker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    pub profile: SpeedProfileConfig,
    pub lqr: LqrWeights,
    /// LQR horizon in control steps.
    pub horizon_steps: usize,
    /// Control period, s (the simulator's tick).
    pub dt_s: f64,
    /// How far ahead of the last nearest point the next one is searched, m.
    pub search_window_m: f64,
    /// Below this speed the car counts as standing still, m/s.
    pub stop_speed_mps: f64,
    /// Standing still this close to a segment's end finishes the segment, m.
    pub cusp_tolerance_m: f64,
    /// The stop law plans with this fraction of the car's deceleration limit.
    pub stop_brake_fraction: f64,
    /// Starting a segment (slow) with the wheels further than this from the feed-forward
    /// angle turns them first while creeping, rad.
    pub presteer_tolerance_rad: f64,
    /// Speed while turning the wheels at the start of a segment once the standing budget
    /// below is spent, m/s: above the simulator's standstill threshold (0.05 m/s), so a
    /// cusp is never a long stop.
    pub creep_speed_mps: f64,
    /// At most this many consecutive still ticks (`|v| < stop_speed_mps`, the stop at the
    /// cusp included) while turning the wheels in place; then the car creeps. Turning them
    /// while rolling drives the first centimetres of the segment with the wrong wheel
    /// angle: a full flip between the planning locks takes ~1 s and costs ~0.025 rad of
    /// heading per cusp, which a full-lock arc right after the cusp cannot win back (the
    /// tracker has only the 0.13 rad above the planning lock). 3 (0.3 s standing, then
    /// creeping) removes the noise-free collisions as 6 does and costs less time: over
    /// 1 152 noise-free episodes and 864 with epsilon 0.2 (S15/S16) it had fewer
    /// collisions and a higher noisy TSR than 6 and than the tracker without standing
    /// pre-steer; see the README. Both stay well below the simulator's 10 still ticks that
    /// count as parked near the slot.
    pub presteer_still_ticks: u32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            profile: SpeedProfileConfig::default(),
            lqr: LqrWeights::default(),
            horizon_steps: 15,
            dt_s: 0.1,
            search_window_m: 2.0,
            stop_speed_mps: 0.05,
            cusp_tolerance_m: 0.12,
            stop_brake_fraction: 0.8,
            presteer_tolerance_rad: 0.1,
            creep_speed_mps: 0.12,
            presteer_still_ticks: 3,
        }
    }
}

impl TrackerConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), TrackError> {
        self.profile.validate()?;
        if self.horizon_steps == 0 || self.horizon_steps > 200 {
            return Err(TrackError::Config(format!("horizon_steps must be in 1..=200, got {}", self.horizon_steps)));
        }
        for (name, v) in [
            ("dt_s", self.dt_s),
            ("search_window_m", self.search_window_m),
            ("stop_speed_mps", self.stop_speed_mps),
            ("cusp_tolerance_m", self.cusp_tolerance_m),
            ("stop_brake_fraction", self.stop_brake_fraction),
            ("presteer_tolerance_rad", self.presteer_tolerance_rad),
            ("creep_speed_mps", self.creep_speed_mps),
            ("lqr.steer_rate", self.lqr.steer_rate),
            ("lqr.accel", self.lqr.accel),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(TrackError::Config(format!("{name} must be > 0, got {v}")));
            }
        }
        for (name, v) in [
            ("lqr.lateral", self.lqr.lateral),
            ("lqr.heading", self.lqr.heading),
            ("lqr.steer", self.lqr.steer),
            ("lqr.speed", self.lqr.speed),
            ("lqr.terminal_factor", self.lqr.terminal_factor),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TrackError::Config(format!("{name} must be >= 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// Errors of the tracker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error("invalid tracker configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error(transparent)]
    Lqr(#[from] LqrError),
}

/// What the tracker is doing this step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrackPhase {
    /// Following the segment with the LQR.
    Driving,
    /// Creeping while the wheels turn to the feed-forward angle.
    PreSteer,
    /// Braking to stop at the segment's end.
    Stopping,
    /// At the goal, holding.
    Done,
}

/// Tracking errors against the reference (rear axle).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingErrors {
    /// Signed distance left of the reference heading, m.
    pub lateral_m: f64,
    /// Heading minus reference heading, wrapped, rad.
    pub heading_rad: f64,
    /// Speed in the gear's direction minus the nominal speed, m/s.
    pub speed_mps: f64,
    /// Arc length left to the end of the current segment (negative past it), m.
    pub remaining_m: f64,
}

/// One control step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackStep {
    /// The continuous proposal `a~_t` in `[-1, 1]^3`.
    pub proposal: Action,
    pub phase: TrackPhase,
    /// Index of the current gear segment.
    pub segment: usize,
    pub errors: TrackingErrors,
}

/// Tracks one path; make a new one for every (re)plan.
#[derive(Clone, Debug)]
pub struct Tracker {
    cfg: TrackerConfig,
    params: VehicleParams,
    model: TrackingModel,
    path: Path,
    profile: SpeedProfile,
    segment: usize,
    /// Nearest point, relative to the current segment's start.
    nearest: usize,
    done: bool,
    /// Consecutive steps that found the car still (`|v| < stop_speed_mps`).
    still_ticks: u32,
    refs: Vec<HorizonPoint>,
}

/// Where the rear axle is relative to a segment.
#[derive(Clone, Copy, Debug)]
struct Projection {
    nearest: usize,
    s_m: f64,
    lateral_m: f64,
    heading_rad: f64,
}

impl Tracker {
    /// A tracker for `path`, with the car moving at `start_speed_mps` in the first
    /// segment's direction (usually 0).
    pub fn new(
        path: Path,
        cfg: &TrackerConfig,
        params: &VehicleParams,
        start_speed_mps: f64,
    ) -> Result<Self, TrackError> {
        Self::with_speed_caps(path, cfg, params, start_speed_mps, None)
    }

    /// As [`Tracker::new`], with an extra speed limit per path point (see
    /// [`SpeedProfile::with_caps`]).
    pub fn with_speed_caps(
        path: Path,
        cfg: &TrackerConfig,
        params: &VehicleParams,
        start_speed_mps: f64,
        caps_mps: Option<&[f64]>,
    ) -> Result<Self, TrackError> {
        cfg.validate()?;
        let profile = SpeedProfile::with_caps(&path, &cfg.profile, params, start_speed_mps, caps_mps)?;
        Ok(Self {
            cfg: cfg.clone(),
            params: params.clone(),
            model: TrackingModel { wheelbase_m: params.wheelbase_m, dt_s: cfg.dt_s, weights: cfg.lqr.clone() },
            path,
            profile,
            segment: 0,
            nearest: 0,
            done: false,
            still_ticks: 0,
            refs: Vec::with_capacity(cfg.horizon_steps + 1),
        })
    }

    /// The path being tracked.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its speed profile.
    pub fn profile(&self) -> &SpeedProfile {
        &self.profile
    }

    /// Index of the current gear segment.
    pub fn segment(&self) -> usize {
        self.segment
    }

    /// Index into the path of the current nearest point.
    pub fn nearest_point(&self) -> usize {
        self.profile.segments.get(self.segment).map_or(0, |s| s.start) + self.nearest
    }

    /// Tells a new tracker that the car has already stood still for `ticks` ticks (e.g.
    /// while the driver planned), so that its standing pre-steer keeps within
    /// `presteer_still_ticks` in all.
    pub fn set_still_ticks(&mut self, ticks: u32) {
        self.still_ticks = ticks;
    }

    /// Whether the goal has been reached and the car is holding there.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Errors of `state` against the current segment, without advancing anything.
    pub fn errors(&self, state: &VehicleState) -> TrackingErrors {
        let seg = &self.profile.segments[self.segment];
        let pj = self.project(seg, self.nearest, state);
        TrackingErrors {
            lateral_m: pj.lateral_m,
            heading_rad: pj.heading_rad,
            speed_mps: 0.0,
            remaining_m: seg.s_end_m() - pj.s_m,
        }
    }

    /// The action that holds the car where it is: full brake, wheels unchanged.
    pub fn hold_action(&self, state: &VehicleState) -> Action {
        let gear = self.profile.segments.get(self.segment).map_or(1.0, |s| s.gear.sign());
        Action::new(-1.0, self.steer_to_action(state.steer_rad), gear)
    }

    fn steer_to_action(&self, steer_rad: f64) -> f64 {
        (steer_rad / self.params.max_steer_rad).clamp(-1.0, 1.0)
    }

    fn project(&self, seg: &SegmentProfile, from: usize, state: &VehicleState) -> Projection {
        let pts = &self.path.points[seg.start..seg.end];
        let s_lim = seg.s_m[from] + self.cfg.search_window_m;
        let (px, py) = (state.pose.x_m, state.pose.y_m);
        let mut best = from;
        let mut best_d2 = f64::INFINITY;
        for (j, p) in pts.iter().enumerate().skip(from) {
            if seg.s_m[j] > s_lim {
                break;
            }
            let d2 = (p.pose.x_m - px).powi(2) + (p.pose.y_m - py).powi(2);
            if d2 < best_d2 {
                best_d2 = d2;
                best = j;
            }
        }
        let p = pts[best].pose;
        let (sn, cs) = p.yaw_rad.sin_cos();
        let (dx, dy) = (px - p.x_m, py - p.y_m);
        let sign = seg.gear.sign();
        let along = sign * (dx * cs + dy * sn);
        let lateral = -dx * sn + dy * cs;
        let yaw_ref = p.yaw_rad + sign * seg.curvature_1pm[best] * along;
        Projection {
            nearest: best,
            s_m: seg.s_m[best] + along,
            lateral_m: lateral,
            heading_rad: wrap_angle(state.pose.yaw_rad - yaw_ref),
        }
    }

    /// One control step for the car in `state`.
    pub fn step(&mut self, state: &VehicleState) -> Result<TrackStep, TrackError> {
        let moving = state.speed_mps.abs() >= self.cfg.stop_speed_mps;
        self.still_ticks = if moving { 0 } else { self.still_ticks.saturating_add(1) };
        // Advance over finished segments.
        let proj = loop {
            let seg = &self.profile.segments[self.segment];
            let pj = self.project(seg, self.nearest, state);
            let remaining = seg.s_end_m() - pj.s_m;
            if !self.done && !moving && remaining < self.cfg.cusp_tolerance_m {
                if self.segment + 1 < self.profile.segments.len() {
                    self.segment += 1;
                    self.nearest = 0;
                    continue;
                }
                self.done = true;
            }
            self.nearest = pj.nearest;
            break pj;
        };
        let seg = &self.profile.segments[self.segment];
        let sign = seg.gear.sign();
        let here = seg.sample(proj.s_m);
        let remaining = seg.s_end_m() - proj.s_m;
        let u = sign * state.speed_mps;
        let mut errors = TrackingErrors {
            lateral_m: proj.lateral_m,
            heading_rad: proj.heading_rad,
            speed_mps: 0.0,
            remaining_m: remaining,
        };
        if self.done {
            return Ok(TrackStep {
                proposal: self.hold_action(state),
                phase: TrackPhase::Done,
                segment: self.segment,
                errors,
            });
        }
        if u <= self.cfg.creep_speed_mps + self.cfg.stop_speed_mps
            && (state.steer_rad - here.steer_rad).abs() > self.cfg.presteer_tolerance_rad
            && remaining > self.cfg.cusp_tolerance_m
        {
            // Slow (typically just after a cusp) with the wheels far from the feed-forward:
            // turn them standing while the stop is short, then while rolling at creep
            // speed, so that no stop near the slot looks like "parked".
            let accel = if !moving && self.still_ticks <= self.cfg.presteer_still_ticks {
                -1.0
            } else {
                ((self.cfg.creep_speed_mps - u) / (self.cfg.dt_s * self.params.max_accel_mps2)).clamp(-1.0, 1.0)
            };
            return Ok(TrackStep {
                proposal: Action::new(accel, self.steer_to_action(here.steer_rad), sign),
                phase: TrackPhase::PreSteer,
                segment: self.segment,
                errors,
            });
        }

        // Nominal speed over the horizon, and the reference there.
        let s_end = seg.s_end_m();
        let vmin = self.cfg.profile.min_speed_mps;
        let dt = self.cfg.dt_s;
        self.refs.clear();
        let mut s = proj.s_m;
        let mut v_nom = Vec::with_capacity(self.cfg.horizon_steps + 1);
        for _ in 0..=self.cfg.horizon_steps {
            let smp = seg.sample(s);
            let v = if s >= s_end - 1e-6 { 0.0 } else { smp.speed_mps.max(vmin) };
            self.refs.push(HorizonPoint {
                speed_mps: sign * v,
                curvature_1pm: smp.curvature_1pm,
                steer_rad: smp.steer_rad,
            });
            v_nom.push(v);
            s = (s + v * dt).min(s_end);
        }
        let a_ref = (v_nom[1] - v_nom[0]) / dt;
        errors.speed_mps = u - v_nom[0];
        let x0 = SVector::<f64, TRACK_N>::new(
            proj.lateral_m,
            proj.heading_rad,
            state.steer_rad - here.steer_rad,
            errors.speed_mps,
        );
        let inp = self.model.first_input(&self.refs, &x0)?;
        let max_d = self.params.max_steer_rate_rad_s * dt;
        let steer_cmd = state.steer_rad + (inp[0] * dt).clamp(-max_d, max_d);
        let mut accel = ((a_ref + inp[1]) / self.params.max_accel_mps2).clamp(-1.0, 1.0);
        if u < self.cfg.creep_speed_mps {
            // Never stall short of the end: near a stop the LQR's small speed correction
            // rounds to a zero grid action (e.g. after a noisy tick pushed the car back).
            let creep = (self.cfg.creep_speed_mps - u) / (dt * self.params.max_accel_mps2);
            accel = accel.max(creep.min(1.0));
        }
        let brake_dist = u.max(0.0).powi(2) / (2.0 * self.cfg.stop_brake_fraction * self.params.max_accel_mps2);
        let stopping = remaining <= 0.0 || remaining - u.max(0.0) * dt <= brake_dist;
        if stopping {
            // The deceleration that stops the car at the segment's end (full brake when
            // that is more than the car has, or past the end). Braking harder than needed
            // stops it short of a cusp, where the pose differs from the next segment's by
            // the shortfall times both curvatures: a heading error the next, often
            // full-lock, segment starts with.
            let a_req = if remaining > 0.005 { u.max(0.0).powi(2) / (2.0 * remaining) } else { f64::INFINITY };
            accel = -(a_req / self.params.max_accel_mps2).min(1.0);
        }
        Ok(TrackStep {
            proposal: Action::new(accel, self.steer_to_action(steer_cmd), sign),
            phase: if stopping { TrackPhase::Stopping } else { TrackPhase::Driving },
            segment: self.segment,
            errors,
        })
    }
}

#[cfg(test)]
mod tests;
