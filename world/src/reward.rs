//! The reward (paper eqs. 8-12, DESIGN.md §7): `r = r_g + r_p + r_c + r_u`.
//!
//! Pure functions of recorded quantities, so the dataset builder can recompute rewards
//! from a recording with other constants without re-collecting. The environment fills
//! `r_g`, `r_p` and `r_c` into each [`crate::env::StepStatus`]; `r_u` needs the expert's
//! action and is computed by [`unsafe_penalty`] where both actions are known.
//!
//! The paper gives no constants. The defaults and why (with the paper's `gamma = 0.95`,
//! an effective horizon of `1 / (1 - gamma) = 20` ticks):
//!
//! - `lambda = 3`: `r_p` runs from `e^-3 ≈ 0.05` at the start to 1 at the target, a
//!   20x contrast, and is still `e^-1.5 ≈ 0.22` half-way, so the gradient is felt along
//!   the whole approach and not only in the last metres.
//! - `c_goal = 30`: success ends the episode, which forfeits the progress stream. A car
//!   dithering at the target forever collects up to `1 / (1 - gamma) = 20`; parking
//!   collects about `sum_{k<10} gamma^k + gamma^10 c_g = 8.0 + 0.60 c_g` (10 ticks of
//!   standstill, then the bonus). Finishing must pay more than dithering: `c_g > 20`;
//!   30 leaves a margin (26 vs 20).
//! - `c_collision = 20`: a collision costs at least the whole discounted progress
//!   stream at its best (20), so no shortcut through an obstacle can pay; on top of
//!   that the episode ends, forfeiting the rest of the stream.
//! - `c_unsafe = 1`: the largest single-step progress reward; deviating from the expert
//!   costs about one tick's progress. It shapes, it must not dominate `c_g` or `c_c`.
//! - `eps_action = 0.5`: grid atoms are 0.2 apart in acceleration and steering and 2
//!   apart in gear. A gear flip (distance >= 2) is always flagged, three atoms off in one
//!   dimension (0.6) or two in both (0.57) are; one atom off in both (0.28), the
//!   expert's own quantisation jitter, is not. About 95 % of uniform random grid actions
//!   (the data-collection noise, paper eq. 3) are flagged.
//! - `yaw_weight_m_per_rad = 2.35`: half the default car length. Turning the car by
//!   `theta` about its centre moves its bumpers by about `2.35 theta` metres, so the
//!   heading part of the SE(2) distance is measured in the same currency as the
//!   position part.

use crate::SimError;
use crate::geometry::Pose2;
use crate::vehicle::Action;
use serde::{Deserialize, Serialize};

/// Floor of `d_total` in [`progress`]: an episode that starts at (or very near) the
/// target still has a finite distance scale.
pub const MIN_TOTAL_DISTANCE_M: f64 = 1.0;

/// Reward constants (see the module docs for the defaults' reasons).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// `c_g`: terminal bonus for a successful park (eq. 9).
    pub c_goal: f64,
    /// `lambda`: decay rate of the progress reward `exp(-lambda d_t / d_total)` (eq. 10).
    pub lambda: f64,
    /// `c_c`: collision penalty, applied as `-c_c` (eq. 11).
    pub c_collision: f64,
    /// `c_u`: unsafe-action penalty, applied as `-c_u` (eq. 12).
    pub c_unsafe: f64,
    /// `eps_a`: an executed action at Euclidean distance `>= eps_a` from the expert's is unsafe.
    pub eps_action: f64,
    /// Weight `w` of the heading in the SE(2) distance `d = |dp| + w |dyaw|`.
    pub yaw_weight_m_per_rad: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            c_goal: 30.0,
            lambda: 3.0,
            c_collision: 20.0,
            c_unsafe: 1.0,
            eps_action: 0.5,
            yaw_weight_m_per_rad: 2.35,
        }
    }
}

impl RewardConfig {
    /// Checks that every constant is finite and positive (the weight may be 0).
    pub fn validate(&self) -> Result<(), SimError> {
        for (name, v) in [
            ("c_goal", self.c_goal),
            ("lambda", self.lambda),
            ("c_collision", self.c_collision),
            ("c_unsafe", self.c_unsafe),
            ("eps_action", self.eps_action),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!("reward.{name} must be > 0, got {v}")));
            }
        }
        let w = self.yaw_weight_m_per_rad;
        if !(w.is_finite() && w >= 0.0) {
            return Err(SimError::Config(format!("reward.yaw_weight_m_per_rad must be >= 0, got {w}")));
        }
        Ok(())
    }
}

/// The reward terms the environment knows each tick (all but `r_u`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// `r_g`: `c_g` on the tick the episode ends in success, else 0.
    pub goal: f64,
    /// `r_p`: `exp(-lambda d_t / d_total)`, in `(0, 1]`.
    pub progress: f64,
    /// `r_c`: `-c_c` on the tick the EV collides, else 0.
    pub collision: f64,
}

impl RewardTerms {
    /// `r_g + r_p + r_c`; add [`unsafe_penalty`] for the full reward.
    pub fn sum(&self) -> f64 {
        self.goal + self.progress + self.collision
    }
}

/// `r_g` (eq. 9): `c_g` if the EV parked within the success tolerances, else 0.
pub fn goal(cfg: &RewardConfig, success: bool) -> f64 {
    if success { cfg.c_goal } else { 0.0 }
}

/// `r_p` (eq. 10): `exp(-lambda d_t / d_total)`, with `d_total` floored at
/// [`MIN_TOTAL_DISTANCE_M`]. In `(0, 1]` for `d_t >= 0`.
pub fn progress(cfg: &RewardConfig, d_t: f64, d_total: f64) -> f64 {
    (-cfg.lambda * d_t.max(0.0) / d_total.max(MIN_TOTAL_DISTANCE_M)).exp()
}

/// `r_c` (eq. 11): `-c_c` if a collision occurred, else 0.
pub fn collision(cfg: &RewardConfig, collided: bool) -> f64 {
    if collided { -cfg.c_collision } else { 0.0 }
}

/// `r_u` (eq. 12): `-c_u` if `||executed - expert||_2 >= eps_a`, else 0 (both actions
/// clamped to `[-1, 1]^3` first, as the vehicle applies them).
pub fn unsafe_penalty(cfg: &RewardConfig, executed: Action, expert: Action) -> f64 {
    let (a, b) = (executed.clamped().to_array(), expert.clamped().to_array());
    let d2: f64 = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum();
    if d2.sqrt() >= cfg.eps_action { -cfg.c_unsafe } else { 0.0 }
}

/// The SE(2) distance `d = |dp| + w |dyaw|` (metres) between a car's centre pose and
/// its target pose, `w = yaw_weight_m_per_rad`, the yaw difference wrapped to `[0, pi]`.
pub fn se2_distance(cfg: &RewardConfig, pose: &Pose2, target: &Pose2) -> f64 {
    pose.distance(target) + cfg.yaw_weight_m_per_rad * pose.yaw_error(target)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn terms_follow_the_equations() {
        let c = RewardConfig::default();
        assert_eq!(goal(&c, true), 30.0);
        assert_eq!(goal(&c, false), 0.0);
        assert_eq!(collision(&c, true), -20.0);
        assert_eq!(collision(&c, false), 0.0);
        assert_eq!(progress(&c, 0.0, 25.0), 1.0);
        assert!((progress(&c, 25.0, 25.0) - (-3.0f64).exp()).abs() < 1e-15);
        assert!((progress(&c, 10.0, 20.0) - (-1.5f64).exp()).abs() < 1e-15);
        // d_total = 0 (started at the target) stays finite.
        assert!((progress(&c, 0.5, 0.0) - (-1.5f64).exp()).abs() < 1e-15);
        let t = RewardTerms { goal: 30.0, progress: 0.5, collision: 0.0 };
        assert_eq!(t.sum(), 30.5);
    }

    #[test]
    fn unsafe_penalty_threshold() {
        let c = RewardConfig::default();
        let a = Action::new(0.2, -0.4, 1.0);
        assert_eq!(unsafe_penalty(&c, a, a), 0.0);
        // One atom off in both accel and steer: 0.28 < 0.5.
        assert_eq!(unsafe_penalty(&c, Action::new(0.4, -0.2, 1.0), a), 0.0);
        // Exactly eps_a counts (>=).
        assert_eq!(unsafe_penalty(&c, Action::new(0.5, -0.4, 1.0), Action::new(0.0, -0.4, 1.0)), -1.0);
        // Gear flip.
        assert_eq!(unsafe_penalty(&c, Action::new(0.2, -0.4, -1.0), a), -1.0);
        // Out-of-range components are clamped first.
        assert_eq!(unsafe_penalty(&c, Action::new(5.0, 0.0, 1.0), Action::new(1.0, 0.0, 1.0)), 0.0);
    }

    #[test]
    fn se2_distance_adds_weighted_yaw() {
        let c = RewardConfig::default();
        let t = Pose2::new(1.0, 2.0, PI / 2.0);
        let p = Pose2::new(4.0, 6.0, -PI / 2.0 + 0.1);
        let d = se2_distance(&c, &p, &t);
        assert!((d - (5.0 + 2.35 * (PI - 0.1))).abs() < 1e-12, "{d}");
        assert_eq!(se2_distance(&c, &t, &t), 0.0);
    }

    #[test]
    fn bad_constants_are_rejected() {
        assert!(RewardConfig::default().validate().is_ok());
        let c = RewardConfig { lambda: 0.0, ..RewardConfig::default() };
        assert!(c.validate().unwrap_err().to_string().contains("lambda"));
    }
}
