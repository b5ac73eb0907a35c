//! Architecture sizes (stored in every checkpoint).

use crate::NetError;
use seg_world::ActionGrid;
use serde::{Deserialize, Serialize};

/// Sizes of the encoder and heads. Defaults are CPU-friendly (see the crate README for
/// the measured cost); the paper gives no sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// `K`: scans per state (DESIGN.md §3, default 4); the encoder sees `K - 1` differences.
    pub k: usize,
    /// `L`: beams per scan (default 360).
    pub l: usize,
    /// Hidden width of the per-step difference MLP and of the current-scan MLP.
    pub scan_hidden: usize,
    /// Width of `F_temp`, `F_spat`, `F_goal`, the LSTM state and `z`.
    pub d_model: usize,
    /// Attention heads of the cross-attention (`d_model` must be a multiple).
    pub heads: usize,
    /// `z = LayerNorm(F_goal + MHCA(..))` when true, `z = MHCA(..)` when false. The
    /// residual keeps the goal in `z`: with a memory of two tokens, the attention output
    /// alone is a convex mix of two value vectors and carries the goal only through
    /// `heads x 2` attention weights.
    pub attn_residual: bool,
    /// Hidden widths of the policy MLP (input `z ++ m`).
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of each critic MLP (input `z ++ m ++ a`).
    pub critic_hidden: Vec<usize>,
    /// The discrete action grid the policy's actions are projected onto.
    pub grid: ActionGrid,
    /// Near-field pose features appended to the heads' state (`z ++ m ++ q`), one triple
    /// `(tanh(dx / s), tanh(dy / s), tanh(dyaw * POSE_YAW_LEVER_M / s))` per scale `s`
    /// (metres) of the raw target pose. Empty (the default, the paper's state): the
    /// pose reaches the heads only through `z`, z-scored over the data set, where 10 cm
    /// near the slot is about 0.006 of an input unit; a 1 m scale makes it 0.1.
    pub pose_scales_m: Vec<f64>,
    /// The state's older scans are redrawn as seen from the current lidar pose
    /// (`seg_lidar::warp`; the data set's `motion_compensate`): a policy trained on
    /// such states must be driven with them. False (the default): raw scans.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub motion_compensate: bool,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            k: 4,
            l: 360,
            scan_hidden: 128,
            d_model: 64,
            heads: 4,
            attn_residual: true,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![128, 128],
            grid: ActionGrid::default(),
            pose_scales_m: Vec::new(),
            motion_compensate: false,
        }
    }
}

/// Width of the ego motion `m = (v, dv/dt, steering angle)` (the paper's two, and the
/// steering angle: see `seg_lidar::observation`).
pub const MOTION_DIM: usize = 3;
/// Width of the target pose `p = (dx, dy, dyaw)`.
pub const POSE_DIM: usize = 3;
/// The lever (metres) that turns the heading error into a length for the near-field
/// pose features ([`NetConfig::pose_scales_m`]): 1 degree is 4.4 cm at 2.5 m.
pub const POSE_YAW_LEVER_M: f64 = 2.5;
/// Width of an action `(a1, a2, a3)`.
pub const ACTION_DIM: usize = 3;

impl NetConfig {
    /// A tiny architecture for tests (runs in milliseconds per step).
    pub fn tiny(k: usize, l: usize) -> Self {
        Self {
            k,
            l,
            scan_hidden: 16,
            d_model: 16,
            heads: 2,
            attn_residual: true,
            actor_hidden: vec![32, 32],
            critic_hidden: vec![32, 32],
            grid: ActionGrid::default(),
            pose_scales_m: Vec::new(),
            motion_compensate: false,
        }
    }

    /// Checks that the sizes can build a network.
    pub fn validate(&self) -> Result<(), NetError> {
        let bad = |m: String| Err(NetError::Config(m));
        if self.k < 2 {
            return bad(format!("k = {} but the encoder needs >= 2 scans (it sees K - 1 differences)", self.k));
        }
        if self.l == 0 || self.scan_hidden == 0 || self.d_model == 0 || self.heads == 0 {
            return bad(format!(
                "l, scan_hidden, d_model and heads must be > 0 (got {}, {}, {}, {})",
                self.l, self.scan_hidden, self.d_model, self.heads
            ));
        }
        if !self.d_model.is_multiple_of(self.heads) {
            return bad(format!("d_model = {} is not a multiple of heads = {}", self.d_model, self.heads));
        }
        if self.actor_hidden.contains(&0) || self.critic_hidden.contains(&0) {
            return bad("hidden widths must be > 0".to_owned());
        }
        if let Some(s) = self.pose_scales_m.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return bad(format!("pose_scales_m must be finite and > 0 (got {s})"));
        }
        ActionGrid::new(self.grid.n).map_err(|e| NetError::Config(e.to_string()))?;
        Ok(())
    }

    /// Width of the heads' state input `z ++ m ++ q` (`q`: [`Self::pose_scales_m`]).
    pub fn state_dim(&self) -> usize {
        self.d_model + MOTION_DIM + POSE_DIM * self.pose_scales_m.len()
    }

    /// A lower bound on the weights of the encoder and a policy head of this
    /// architecture (the weight matrices only: no biases, no norm, the smallest head),
    /// in `u128` so that no configuration overflows. A checkpoint whose encoder and
    /// actor tensors hold fewer values than this does not describe its own tensors,
    /// and building its networks first could allocate without bound.
    pub fn min_policy_weights(&self) -> u128 {
        // A product of two usizes fits a u128; sums and small multiples of them may not
        // (fuzz regression: d_model and scan_hidden near 2^64), so they saturate.
        let w = |a: usize, b: usize| a as u128 * b as u128;
        let (l, sh, d) = (self.l, self.scan_hidden, self.d_model);
        // temp and spat: L -> scan_hidden -> d_model; the LSTM's input and hidden
        // matrices (4 d x d each); the goal projection; the attention's q, k, v, o.
        let encoder = [(2, w(l, sh)), (2, w(sh, d)), (8, w(d, d)), (1, w(POSE_DIM, d)), (4, w(d, d))]
            .into_iter()
            .map(|(k, x): (u128, u128)| x.saturating_mul(k))
            .fold(0, u128::saturating_add);
        let pose = (POSE_DIM as u128).saturating_mul(self.pose_scales_m.len() as u128);
        let state = (d as u128).saturating_add(MOTION_DIM as u128).saturating_add(pose);
        let mut widths = vec![state];
        widths.extend(self.actor_hidden.iter().map(|&h| h as u128));
        widths.push(crate::ACTION_DIM as u128);
        let actor: u128 = widths.windows(2).map(|p| p[0].saturating_mul(p[1])).fold(0, u128::saturating_add);
        encoder.saturating_add(actor)
    }
}
