//! The state encoder `phi` (paper §IV-B, DESIGN.md §7).

use crate::NetError;
use crate::config::{NetConfig, POSE_DIM};
use crate::layers::{CrossAttention, Mlp};
use crate::normalise::Features;
use tch::nn::RNN;
use tch::{Tensor, nn};

/// `z = phi(s)`:
///
/// - `F_temp`: each of the `K - 1` scan differences through one shared MLP
///   (`L -> scan_hidden -> d_model`), then an LSTM over the `K - 1` steps (last hidden state);
/// - `F_spat`: the latest scan through an MLP (`L -> scan_hidden -> d_model`);
/// - `F_goal`: the target pose through a linear layer (`3 -> d_model`);
/// - `z = LayerNorm(F_goal + MHCA(F_goal, [F_temp, F_spat]))` (or the bare MHCA output
///   when `attn_residual` is off).
///
/// Variable names under its path: `temp.{0,1}`, `lstm`, `spat.{0,1}`, `goal`,
/// `attn.{q,k,v,o}`, `norm`.
#[derive(Debug)]
pub struct Encoder {
    temp: Mlp,
    lstm: nn::LSTM,
    spat: Mlp,
    goal: nn::Linear,
    attn: CrossAttention,
    norm: Option<nn::LayerNorm>,
    k: i64,
    l: i64,
    d_model: i64,
}

impl Encoder {
    /// Creates the encoder's variables under `p`.
    pub fn new(p: &nn::Path, cfg: &NetConfig) -> Result<Self, NetError> {
        cfg.validate()?;
        let e = cfg.d_model;
        let temp = Mlp::new(&(p / "temp"), cfg.l, &[cfg.scan_hidden], e, false);
        let lstm_cfg = nn::RNNConfig { batch_first: true, ..Default::default() };
        let lstm = nn::lstm(p / "lstm", e as i64, e as i64, lstm_cfg);
        let spat = Mlp::new(&(p / "spat"), cfg.l, &[cfg.scan_hidden], e, false);
        let goal = nn::linear(p / "goal", POSE_DIM as i64, e as i64, nn::LinearConfig::default());
        let attn = CrossAttention::new(&(p / "attn"), e, cfg.heads);
        let norm =
            cfg.attn_residual.then(|| nn::layer_norm(p / "norm", vec![e as i64], nn::LayerNormConfig::default()));
        Ok(Self { temp, lstm, spat, goal, attn, norm, k: cfg.k as i64, l: cfg.l as i64, d_model: e as i64 })
    }

    /// `[B, d_model]` latent state from normalised features.
    pub fn forward(&self, f: &Features) -> Tensor {
        let b = f.scan.size()[0];
        let steps = self.k - 1;
        let temp_in = self.temp.forward(&f.diffs.reshape([b * steps, self.l])).view([b, steps, self.d_model]);
        let (_, state) = self.lstm.seq(&temp_in);
        let f_temp = state.h().squeeze_dim(0);
        let f_spat = self.spat.forward(&f.scan);
        let f_goal = f.pose.linear(&self.goal.ws, self.goal.bs.as_ref());
        let memory = Tensor::stack(&[f_temp, f_spat], 1);
        let att = self.attn.forward(&f_goal, &memory);
        match &self.norm {
            Some(ln) => (f_goal + att).layer_norm([self.d_model], ln.ws.as_ref(), ln.bs.as_ref(), 1e-5, true),
            None => att,
        }
    }
}
