//! Policy heads on `z ++ m`: the deterministic tanh policy (CQL, TD3-BC, BC, and the
//! BC action head `f`), the Gaussian tanh policy (SAC, SAC-N), and the categorical
//! head over the grid's atoms (an alternative to the tanh head, `bc.head`).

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
    /// One softmax per action dimension over that dimension's grid atoms (`N1 + N2 + N3`
    /// logits); acts with the mode-local mean ([`categorical_mean`]): the probability-
    /// weighted mean of the most probable atom and its two neighbours. Trained on
    /// two-hot labels ([`two_hot`]), it keeps the sub-atom resolution of a regression
    /// where the labels are unimodal, and where they are not (brake at a cusp, or go on)
    /// it takes the more probable mode instead of the average of both.
    Categorical,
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
    /// Atoms per dimension (the grid's `n`).
    atoms: [i64; ACTION_DIM],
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
        let atoms = cfg.grid.n.map(i64::from);
        let out = match head {
            PolicyHead::Deterministic => ACTION_DIM,
            PolicyHead::Gaussian => 2 * ACTION_DIM,
            PolicyHead::Categorical => atoms.iter().sum::<i64>() as usize,
        };
        Self { mlp: Mlp::new(p, cfg.state_dim(), &cfg.actor_hidden, out, false), head, atoms }
    }

    /// The categorical head's logits of each dimension, `[B, N_d]` each (`None` for
    /// the other heads).
    pub fn logits(&self, x: &Tensor) -> Option<Vec<Tensor>> {
        (self.head == PolicyHead::Categorical).then(|| self.mlp.forward(x).split_with_sizes(self.atoms, 1))
    }

    /// The categorical head's loss against labels `target` (`[B, 3]` in `[-1, 1]`):
    /// the cross-entropy to their two-hot distributions, summed over the dimensions,
    /// mean over the batch. `None` for the other heads.
    pub fn two_hot_loss(&self, x: &Tensor, target: &Tensor) -> Option<Tensor> {
        let logits = self.logits(x)?;
        let per_dim = logits.iter().enumerate().map(|(d, l)| {
            let q = two_hot(&target.select(1, d as i64), self.atoms[d]);
            -(q * l.log_softmax(-1, Kind::Float)).sum_dim_intlist(-1, false, Kind::Float)
        });
        let total = per_dim.reduce(|a, b| a + b)?;
        Some(total.mean(Kind::Float))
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
            PolicyHead::Categorical => {
                let dims: Vec<Tensor> = out.split_with_sizes(self.atoms, 1).iter().map(categorical_mean).collect();
                Tensor::stack(&dims, 1)
            }
        }
    }

    /// `(mu, log sigma)` of the Gaussian head, `log sigma` clamped to
    /// `[LOG_STD_MIN, LOG_STD_MAX]`; for a deterministic head the pre-tanh output and a
    /// zero `log sigma`; for a categorical head its action and a zero `log sigma`.
    pub fn gaussian(&self, x: &Tensor) -> (Tensor, Tensor) {
        let out = self.mlp.forward(x);
        match self.head {
            PolicyHead::Deterministic => {
                let z = out.zeros_like();
                (out, z)
            }
            PolicyHead::Categorical => {
                let a = self.act(x);
                let z = a.zeros_like();
                (a, z)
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

/// The `n` atoms of one grid dimension, `-1 + 2 j / (n - 1)` for `j = 0..n`, `[n]`.
pub fn atom_values(n: i64, device: tch::Device) -> Tensor {
    Tensor::linspace(-1.0, 1.0, n, (Kind::Float, device))
}

/// Two-hot distributions of values `v` (`[B]`, clamped to `[-1, 1]`) over `n` evenly
/// spaced atoms: the mass split between the two atoms around `v` so that the mean is
/// `v` exactly, `[B, n]`.
pub fn two_hot(v: &Tensor, n: i64) -> Tensor {
    let steps = (n - 1) as f64;
    let x = ((v.detach().clamp(-1.0, 1.0) + 1.0) * (0.5 * steps)).clamp(0.0, steps);
    let lo = x.floor().clamp(0.0, steps - 1.0);
    let w_hi = (&x - &lo).unsqueeze(-1);
    let lo = lo.to_kind(Kind::Int64);
    let hot = |i: &Tensor| i.one_hot(n).to_kind(Kind::Float);
    hot(&lo) * (1.0 - &w_hi) + hot(&(&lo + 1)) * w_hi
}

/// The mode-local mean of one dimension's logits `[B, n]` -> `[B]`: the softmax's
/// weighted mean of the most probable atom and its neighbours (the mask is held
/// constant, so the gradient reaches the logits through the weights). On a two-hot
/// distribution it is the two-hot's value; on two separated modes, the larger one.
pub fn categorical_mean(logits: &Tensor) -> Tensor {
    let n = logits.size()[1];
    let p = logits.softmax(-1, Kind::Float);
    let mode = p.argmax(-1, true); // [B, 1]
    let j = Tensor::arange(n, (Kind::Int64, logits.device())).unsqueeze(0);
    let near = (j - mode).abs().le(1).to_kind(Kind::Float).detach();
    let w = p * near;
    let values = atom_values(n, logits.device()).unsqueeze(0);
    (&w * values).sum_dim_intlist(-1, false, Kind::Float) / w.sum_dim_intlist(-1, false, Kind::Float)
}
