//! Critic ensembles as one vectorised module: `N` MLPs `Q_j(z ++ m ++ a)` whose layer
//! weights are stacked into `[N, in, out]` tensors and applied with batched matrix
//! products. `N = 2` gives the twin critics (CQL, TD3-BC, SAC), `N = 20` SAC-N.

use crate::config::{ACTION_DIM, NetConfig};
use tch::{Kind, Tensor, nn};

/// `N` critics evaluated together. Variables under its path: `w0`, `b0`, `w1`, `b1`,
/// ... with `w_i` `[N, in_i, out_i]` and `b_i` `[N, 1, out_i]`. The first layer's rows
/// are ordered `z ++ m ++ a`, like the concatenated input of a plain MLP.
///
/// The first layer is applied split: `[z, m, a] W0 = [z, m] W0_s + a W0_a`, with the
/// state part computed once per state and broadcast over the candidate actions. That is
/// the same function as the concatenated MLP, at a fraction of the cost when many
/// actions are scored per state (the CQL log-sum-exp).
#[derive(Debug)]
pub struct CriticEnsemble {
    ws: Vec<Tensor>,
    bs: Vec<Tensor>,
    n: i64,
    state_dim: i64,
}

/// One member's layers, `(weight [in, out], bias [out])` each, for reference computations.
pub type MemberLayers = Vec<(Tensor, Tensor)>;

impl CriticEnsemble {
    /// `n` critics `z ++ m ++ a -> critic_hidden -> 1` under `p`, each initialised like
    /// a `torch.nn.Linear` (uniform in `+-1/sqrt(fan_in)` for weights and biases).
    pub fn new(p: &nn::Path, cfg: &NetConfig, n: usize) -> Self {
        let state_dim = cfg.state_dim();
        let mut dims = vec![state_dim + ACTION_DIM];
        dims.extend_from_slice(&cfg.critic_hidden);
        dims.push(1);
        let n = n as i64;
        let (mut ws, mut bs) = (Vec::new(), Vec::new());
        for (i, d) in dims.windows(2).enumerate() {
            let (fan_in, fan_out) = (d[0] as i64, d[1] as i64);
            let bound = 1.0 / (fan_in as f64).sqrt();
            let init = nn::Init::Uniform { lo: -bound, up: bound };
            ws.push(p.var(&format!("w{i}"), &[n, fan_in, fan_out], init));
            bs.push(p.var(&format!("b{i}"), &[n, 1, fan_out], init));
        }
        Self { ws, bs, n, state_dim: state_dim as i64 }
    }

    /// Number of members.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    /// Always false (an ensemble has at least one member).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// `Q_j(s, a_c)` for every member `j` and candidate `c`: `state` `[B, d_model + 2]`
    /// (`z ++ m`), `actions` `[B, C, 3]` -> `[N, B, C]`.
    pub fn forward(&self, state: &Tensor, actions: &Tensor) -> Tensor {
        self.forward_impl(state, actions, false)
    }

    /// Like [`Self::forward`] with the weights detached: gradients reach `state` and
    /// `actions` but not the critic's parameters (for the actor loss).
    pub fn forward_frozen(&self, state: &Tensor, actions: &Tensor) -> Tensor {
        self.forward_impl(state, actions, true)
    }

    fn forward_impl(&self, state: &Tensor, actions: &Tensor, frozen: bool) -> Tensor {
        let get = |t: &Tensor| if frozen { t.detach() } else { t.shallow_clone() };
        let (b, c) = (actions.size()[0], actions.size()[1]);
        let w0 = get(&self.ws[0]);
        let b0 = get(&self.bs[0]);
        let w_s = w0.narrow(1, 0, self.state_dim);
        let w_a = w0.narrow(1, self.state_dim, ACTION_DIM as i64);
        let h_s = state.matmul(&w_s) + b0; // [N, B, H]
        let h_a = actions.reshape([b * c, ACTION_DIM as i64]).matmul(&w_a); // [N, B*C, H]
        let hidden = h_s.size()[2];
        let mut h = (h_s.unsqueeze(2) + h_a.view([self.n, b, c, hidden])).relu().view([self.n, b * c, hidden]);
        let last = self.ws.len() - 1;
        for i in 1..=last {
            h = get(&self.bs[i]).baddbmm(&h, &get(&self.ws[i]), 1.0, 1.0);
            if i < last {
                h = h.relu();
            }
        }
        h.view([self.n, b, c])
    }

    /// Member `j`'s layers as `(weight [in, out], bias [out])`, sharing storage.
    pub fn member(&self, j: usize) -> MemberLayers {
        let j = j as i64;
        self.ws.iter().zip(&self.bs).map(|(w, b)| (w.get(j), b.get(j).squeeze_dim(0))).collect()
    }

    /// The minimum over members, `[N, B, C]` -> `[B, C]`.
    pub fn min_over_members(q: &Tensor) -> Tensor {
        q.amin(0, false)
    }

    /// Reference evaluation of one member as a plain MLP on the concatenated input
    /// `[state, action]` (`[R, d_model + 2 + 3]` -> `[R]`): what the ensemble must equal.
    pub fn member_forward(layers: &MemberLayers, input: &Tensor) -> Tensor {
        let mut h = input.shallow_clone();
        for (i, (w, b)) in layers.iter().enumerate() {
            h = h.matmul(w) + b;
            if i + 1 < layers.len() {
                h = h.relu();
            }
        }
        h.squeeze_dim(-1).to_kind(Kind::Float)
    }
}
