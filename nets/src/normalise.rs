//! Observations and their normalisation (statistics stored in every checkpoint).

use crate::NetError;
use crate::config::{MOTION_DIM, POSE_DIM};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

/// A batch of raw states `s_t` (DESIGN.md §3), in SI units.
#[derive(Debug)]
pub struct Obs {
    /// `D_t`: the last `K` scans, oldest first, metres, `[B, K, L]`.
    pub scans_m: Tensor,
    /// `p_t`: target slot in the EV frame `(dx m, dy m, dyaw rad)`, `[B, 3]`.
    pub pose: Tensor,
    /// `m_t`: ego motion `(v m/s, dv/dt m/s^2)`, `[B, 2]`.
    pub motion: Tensor,
}

impl Obs {
    /// Batch size; checks that the three tensors agree with `k` and `l`.
    pub fn check(&self, k: usize, l: usize) -> Result<i64, NetError> {
        let s = self.scans_m.size();
        if s.len() != 3 || s[1] != k as i64 || s[2] != l as i64 {
            return Err(NetError::Input(format!("scans_m has shape {s:?}, expected [B, {k}, {l}]")));
        }
        let b = s[0];
        if self.pose.size() != [b, POSE_DIM as i64] {
            return Err(NetError::Input(format!("pose has shape {:?}, expected [{b}, 3]", self.pose.size())));
        }
        if self.motion.size() != [b, MOTION_DIM as i64] {
            return Err(NetError::Input(format!(
                "motion has shape {:?}, expected [{b}, {MOTION_DIM}]",
                self.motion.size()
            )));
        }
        Ok(b)
    }
}

/// Per-feature affine normalisation `(x - mean) / std` of the encoder inputs:
/// the current scan per beam, the scan differences by one scale, the pose and the
/// motion per component. Fitted on the training set ([`Normaliser::fit`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normaliser {
    /// Mean range per beam, metres (`L` values).
    pub scan_mean_m: Vec<f32>,
    /// Range standard deviation per beam, metres (`L` values, floored at 1 mm).
    pub scan_std_m: Vec<f32>,
    /// Standard deviation of consecutive-scan differences over all beams, metres.
    pub diff_std_m: f32,
    /// Mean of `(dx, dy, dyaw)`.
    pub pose_mean: [f32; 3],
    /// Standard deviation of `(dx, dy, dyaw)`.
    pub pose_std: [f32; 3],
    /// Mean of `(v, dv/dt, steer)`.
    pub motion_mean: [f32; MOTION_DIM],
    /// Standard deviation of `(v, dv/dt, steer)`.
    pub motion_std: [f32; MOTION_DIM],
}

/// Smallest standard deviation used (a constant feature is centred, not blown up).
const MIN_STD: f32 = 1e-3;

impl Normaliser {
    /// Fixed scales without data: scans divided by `range_max_m`, differences by 1 m,
    /// pose by (10 m, 10 m, pi rad), motion by (2.5 m/s, 2 m/s^2, 0.65 rad), nothing centred.
    pub fn fixed(l: usize, range_max_m: f32) -> Self {
        Self {
            scan_mean_m: vec![0.0; l],
            scan_std_m: vec![range_max_m.max(MIN_STD); l],
            diff_std_m: 1.0,
            pose_mean: [0.0; 3],
            pose_std: [10.0, 10.0, std::f32::consts::PI],
            motion_mean: [0.0; MOTION_DIM],
            motion_std: [2.5, 2.0, 0.65],
        }
    }

    /// Statistics of a data set: `frames` `[F, L]` (every scan once), `diffs` any
    /// sample of consecutive-scan differences, `pose` `[N, 3]`, `motion` `[N, 2]`.
    pub fn fit(frames: &Tensor, diffs: &Tensor, pose: &Tensor, motion: &Tensor) -> Result<Self, NetError> {
        let mean_std = |t: &Tensor| -> Result<(Vec<f32>, Vec<f32>), NetError> {
            let t = t.to_kind(Kind::Double);
            let m = t.mean_dim(0, false, Kind::Double).to_kind(Kind::Float);
            let s = t.std_dim(0, false, false).to_kind(Kind::Float).clamp_min(f64::from(MIN_STD));
            Ok((Vec::<f32>::try_from(&m)?, Vec::<f32>::try_from(&s)?))
        };
        if frames.size().first().copied().unwrap_or(0) < 2 || pose.size().first().copied().unwrap_or(0) < 2 {
            return Err(NetError::Input("normalisation needs at least 2 frames and 2 transitions".to_owned()));
        }
        let (scan_mean_m, scan_std_m) = mean_std(frames)?;
        let diff_std_m = f32::try_from(diffs.to_kind(Kind::Double).std(false).to_kind(Kind::Float))?.max(MIN_STD);
        let (pm, ps) = mean_std(pose)?;
        let (mm, ms) = mean_std(motion)?;
        let arr3 = |v: &[f32]| [v[0], v[1], v[2]];
        if pm.len() != POSE_DIM || mm.len() != MOTION_DIM {
            return Err(NetError::Input(format!(
                "pose/motion widths {} / {}, expected {POSE_DIM} / {MOTION_DIM}",
                pm.len(),
                mm.len()
            )));
        }
        Ok(Self {
            scan_mean_m,
            scan_std_m,
            diff_std_m,
            pose_mean: arr3(&pm),
            pose_std: arr3(&ps),
            motion_mean: arr3(&mm),
            motion_std: arr3(&ms),
        })
    }

    /// Number of beams the statistics are for.
    pub fn beams(&self) -> usize {
        self.scan_mean_m.len()
    }

    /// The statistics as tensors on `device`.
    pub fn tensors(&self, device: Device) -> NormTensors {
        let t = |v: &[f32]| Tensor::from_slice(v).to_device(device);
        NormTensors {
            scan_mean: t(&self.scan_mean_m),
            scan_inv_std: t(&self.scan_std_m).reciprocal(),
            diff_inv_std: 1.0 / f64::from(self.diff_std_m),
            pose_mean: t(&self.pose_mean),
            pose_inv_std: t(&self.pose_std).reciprocal(),
            motion_mean: t(&self.motion_mean),
            motion_inv_std: t(&self.motion_std).reciprocal(),
        }
    }
}

/// [`Normaliser`] statistics as tensors, ready to apply.
#[derive(Debug)]
pub struct NormTensors {
    scan_mean: Tensor,
    scan_inv_std: Tensor,
    diff_inv_std: f64,
    pose_mean: Tensor,
    pose_inv_std: Tensor,
    motion_mean: Tensor,
    motion_inv_std: Tensor,
}

/// Normalised encoder and head inputs.
#[derive(Debug)]
pub struct Features {
    /// `dD_t`: consecutive-scan differences, oldest first, `[B, K-1, L]`.
    pub diffs: Tensor,
    /// `d_t`: the latest scan, `[B, L]`.
    pub scan: Tensor,
    /// `p_t`, `[B, 3]`.
    pub pose: Tensor,
    /// `m_t`, `[B, 3]`.
    pub motion: Tensor,
    /// `p_t` as given (metres, radians), `[B, 3]`: the near-field features' input.
    pub pose_raw: Tensor,
}

impl Features {
    /// The heads' state input `z ++ m ++ q`: `q` holds, per scale `s` of
    /// `pose_scales_m` (metres), `tanh(dx / s), tanh(dy / s), tanh(dyaw * lever / s)`
    /// ([`crate::config::POSE_YAW_LEVER_M`]); nothing when `pose_scales_m` is empty.
    pub fn state(&self, z: &Tensor, pose_scales_m: &[f64]) -> Tensor {
        let mut parts = vec![z.shallow_clone(), self.motion.shallow_clone()];
        if !pose_scales_m.is_empty() {
            let lever = Tensor::from_slice(&[1.0f32, 1.0, crate::config::POSE_YAW_LEVER_M as f32])
                .to_device(self.pose_raw.device());
            let scaled = &self.pose_raw * lever;
            for s in pose_scales_m {
                parts.push((&scaled / *s).tanh());
            }
        }
        Tensor::cat(&parts, 1)
    }
}

impl NormTensors {
    /// Normalises a batch of states (no gradient flows into the statistics).
    pub fn apply(&self, obs: &Obs) -> Features {
        let k = obs.scans_m.size()[1];
        let diffs = (obs.scans_m.narrow(1, 1, k - 1) - obs.scans_m.narrow(1, 0, k - 1)) * self.diff_inv_std;
        let scan = (obs.scans_m.select(1, k - 1) - &self.scan_mean) * &self.scan_inv_std;
        let pose = (&obs.pose - &self.pose_mean) * &self.pose_inv_std;
        let motion = (&obs.motion - &self.motion_mean) * &self.motion_inv_std;
        Features { diffs, scan, pose, motion, pose_raw: obs.pose.shallow_clone() }
    }
}
