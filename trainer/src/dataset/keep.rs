//! Which episodes of a recording the data set keeps ([`KeepHolds`]): a collection of a
//! rare scene (the type iii EV holding for a late OV, issue 14) is drawn at random and
//! only its episodes that hold the scene are built into the data set, so the scene is
//! common in the data without as many of its type's other episodes beside it.

use seg_lidar::observation::{ego_motion, target_in_ev_frame};
use seg_world::{VehicleParams, VehicleState};
use serde::{Deserialize, Serialize};

/// Keep an episode only if the EV holds in it: a standstill run (`|v| < still_mps`,
/// the sampler's [`crate::config::SamplingConfig::still_speed_mps`]) that begins
/// farther than `far_m` from the target after the car has moved and lasts at least
/// `min_s` (as [`crate::config::SamplingConfig::hold_far_m`] counts a hold).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeepHolds {
    /// The hold lasts at least this long, seconds.
    pub min_s: f64,
    /// It begins farther than this from the target (box centre to slot centre), metres.
    pub far_m: f64,
    /// Below this speed the car stands, m/s.
    #[serde(default = "default_still_mps")]
    pub still_mps: f64,
}

fn default_still_mps() -> f64 {
    0.25
}

impl KeepHolds {
    /// Checks the settings; the error names the bad one.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("min_s", self.min_s), ("far_m", self.far_m), ("still_mps", self.still_mps)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("keep.{name} = {v} must be finite and >= 0"));
            }
        }
        if self.still_mps == 0.0 {
            return Err("keep.still_mps = 0: no state would count as standing".to_owned());
        }
        Ok(())
    }

    /// The longest hold of the episode whose EV states (one per tick, `dt_s` apart)
    /// are `ego`, in seconds (0 when it has none).
    pub fn longest_hold_s(
        &self,
        ego: &[VehicleState],
        params: &VehicleParams,
        target: &seg_world::Pose2,
        dt_s: f64,
    ) -> f64 {
        // The data set's own rows of the episode (`motion[0]` = v, `pose`), read as the
        // sampler reads them.
        let speed: Vec<f32> = ego.iter().map(|s| ego_motion(s)[0]).collect();
        let pose: Vec<f32> = ego.iter().flat_map(|s| target_in_ev_frame(s, params, target)).collect();
        let episode = vec![0i64; ego.len()];
        let longest = crate::data::hold_runs(&speed, &episode, &pose, self.still_mps as f32, self.far_m)
            .map(|(i, j)| j - i)
            .max()
            .unwrap_or(0);
        longest as f64 * dt_s
    }

    /// Whether the episode holds long enough ([`Self::longest_hold_s`] >= `min_s`).
    pub fn keeps(&self, ego: &[VehicleState], params: &VehicleParams, target: &seg_world::Pose2, dt_s: f64) -> bool {
        let hold = self.longest_hold_s(ego, params, target, dt_s);
        hold > 0.0 && hold + 1e-9 >= self.min_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seg_world::Pose2;

    /// Straight along +x towards a target at x = 20: `speeds` per tick, the car at
    /// x = 0.5 m per moving tick (so the distance to the target shrinks as it moves).
    fn drive(speeds: &[f64]) -> (Vec<VehicleState>, VehicleParams, Pose2) {
        let params = VehicleParams::default();
        let mut x = 0.0;
        let ego = speeds
            .iter()
            .map(|&v| {
                let s = VehicleState { pose: Pose2::new(x, 0.0, 0.0), speed_mps: v, ..VehicleState::default() };
                x += 0.1 * v;
                s
            })
            .collect();
        (ego, params, Pose2::new(20.0, 0.0, 0.0))
    }

    #[test]
    fn a_hold_is_a_standstill_after_moving_far_from_the_target() {
        let keep = KeepHolds { min_s: 1.0, far_m: 8.0, still_mps: 0.25 };
        // 10 ticks standing at the start (not a hold: the car has not moved), 20 moving,
        // 12 standing (1.2 s) far from the target, then moving again.
        let mut v = vec![0.0; 10];
        v.extend([2.0; 20]);
        v.extend([0.1; 12]);
        v.extend([2.0; 5]);
        let (ego, p, t) = drive(&v);
        assert!((keep.longest_hold_s(&ego, &p, &t, 0.1) - 1.2).abs() < 1e-9);
        assert!(keep.keeps(&ego, &p, &t, 0.1));
        // The same hold shorter than min_s is not kept.
        assert!(!KeepHolds { min_s: 1.3, ..keep }.keeps(&ego, &p, &t, 0.1));
        // Standing only at the start is no hold at any length.
        let (ego, p, t) = drive(&[0.0; 40]);
        assert_eq!(keep.longest_hold_s(&ego, &p, &t, 0.1), 0.0);
        assert!(!KeepHolds { min_s: 0.0, ..keep }.keeps(&ego, &p, &t, 0.1));
    }

    #[test]
    fn a_stop_near_the_target_is_no_hold() {
        // 160 moving ticks at 1 m/s bring the car's box centre near the target, then it stands.
        let mut v = vec![1.0; 160];
        v.extend([0.0; 30]);
        let (ego, p, t) = drive(&v);
        let near = target_in_ev_frame(&ego[160], &p, &t);
        assert!(near[0].hypot(near[1]) < 8.0, "the stop is {near:?} from the target");
        let keep = KeepHolds { min_s: 1.0, far_m: 8.0, still_mps: 0.25 };
        assert_eq!(keep.longest_hold_s(&ego, &p, &t, 0.1), 0.0);
        assert!(KeepHolds { far_m: 0.0, ..keep }.keeps(&ego, &p, &t, 0.1));
    }

    #[test]
    fn bad_settings_are_named() {
        let ok = KeepHolds { min_s: 3.0, far_m: 8.0, still_mps: 0.25 };
        assert!(ok.validate().is_ok());
        assert!(KeepHolds { min_s: -1.0, ..ok }.validate().unwrap_err().contains("keep.min_s"));
        assert!(KeepHolds { far_m: f64::NAN, ..ok }.validate().unwrap_err().contains("keep.far_m"));
        assert!(KeepHolds { still_mps: 0.0, ..ok }.validate().unwrap_err().contains("keep.still_mps"));
        let t: KeepHolds = toml::from_str("min_s = 3.0\nfar_m = 8.0\n").unwrap();
        assert_eq!(t, ok);
        assert!(toml::from_str::<KeepHolds>("min_s = 3.0\nfar_m = 8.0\nmin = 1\n").is_err());
    }
}
