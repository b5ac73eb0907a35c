//! A small synthetic data set in the real layout (see [`crate::data`]), for tests,
//! smoke runs and benchmarks before recordings exist.
//!
//! Each episode: a point car approaches its target (pose `(dx, dy, dyaw)` shrinking
//! under the executed action), inside a circular wall; each scan is the distance to the
//! wall along `L` beams from the car plus noise. The expert's action is a fixed
//! function of the pose (so BC can learn it); the executed action is the expert's
//! with probability 0.8, else a uniform grid action (paper eq. 3). Rewards follow the
//! shape of DESIGN.md §7 (progress, unsafe-action penalty, goal bonus on success);
//! `constant_reward` replaces them (with no terminals, and each episode's last state
//! looping onto itself) for the value probe.

use crate::data::{DATASET_FORMAT, DatasetArrays, DatasetMeta, RewardStats};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seg_world::{Action, ActionGrid, RewardConfig};
use std::collections::BTreeMap;

/// Shape of the synthetic data set.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Episodes.
    pub episodes: usize,
    /// Transitions per episode.
    pub steps_per_episode: usize,
    /// Scans per state.
    pub k: usize,
    /// Beams per scan.
    pub l: usize,
    /// Seed.
    pub seed: u64,
    /// Every reward equals this, and no transition is terminal (value probe).
    pub constant_reward: Option<f32>,
    /// Probability of a uniform random action instead of the expert's.
    pub epsilon: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self { episodes: 8, steps_per_episode: 40, k: 4, l: 360, seed: 0, constant_reward: None, epsilon: 0.2 }
    }
}

const RANGE_MAX_M: f32 = 50.0;
const WALL_RADIUS_M: f64 = 20.0;

/// The expert of the synthetic world: a deterministic function of the pose.
fn expert(pose: [f64; 3]) -> Action {
    let [dx, dy, dyaw] = pose;
    Action::new(
        (0.3 * dx).clamp(-1.0, 1.0),
        (0.5 * dy + 0.3 * dyaw).clamp(-1.0, 1.0),
        if dx >= 0.0 { 1.0 } else { -1.0 },
    )
}

/// Builds the arrays and the summary.
pub fn generate(cfg: &SynthConfig) -> (DatasetMeta, DatasetArrays) {
    let grid = ActionGrid::default();
    let reward_cfg = RewardConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (k, l, t_len) = (cfg.k, cfg.l, cfg.steps_per_episode);
    let mut a = DatasetArrays::default();
    let mut per_type: BTreeMap<String, usize> = BTreeMap::new();
    let mut eps_per_type: BTreeMap<String, usize> = BTreeMap::new();
    let mut outcomes: BTreeMap<String, usize> = BTreeMap::new();
    let names = ["i", "ii", "iii"];
    for ep in 0..cfg.episodes {
        let task = ep % 3;
        let first_frame = (a.frames.len() / l) as i64;
        let mut pose: [f64; 3] =
            [rng.random_range(3.0..10.0), rng.random_range(-2.0..2.0), rng.random_range(-0.5..0.5)];
        let mut pos: [f64; 2] = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
        let mut v = 0.0f64;
        let d_total = (pose[0] * pose[0] + pose[1] * pose[1]).sqrt().max(1.0);
        let success = cfg.constant_reward.is_none() && ep % 2 == 0;
        let mut poses = Vec::with_capacity(t_len + 1);
        let mut motions = Vec::with_capacity(t_len + 1);
        let mut acts = Vec::with_capacity(t_len);
        for t in 0..=t_len {
            // The scan from the current position.
            for i in 0..l {
                let th = std::f64::consts::TAU * i as f64 / l as f64;
                let (c, s) = (th.cos(), th.sin());
                let pd = pos[0] * c + pos[1] * s;
                let r2 = pos[0] * pos[0] + pos[1] * pos[1];
                let d = -pd + (pd * pd - r2 + WALL_RADIUS_M * WALL_RADIUS_M).max(0.0).sqrt();
                let noisy = d + rng.random_range(-0.02..0.02);
                a.frames.push((noisy as f32).clamp(0.0, RANGE_MAX_M));
            }
            poses.push(pose);
            if t == t_len {
                motions.push([v, 0.0, 0.0]);
                break;
            }
            let proposal = expert(pose).clamped();
            let star = grid.project(proposal).1;
            let exec = if rng.random_bool(cfg.epsilon) {
                grid.action(rng.random_range(0..grid.len() as u16)).unwrap_or_default()
            } else {
                star
            };
            let e = exec.to_array();
            let v_new = (v + 0.5 * e[0]).clamp(-1.5, 2.5) * e[2].signum();
            motions.push([v, (v_new - v) / 0.1, 0.0]);
            acts.push((exec, star, proposal));
            pose[0] -= 0.1 * v_new.abs() + 0.05 * e[0];
            pose[1] -= 0.05 * e[1];
            pose[2] *= 0.95;
            pos[0] = (pos[0] + 0.1 * v_new).clamp(-8.0, 8.0);
            pos[1] = (pos[1] + 0.05 * e[1]).clamp(-8.0, 8.0);
            v = v_new;
        }
        for (t, (exec, star, proposal)) in acts.iter().enumerate() {
            let stack = |end: usize| (0..k).map(move |j| first_frame + (end + j + 1).saturating_sub(k) as i64);
            let last = t + 1 == acts.len();
            // The value probe loops the last state onto itself, so that every s' is also
            // an s of the data (no state whose value is pure extrapolation).
            let next = if last && cfg.constant_reward.is_some() { t } else { t + 1 };
            a.obs_idx.extend(stack(t));
            a.next_obs_idx.extend(stack(next));
            a.pose.extend(poses[t].map(|x| x as f32));
            a.next_pose.extend(poses[next].map(|x| x as f32));
            a.motion.extend(motions[t].map(|x| x as f32));
            a.next_motion.extend(motions[next].map(|x| x as f32));
            a.action.extend(exec.to_array().map(|x| x as f32));
            a.expert_action.extend(star.to_array().map(|x| x as f32));
            a.expert_proposal.extend(proposal.to_array().map(|x| x as f32));
            a.action_index.push(i64::from(grid.project(*exec).0));
            let (r, done) = if let Some(r) = cfg.constant_reward {
                (r, 0.0)
            } else {
                let p = poses[t + 1];
                let d = (p[0] * p[0] + p[1] * p[1]).sqrt() + reward_cfg.yaw_weight_m_per_rad * p[2].abs();
                let mut r = (-reward_cfg.lambda * d / d_total).exp();
                let (u, w) = (exec.to_array(), star.to_array());
                let dev = (0..3).map(|j| (u[j] - w[j]).powi(2)).sum::<f64>().sqrt();
                if dev >= reward_cfg.eps_action {
                    r -= reward_cfg.c_unsafe;
                }
                if last && success {
                    r += reward_cfg.c_goal;
                }
                (r as f32, if last && success { 1.0 } else { 0.0 })
            };
            a.reward.push(r);
            a.done.push(done);
            a.episode.push(ep as i64);
            a.task_type.push(task as u8);
        }
        *per_type.entry(names[task].to_owned()).or_default() += acts.len();
        *eps_per_type.entry(names[task].to_owned()).or_default() += 1;
        *outcomes.entry(if success { "success" } else { "timeout" }.to_owned()).or_default() += 1;
    }
    let n = a.reward.len();
    let mean = a.reward.iter().map(|&r| f64::from(r)).sum::<f64>() / n.max(1) as f64;
    let var = a.reward.iter().map(|&r| (f64::from(r) - mean).powi(2)).sum::<f64>() / n.max(1) as f64;
    let meta = DatasetMeta {
        format: DATASET_FORMAT.to_owned(),
        k,
        motion_compensate: false,
        l,
        range_max_m: RANGE_MAX_M,
        dt_s: 0.1,
        action_grid: grid,
        reward: reward_cfg,
        episodes: cfg.episodes,
        transitions: n,
        frames: a.frames.len() / l,
        episodes_per_task_type: eps_per_type,
        transitions_per_task_type: per_type,
        outcomes,
        reward_stats: RewardStats {
            mean,
            std: var.sqrt(),
            min: a.reward.iter().copied().fold(f32::INFINITY, f32::min).into(),
            max: a.reward.iter().copied().fold(f32::NEG_INFINITY, f32::max).into(),
            term_means: BTreeMap::new(),
        },
        sources: Vec::new(),
        hash: format!("synthetic:{cfg:?}"),
    };
    (meta, a)
}
