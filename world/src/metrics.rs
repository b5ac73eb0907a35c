//! Episode outcomes and the paper's evaluation metrics (§V).
//!
//! - TSR, TFR, CR, TR: fractions (0..1) of *all* episodes ending in success, target
//!   failure, collision and timeout; they sum to 1.
//! - APE (m), AOE (deg), APT (s): means over the episodes that neither collided nor timed
//!   out (success + target failure). With no such episode they are `None` (JSON `null`),
//!   never NaN, so that a table shows "–" rather than a number that is not one.
//! - Strict TSR: fraction of all episodes that succeeded *and* ended within the strict
//!   tolerances (0.6 m lateral, 1.0 m longitudinal, 10 deg by default, as E2E-Parking).
//!
//! An empty slice gives `episodes = 0`, all rates 0 and all means `None`.

use crate::env::Collision;
use crate::scenario::TaskType;
use serde::{Deserialize, Serialize};
use std::fmt;

/// How an episode ended (DESIGN.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Stood still near the target within the position and yaw tolerances.
    Success,
    /// Stood still near the target, outside the tolerances.
    TargetFailure,
    /// A car touched a car, a wall or the other vehicle.
    Collision,
    /// The time limit passed.
    Timeout,
}

impl Outcome {
    /// The snake-case name (`"success"`, `"target_failure"`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::TargetFailure => "target_failure",
            Outcome::Collision => "collision",
            Outcome::Timeout => "timeout",
        }
    }

    /// Whether the episode counts toward APE, AOE and APT (neither collision nor timeout).
    pub fn ended_parked(self) -> bool {
        matches!(self, Outcome::Success | Outcome::TargetFailure)
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One finished episode: outcome and the EV's final errors against its target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Scenario seed.
    pub seed: u64,
    /// Scenario task type.
    pub task_type: TaskType,
    /// The EV's target slot.
    pub ev_slot: u8,
    /// How it ended.
    pub outcome: Outcome,
    /// The collision, for [`Outcome::Collision`].
    pub collision: Option<Collision>,
    /// Distance from the EV's box centre to the slot centre at the end.
    pub position_error_m: f64,
    /// Absolute heading difference to the nose-in slot heading at the end, `[0, 180]`.
    pub yaw_error_deg: f64,
    /// Signed offset of the EV's centre across the slot (slot frame y, positive to the
    /// left of the nose-in heading).
    pub lateral_error_m: f64,
    /// Signed offset of the EV's centre along the slot (slot frame x, positive deeper
    /// into the slot).
    pub longitudinal_error_m: f64,
    /// Success within the strict tolerances.
    pub strict_success: bool,
    /// Sim time of the end event (the parking time, APT's sample, for parked episodes).
    pub duration_s: f64,
}

/// One row of the paper's tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Number of episodes.
    pub episodes: usize,
    /// Target success rate, 0..1.
    pub tsr: f64,
    /// Target failure rate, 0..1.
    pub tfr: f64,
    /// Collision rate, 0..1.
    pub cr: f64,
    /// Timeout rate, 0..1.
    pub tr: f64,
    /// Average position error (m) over success + target failure; `None` without any.
    pub ape_m: Option<f64>,
    /// Average orientation error (deg) over success + target failure.
    pub aoe_deg: Option<f64>,
    /// Average parking time (s) over success + target failure.
    pub apt_s: Option<f64>,
    /// Strict target success rate, 0..1.
    pub strict_tsr: f64,
    /// 95 % Wilson score interval of `tsr`, `[low, high]` ([`wilson95`]).
    #[serde(default)]
    pub tsr_ci95: [f64; 2],
    /// ... of `tfr`.
    #[serde(default)]
    pub tfr_ci95: [f64; 2],
    /// ... of `cr`.
    #[serde(default)]
    pub cr_ci95: [f64; 2],
    /// ... of `tr`.
    #[serde(default)]
    pub tr_ci95: [f64; 2],
}

/// The 95 % Wilson score interval `[low, high]` of a rate of `k` in `n` (z = 1.96);
/// `[0, 1]` when `n` is 0. Unlike `p +- z sqrt(p (1 - p) / n)` it is never empty at
/// 0 or `n` successes: 240 of 240 gives `[0.984, 1]`, so "99 %" needs more than 240.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let z2n = z * z / nf;
    let centre = (p + z2n / 2.0) / (1.0 + z2n);
    let half = z * (p * (1.0 - p) / nf + z2n / (4.0 * nf)).sqrt() / (1.0 + z2n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The metrics' entry point: `Metrics::from_episodes(&results)`.
pub type Metrics = MetricsRow;

impl MetricsRow {
    /// Aggregates episodes as the paper §V defines (see the module docs).
    pub fn from_episodes(episodes: &[EpisodeResult]) -> MetricsRow {
        let n = episodes.len();
        let count = |o: Outcome| episodes.iter().filter(|e| e.outcome == o).count();
        let rate = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
        let parked: Vec<&EpisodeResult> = episodes.iter().filter(|e| e.outcome.ended_parked()).collect();
        let mean = |f: fn(&EpisodeResult) -> f64| {
            if parked.is_empty() { None } else { Some(parked.iter().map(|e| f(e)).sum::<f64>() / parked.len() as f64) }
        };
        let strict = episodes.iter().filter(|e| e.outcome == Outcome::Success && e.strict_success).count();
        MetricsRow {
            episodes: n,
            tsr: rate(count(Outcome::Success)),
            tfr: rate(count(Outcome::TargetFailure)),
            cr: rate(count(Outcome::Collision)),
            tr: rate(count(Outcome::Timeout)),
            ape_m: mean(|e| e.position_error_m),
            aoe_deg: mean(|e| e.yaw_error_deg),
            apt_s: mean(|e| e.duration_s),
            strict_tsr: rate(strict),
            tsr_ci95: wilson95(count(Outcome::Success), n),
            tfr_ci95: wilson95(count(Outcome::TargetFailure), n),
            cr_ci95: wilson95(count(Outcome::Collision), n),
            tr_ci95: wilson95(count(Outcome::Timeout), n),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_intervals_match_published_values() {
        // Newcombe (1998), table I: 81/263 -> [0.2553, 0.3662]; 15/148 -> [0.0624, 0.1605].
        let [lo, hi] = wilson95(81, 263);
        assert!((lo - 0.2553).abs() < 5e-4 && (hi - 0.3662).abs() < 5e-4, "{lo} {hi}");
        let [lo, hi] = wilson95(15, 148);
        assert!((lo - 0.0624).abs() < 5e-4 && (hi - 0.1605).abs() < 5e-4, "{lo} {hi}");
        let [lo, hi] = wilson95(240, 240);
        assert!((lo - 0.9843).abs() < 5e-4 && hi == 1.0, "{lo} {hi}");
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
        let [lo, hi] = wilson95(0, 120);
        assert!(lo == 0.0 && (hi - 0.0310).abs() < 5e-4, "{hi}");
    }

    fn ep(outcome: Outcome, pos: f64, yaw: f64, t: f64, strict: bool) -> EpisodeResult {
        EpisodeResult {
            seed: 0,
            task_type: TaskType::I,
            ev_slot: 15,
            outcome,
            collision: None,
            position_error_m: pos,
            yaw_error_deg: yaw,
            lateral_error_m: 0.0,
            longitudinal_error_m: pos,
            strict_success: strict,
            duration_s: t,
        }
    }

    #[test]
    fn rates_and_means_follow_the_paper() {
        let eps = [
            ep(Outcome::Success, 0.2, 4.0, 20.0, true),
            ep(Outcome::Success, 1.0, 12.0, 30.0, false),
            ep(Outcome::TargetFailure, 2.1, 40.0, 25.0, false),
            ep(Outcome::Collision, 9.0, 90.0, 7.0, false),
            ep(Outcome::Timeout, 15.0, 80.0, 45.0, false),
            // A strict flag on a non-success never counts.
            ep(Outcome::Collision, 0.1, 1.0, 3.0, true),
            ep(Outcome::Success, 0.3, 2.0, 24.0, true),
            ep(Outcome::Timeout, 1.0, 1.0, 45.0, false),
        ];
        let m = Metrics::from_episodes(&eps);
        assert_eq!(m.episodes, 8);
        assert_eq!(m.tsr, 3.0 / 8.0);
        assert_eq!(m.tfr, 1.0 / 8.0);
        assert_eq!(m.cr, 2.0 / 8.0);
        assert_eq!(m.tr, 2.0 / 8.0);
        assert!((m.tsr + m.tfr + m.cr + m.tr - 1.0).abs() < 1e-15);
        assert_eq!(m.strict_tsr, 2.0 / 8.0);
        // Means over success + target failure only: episodes 0, 1, 2, 6.
        assert!((m.ape_m.unwrap() - (0.2 + 1.0 + 2.1 + 0.3) / 4.0).abs() < 1e-12);
        assert!((m.aoe_deg.unwrap() - (4.0 + 12.0 + 40.0 + 2.0) / 4.0).abs() < 1e-12);
        assert!((m.apt_s.unwrap() - (20.0 + 30.0 + 25.0 + 24.0) / 4.0).abs() < 1e-12);
    }

    #[test]
    fn no_parked_episode_gives_none_and_empty_gives_zero_rates() {
        let m = Metrics::from_episodes(&[
            ep(Outcome::Collision, 1.0, 1.0, 1.0, false),
            ep(Outcome::Timeout, 1.0, 1.0, 45.0, false),
        ]);
        assert_eq!((m.cr, m.tr, m.tsr), (0.5, 0.5, 0.0));
        assert_eq!((m.ape_m, m.aoe_deg, m.apt_s), (None, None, None));
        let e = Metrics::from_episodes(&[]);
        assert_eq!(e.episodes, 0);
        assert_eq!((e.tsr, e.tfr, e.cr, e.tr, e.strict_tsr), (0.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(e.ape_m, None);
    }

    #[test]
    fn json_field_names() {
        let m = Metrics::from_episodes(&[ep(Outcome::TargetFailure, 2.0, 5.0, 10.0, false)]);
        let v: serde_json::Value = serde_json::to_value(&m).unwrap();
        for k in ["episodes", "tsr", "tfr", "cr", "tr", "ape_m", "aoe_deg", "apt_s", "strict_tsr"] {
            assert!(v.get(k).is_some(), "missing {k} in {v}");
        }
        assert_eq!(v["tfr"], 1.0);
        assert_eq!(serde_json::to_value(Outcome::TargetFailure).unwrap(), "target_failure");
        let none = serde_json::to_value(Metrics::from_episodes(&[])).unwrap();
        assert!(none["ape_m"].is_null());
        let back: MetricsRow = serde_json::from_value(v).unwrap();
        assert_eq!(back, m);
    }
}
