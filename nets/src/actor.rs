//! Policy heads on `z ++ m`: the deterministic tanh policy (CQL, TD3-BC, BC, and the
//! BC action head `f`) and the Gaussian tanh policy (SAC, SAC-N).

use crate::config::{ACTION_DIM, NetConfig};
use crate::layers::Mlp;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor, nn};

/// Which policy head a checkpoint holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyHead {
    /// `a = tanh(MLP(z ++ m))`.
    Deterministic,
    /// `a = tanh(u)`, `u ~ N(mu, sigma)` with `(mu, log sigma) = MLP(z ++ m)`; acts with `tanh(mu)`.
    Gaussian,
}

/// Bounds of `log sigma` (the values of the SAC-N / EDAC reference code).
pub const LOG_STD_MIN: f64 = -5.0;
/// Upper bound of `log sigma`.
pub const LOG_STD_MAX: f64 = 2.0;

/// A policy head. Variables under its path: `0`, `1`, ... (the MLP's layers).
#[derive(Debug)]
pub struct Actor {
    mlp: Mlp,
    head: PolicyHead,
}

/// A sampled action and its log-density (Gaussian head).
#[derive(Debug)]
pub struct Sample {
    /// `tanh(u)`, `[B, 3]`.
    pub action: Tensor,
    /// `log pi(a | s)` with the tanh change of variables, `[B]`.
    pub log_prob: Tensor,
}

impl Actor {
    /// The MLP `z ++ m -> actor_hidden -> 3` (or `-> 6` for the Gaussian head) under `p`.
    pub fn new(p: &nn::Path, cfg: &NetConfig, head: PolicyHead) -> Self {
        let out = match head {
            PolicyHead::Deterministic => ACTION_DIM,
            PolicyHead::Gaussian => 2 * ACTION_DIM,
        };
        Self { mlp: Mlp::new(p, cfg.state_dim(), &cfg.actor_hidden, out, false), head }
    }

    /// The head kind.
    pub fn head(&self) -> PolicyHead {
        self.head
    }

    /// The action it acts with: `tanh(MLP(x))` (deterministic) or `tanh(mu)` (Gaussian),
    /// `[B, 3]` in `[-1, 1]`. `x` is `z ++ m`, `[B, d_model + 2]`.
    pub fn act(&self, x: &Tensor) -> Tensor {
        let out = self.mlp.forward(x);
        match self.head {
            PolicyHead::Deterministic => out.tanh(),
            PolicyHead::Gaussian => out.narrow(1, 0, ACTION_DIM as i64).tanh(),
        }
    }

    /// `(mu, log sigma)` of the Gaussian head, `log sigma` clamped to
    /// `[LOG_STD_MIN, LOG_STD_MAX]`; for a deterministic head the pre-tanh output and a
    /// zero `log sigma`.
    pub fn gaussian(&self, x: &Tensor) -> (Tensor, Tensor) {
        let out = self.mlp.forward(x);
        match self.head {
            PolicyHead::Deterministic => {
                let z = out.zeros_like();
                (out, z)
            }
            PolicyHead::Gaussian => {
                let mu = out.narrow(1, 0, ACTION_DIM as i64);
                let log_std = out.narrow(1, ACTION_DIM as i64, ACTION_DIM as i64).clamp(LOG_STD_MIN, LOG_STD_MAX);
                (mu, log_std)
            }
        }
    }

    /// A reparameterised sample `tanh(mu + sigma eps)` with its log-density
    /// (`eps` from the torch generator, so `tch::manual_seed` makes it repeatable).
    pub fn sample(&self, x: &Tensor) -> Sample {
        let (mu, log_std) = self.gaussian(x);
        let eps = mu.randn_like();
        let u = &mu + log_std.exp() * &eps;
        // log N(u; mu, sigma) = -eps^2/2 - log sigma - log(2 pi)/2, per dimension;
        // log |d tanh(u)/du| = log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)) (stable form).
        let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let gauss = (eps.square() * -0.5 - &log_std) - half_log_2pi;
        let jac = (-&u - (&u * -2.0).softplus() + std::f64::consts::LN_2) * 2.0;
        let log_prob = (gauss - jac).sum_dim_intlist(-1, false, Kind::Float);
        Sample { action: u.tanh(), log_prob }
    }
}
