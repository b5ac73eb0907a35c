//! The learning state `s_t = (D_t, p_t, m_t)` (DESIGN.md §3, paper §III).
//!
//! - `D_t`: the last `K` scans, oldest first; at episode start (the first push after
//!   [`ObservationBuilder::reset`]) the stack is padded by repeating the first scan.
//! - `p_t`: the target pose in the EV frame, `(dx, dy, dyaw)`. The EV frame is the EV box
//!   centre with the EV heading (the lidar origin); the target is the target car-centre
//!   pose (the slot centre with the nose-in heading); `dyaw` is wrapped to `(-pi, pi]`.
//! - `m_t`: the ego motion `(v, dv/dt, delta)`: signed speed (m/s), the mean acceleration
//!   of the last step (m/s^2) and the front-wheel steering angle (rad), as the world's
//!   `VehicleState` reports them. The paper's `m_t` is `(v, dv/dt)`; the steering angle
//!   is ours. With the steering-rate limit of our vehicle, the expert turns its wheels at
//!   a standstill before it sets off (at the start and at every cusp): without `delta`,
//!   those ticks and the tick it sets off are one state with two labels ("brake", "go"),
//!   and a learned policy that picks "brake" never moves.
//!
//! The encoder (DESIGN.md §7) reads `d_t` ([`Observation::latest_scan`]) and the `K - 1`
//! temporal differences `dD_t` ([`Observation::temporal_diffs_into`]).

use crate::cast::box_center;
use crate::scan::Scan;
use crate::{LidarConfig, LidarError};
use seg_world::{Pose2, VehicleParams, VehicleState};
use serde::{Deserialize, Serialize};

/// Width of `m_t`.
pub const MOTION_DIM: usize = 3;

/// Largest stack depth [`ObservationConfig::validate`] accepts.
pub const MAX_K: usize = 64;

/// Shape of the learning state.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObservationConfig {
    /// Number of stacked scans `K` (at least 2, so that `dD_t` is not empty).
    pub k: usize,
    /// Redraw the `K - 1` older scans of the stack as seen from the current lidar pose
    /// ([`crate::warp`]), so that `dD_t` shows what moved rather than the EV's own
    /// motion. Off (the default): the paper's stack of raw scans.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub motion_compensate: bool,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self { k: 4, motion_compensate: false }
    }
}

impl ObservationConfig {
    /// Checks `2 <= k <= MAX_K`.
    pub fn validate(&self) -> Result<(), LidarError> {
        if !(2..=MAX_K).contains(&self.k) {
            return Err(LidarError::Config(format!("observation.k must be in 2..={MAX_K}, got {}", self.k)));
        }
        Ok(())
    }
}

/// One learning state `s_t`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Stack depth `K`.
    pub k: usize,
    /// Beams per scan `L`.
    pub beams: usize,
    /// `D_t`, `K x L` row-major, oldest scan first: `scans[j * L + i]` is beam `i` of
    /// `d_{t-K+1+j}` (metres).
    pub scans: Vec<f32>,
    /// `p_t = (dx_m, dy_m, dyaw_rad)` of the target in the EV frame.
    pub target_pose: [f32; 3],
    /// `m_t = (v_mps, dv_dt_mps2, steer_rad)`.
    pub ego_motion: [f32; MOTION_DIM],
}

impl Observation {
    /// Scan `j` of the stack, `j = 0` the oldest (`d_{t-K+1}`), `j = K - 1` the latest.
    pub fn scan(&self, j: usize) -> &[f32] {
        &self.scans[j * self.beams..(j + 1) * self.beams]
    }

    /// `d_t`, the latest scan.
    pub fn latest_scan(&self) -> &[f32] {
        self.scan(self.k - 1)
    }

    /// Length of `dD_t`: `(K - 1) * L`.
    pub fn temporal_diffs_len(&self) -> usize {
        (self.k - 1) * self.beams
    }

    /// `dD_t` into `out` (cleared first): `(K - 1) x L` row-major, oldest difference
    /// first; row `j` is `d_{t-K+2+j} - d_{t-K+1+j}`, so the last row is `d_t - d_{t-1}`.
    pub fn temporal_diffs_into(&self, out: &mut Vec<f32>) {
        out.clear();
        let l = self.beams;
        for j in 1..self.k {
            let (prev, cur) = (&self.scans[(j - 1) * l..j * l], &self.scans[j * l..(j + 1) * l]);
            out.extend(cur.iter().zip(prev).map(|(c, p)| c - p));
        }
    }

    /// `dD_t` as a new vector; see [`Observation::temporal_diffs_into`].
    pub fn temporal_diffs(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.temporal_diffs_len());
        self.temporal_diffs_into(&mut v);
        v
    }

    /// Length of [`Observation::flat_into`]'s output: `(K - 1) * L + L + 3 + 3`.
    pub fn flat_len(&self) -> usize {
        self.k * self.beams + 3 + MOTION_DIM
    }

    /// The encoder's input as one vector (cleared first):
    /// `[dD_t ((K-1) x L) | d_t (L) | p_t (3) | m_t (3)]`.
    pub fn flat_into(&self, out: &mut Vec<f32>) {
        self.temporal_diffs_into(out);
        out.extend_from_slice(self.latest_scan());
        out.extend_from_slice(&self.target_pose);
        out.extend_from_slice(&self.ego_motion);
    }

    /// [`Observation::flat_into`] as a new vector.
    pub fn flat(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.flat_len());
        self.flat_into(&mut v);
        v
    }
}

/// Builds [`Observation`]s from successive scans; holds the last `K` in a ring buffer.
#[derive(Clone, Debug)]
pub struct ObservationBuilder {
    k: usize,
    beams: usize,
    /// `K` slots of `L` ranges.
    ring: Vec<f32>,
    /// The lidar pose (EV box centre) of each slot.
    poses: Vec<Pose2>,
    /// The warp of [`ObservationConfig::motion_compensate`] (`None`: raw scans).
    warp: Option<crate::warp::Warp>,
    /// `range_min`, `range_max` of the lidar.
    range: (f32, f32),
    /// Slot of the oldest scan.
    oldest: usize,
    /// Whether a scan has been pushed since the last reset.
    started: bool,
}

impl ObservationBuilder {
    /// A builder for scans of `lidar`'s beam count; both configs are validated.
    pub fn new(cfg: &ObservationConfig, lidar: &LidarConfig) -> Result<Self, LidarError> {
        cfg.validate()?;
        lidar.validate()?;
        Ok(Self {
            k: cfg.k,
            beams: lidar.beams,
            ring: vec![0.0; cfg.k * lidar.beams],
            poses: vec![Pose2::default(); cfg.k],
            warp: cfg.motion_compensate.then(|| crate::warp::Warp::new(lidar.beams)),
            range: (lidar.range_min_m as f32, lidar.range_max_m as f32),
            oldest: 0,
            started: false,
        })
    }

    /// Starts a new episode: the next push pads the stack with its scan.
    pub fn reset(&mut self) {
        self.started = false;
        self.oldest = 0;
    }

    /// Stack depth `K`.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Beams per scan `L`.
    pub fn beams(&self) -> usize {
        self.beams
    }

    /// Adds `scan` (taken at `ego`) and returns the state `s_t`.
    ///
    /// `target` is the target car-centre pose (slot centre, nose-in heading).
    pub fn push(
        &mut self,
        scan: &Scan,
        ego: &VehicleState,
        ego_params: &VehicleParams,
        target: &Pose2,
    ) -> Result<Observation, LidarError> {
        let mut out = Observation::default();
        self.push_into(scan, ego, ego_params, target, &mut out)?;
        Ok(out)
    }

    /// [`ObservationBuilder::push`] into an existing observation, reusing its buffer.
    pub fn push_into(
        &mut self,
        scan: &Scan,
        ego: &VehicleState,
        ego_params: &VehicleParams,
        target: &Pose2,
        out: &mut Observation,
    ) -> Result<(), LidarError> {
        self.push_ranges_into(&scan.ranges_m, ego, ego_params, target, out)
    }

    /// [`ObservationBuilder::push_into`] of a scan's ranges alone (e.g. a data set's
    /// frames).
    pub fn push_ranges_into(
        &mut self,
        ranges_m: &[f32],
        ego: &VehicleState,
        ego_params: &VehicleParams,
        target: &Pose2,
        out: &mut Observation,
    ) -> Result<(), LidarError> {
        let l = self.beams;
        if ranges_m.len() != l {
            return Err(LidarError::BeamCount { expected: l, got: ranges_m.len() });
        }
        let here = box_center(ego, ego_params);
        if self.started {
            // Overwrite the oldest slot; the next one becomes the oldest.
            self.ring[self.oldest * l..(self.oldest + 1) * l].copy_from_slice(ranges_m);
            self.poses[self.oldest] = here;
            self.oldest = (self.oldest + 1) % self.k;
        } else {
            for slot in self.ring.chunks_exact_mut(l) {
                slot.copy_from_slice(ranges_m);
            }
            self.poses.fill(here);
            self.oldest = 0;
            self.started = true;
        }
        out.k = self.k;
        out.beams = l;
        out.scans.clear();
        let split = self.oldest * l;
        out.scans.extend_from_slice(&self.ring[split..]);
        out.scans.extend_from_slice(&self.ring[..split]);
        if let Some(warp) = &mut self.warp {
            let (lo, hi) = self.range;
            let (older, latest) = out.scans.split_at_mut((self.k - 1) * l);
            for (j, dst) in older.chunks_exact_mut(l).enumerate() {
                let slot = (self.oldest + j) % self.k;
                let src = &self.ring[slot * l..(slot + 1) * l];
                warp.warp_into(src, &self.poses[slot], &here, latest, lo, hi, dst);
            }
        }
        out.target_pose = target_in_ev_frame(ego, ego_params, target);
        out.ego_motion = ego_motion(ego);
        Ok(())
    }
}

/// `m_t` of the EV state `ego`: `(v, dv/dt, steering angle)`.
pub fn ego_motion(ego: &VehicleState) -> [f32; MOTION_DIM] {
    [ego.speed_mps as f32, ego.accel_mps2 as f32, ego.steer_rad as f32]
}

/// `p_t`: `target` in the EV frame (EV box centre and heading), yaw in `(-pi, pi]`.
pub fn target_in_ev_frame(ego: &VehicleState, ego_params: &VehicleParams, target: &Pose2) -> [f32; 3] {
    let rel = box_center(ego, ego_params).relative(target);
    let mut yaw = rel.yaw_rad as f32;
    // Rounding to f32 may land on -pi; keep the half-open interval.
    if yaw <= -std::f32::consts::PI {
        yaw = std::f32::consts::PI;
    }
    [rel.x_m as f32, rel.y_m as f32, yaw]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    const L: usize = 5;

    fn lidar_cfg() -> LidarConfig {
        LidarConfig { beams: L, ..LidarConfig::default() }
    }

    /// A scan whose beam `i` reads `base + i`.
    fn scan(base: f32) -> Scan {
        Scan { ranges_m: (0..L).map(|i| base + i as f32).collect(), range_max_m: 80.0, ..Scan::default() }
    }

    fn builder() -> ObservationBuilder {
        ObservationBuilder::new(&ObservationConfig::default(), &lidar_cfg()).unwrap()
    }

    fn at_rest() -> VehicleState {
        VehicleState::at_rest(Pose2::default())
    }

    fn push(b: &mut ObservationBuilder, base: f32) -> Observation {
        b.push(&scan(base), &at_rest(), &VehicleParams::default(), &Pose2::new(10.0, 0.0, 0.0)).unwrap()
    }

    #[test]
    fn first_push_pads_with_the_first_scan() {
        let mut b = builder();
        let o = push(&mut b, 10.0);
        assert_eq!((o.k, o.beams, o.scans.len()), (4, L, 4 * L));
        for j in 0..4 {
            assert_eq!(o.scan(j), scan(10.0).ranges_m.as_slice(), "slot {j}");
        }
        assert!(o.temporal_diffs().iter().all(|&d| d == 0.0));
        // After a reset the next episode pads again.
        push(&mut b, 20.0);
        b.reset();
        let o = push(&mut b, 30.0);
        assert!((0..4).all(|j| o.scan(j)[0] == 30.0));
    }

    #[test]
    fn stack_shifts_oldest_first() {
        let mut b = builder();
        let bases = [0.0, 100.0, 200.0, 300.0, 400.0, 500.0, 600.0];
        for (t, &base) in bases.iter().enumerate() {
            let o = push(&mut b, base);
            // Slot j holds d_{t-3+j}, with d_0 repeated before the episode start.
            for j in 0..4 {
                let want = bases[(t + j).saturating_sub(3)];
                assert_eq!(o.scan(j)[0], want, "t {t} slot {j}");
                assert_eq!(o.scan(j)[L - 1], want + (L - 1) as f32);
            }
            assert_eq!(o.latest_scan()[0], base);
        }
    }

    #[test]
    fn temporal_diffs_and_flat_layout() {
        let mut b = builder();
        let mut o = Observation::default();
        for base in [1.0, 2.0, 4.0, 8.0] {
            b.push_into(&scan(base), &at_rest(), &VehicleParams::default(), &Pose2::default(), &mut o).unwrap();
        }
        // dD_t rows, oldest first: d_{t-2} - d_{t-3}, d_{t-1} - d_{t-2}, d_t - d_{t-1}.
        let d = o.temporal_diffs();
        assert_eq!(d.len(), o.temporal_diffs_len());
        assert_eq!(d.len(), 3 * L);
        for (row, want) in [1.0, 2.0, 4.0].iter().enumerate() {
            assert!(d[row * L..(row + 1) * L].iter().all(|v| v == want), "row {row}: {d:?}");
        }
        let f = o.flat();
        assert_eq!(f.len(), o.flat_len());
        assert_eq!(&f[..3 * L], d.as_slice());
        assert_eq!(&f[3 * L..4 * L], o.latest_scan());
        assert_eq!(&f[4 * L..4 * L + 3], &o.target_pose);
        assert_eq!(&f[4 * L + 3..], &o.ego_motion);
        assert_eq!(o.latest_scan(), scan(8.0).ranges_m.as_slice());
    }

    fn assert_pose(got: [f32; 3], want: [f64; 3]) {
        for k in 0..3 {
            assert!((f64::from(got[k]) - want[k]).abs() < 1e-5, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn target_pose_in_ev_frame() {
        let p = VehicleParams::default();
        let off = p.center_offset_m();
        assert!((off - 1.4375).abs() < 1e-12);
        // EV facing east, rear axle at the origin: its box centre is (1.4375, 0).
        let ev = at_rest();
        assert_pose(target_in_ev_frame(&ev, &p, &Pose2::new(off + 10.0, 5.0, FRAC_PI_2)), [10.0, 5.0, FRAC_PI_2]);
        // EV facing north: world offset (-5, 10) is 10 ahead and 5 to the left.
        let ev = VehicleState::at_rest(Pose2::new(0.0, 0.0, FRAC_PI_2));
        assert_pose(target_in_ev_frame(&ev, &p, &Pose2::new(-5.0, off + 10.0, PI)), [10.0, 5.0, FRAC_PI_2]);
        // Behind and to the right, yaw wrapped: 3.0 -> -3.0 is +0.2832, not -6.
        let ev = VehicleState::at_rest(Pose2::new(2.0, 1.0, 3.0));
        let c = ev.pose.advanced(off);
        let (s, co) = 3.0f64.sin_cos();
        // A point 4 m behind and 2 m right of the centre, in world coordinates.
        let target = Pose2::new(c.x_m - 4.0 * co + 2.0 * s, c.y_m - 4.0 * s - 2.0 * co, -3.0);
        assert_pose(target_in_ev_frame(&ev, &p, &target), [-4.0, -2.0, 2.0 * PI - 6.0]);
        // Exactly opposite headings give +pi, never -pi.
        let yaw = target_in_ev_frame(&at_rest(), &p, &Pose2::new(0.0, 0.0, -PI))[2];
        assert_eq!(yaw, std::f32::consts::PI);
    }

    #[test]
    fn ego_motion_is_speed_accel_and_steering_angle() {
        let mut b = builder();
        let ev = VehicleState { speed_mps: -1.25, accel_mps2: 0.5, steer_rad: -0.375, ..at_rest() };
        let o = b.push(&scan(0.0), &ev, &VehicleParams::default(), &Pose2::default()).unwrap();
        assert_eq!(o.ego_motion, [-1.25, 0.5, -0.375]);
    }

    #[test]
    fn wrong_beam_count_is_an_error() {
        let mut b = builder();
        let bad = Scan { ranges_m: vec![1.0; L + 1], ..Scan::default() };
        let e = b.push(&bad, &at_rest(), &VehicleParams::default(), &Pose2::default()).unwrap_err();
        assert_eq!(e, LidarError::BeamCount { expected: L, got: L + 1 });
        // The failed push did not start the episode.
        assert!((0..4).all(|j| push(&mut b, 7.0).scan(j)[0] == 7.0));
    }

    #[test]
    fn config_validation_and_serde() {
        assert!(ObservationConfig { k: 1, ..Default::default() }.validate().is_err());
        assert!(ObservationConfig { k: MAX_K + 1, ..Default::default() }.validate().is_err());
        assert!(ObservationBuilder::new(&ObservationConfig { k: 0, ..Default::default() }, &lidar_cfg()).is_err());
        let c: ObservationConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(c.k, 4);
        assert!(serde_json::from_str::<ObservationConfig>(r#"{"K": 4}"#).is_err());
    }
}
