//! Building blocks: a `ReLU` MLP and multi-head cross-attention, on plain tch ops.

use tch::{Tensor, nn};

/// `Linear -> ReLU -> ... -> Linear` (no activation after the last layer unless asked).
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
    relu_out: bool,
}

impl Mlp {
    /// Layers `in -> hidden[0] -> ... -> out`, named `0`, `1`, ... under `p`.
    pub fn new(p: &nn::Path, in_dim: usize, hidden: &[usize], out_dim: usize, relu_out: bool) -> Self {
        let mut dims = Vec::with_capacity(hidden.len() + 2);
        dims.push(in_dim);
        dims.extend_from_slice(hidden);
        dims.push(out_dim);
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| nn::linear(p / i, w[0] as i64, w[1] as i64, nn::LinearConfig::default()))
            .collect();
        Self { layers, relu_out }
    }

    /// Applies the MLP to the last dimension of `x`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let n = self.layers.len();
        let mut h = x.shallow_clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = h.linear(&l.ws, l.bs.as_ref());
            if i + 1 < n || self.relu_out {
                h = h.relu();
            }
        }
        h
    }
}

/// Multi-head cross-attention of one query token over `M` memory tokens:
/// `q = W_q x_q`, `k_i = W_k x_i`, `v_i = W_v x_i`, per head
/// `w = softmax_i(q . k_i / sqrt(d_head))`, `o = sum_i w_i v_i`, heads concatenated,
/// then `W_o`. Written with elementwise products and sums, which for a single query and
/// a handful of keys is cheaper than batched matrix products.
#[derive(Debug)]
pub struct CrossAttention {
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    o: nn::Linear,
    heads: i64,
    d_model: i64,
}

impl CrossAttention {
    /// Projections `q`, `k`, `v`, `o` of width `d_model` under `p`.
    pub fn new(p: &nn::Path, d_model: usize, heads: usize) -> Self {
        let d = d_model as i64;
        let lin = |name: &str| nn::linear(p / name, d, d, nn::LinearConfig::default());
        Self { q: lin("q"), k: lin("k"), v: lin("v"), o: lin("o"), heads: heads as i64, d_model: d }
    }

    /// `query` `[B, E]`, `memory` `[B, M, E]` -> `[B, E]`.
    pub fn forward(&self, query: &Tensor, memory: &Tensor) -> Tensor {
        let (b, m) = (memory.size()[0], memory.size()[1]);
        let (h, e) = (self.heads, self.d_model);
        let dh = e / h;
        let q = query.linear(&self.q.ws, self.q.bs.as_ref()).view([b, 1, h, dh]);
        let k = memory.linear(&self.k.ws, self.k.bs.as_ref()).view([b, m, h, dh]);
        let v = memory.linear(&self.v.ws, self.v.bs.as_ref()).view([b, m, h, dh]);
        let scores = (q * k).sum_dim_intlist(-1, false, tch::Kind::Float) / (dh as f64).sqrt(); // [B, M, H]
        let w = scores.softmax(1, tch::Kind::Float).unsqueeze(-1); // [B, M, H, 1]
        let o = (w * v).sum_dim_intlist(1, false, tch::Kind::Float).view([b, e]);
        o.linear(&self.o.ws, self.o.bs.as_ref())
    }
}
