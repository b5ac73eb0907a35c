//! The learners: stage 1 (BC pretraining of the encoder and the action head `f`) and
//! stage 2 (CQL, SAC, SAC-N, BC, TD3-BC), all on the same encoder and data.
//!
//! Parameter groups and who updates them, in stage 2:
//!
//! | group | optimiser | gradient from |
//! |---|---|---|
//! | encoder | Adam, `rl.encoder_lr` | the critic loss (RL methods); the BC loss (BC); none at `rl.encoder_lr = 0` ([`StateCache`]) |
//! | actor | Adam, `rl.actor_lr` | the actor loss only (it sees `z` detached, the critics frozen) |
//! | critic | Adam, `rl.critic_lr` | the critic loss only |
//! | `log_alpha` | Adam, `rl.alpha_lr` | the temperature loss (SAC, SAC-N) |
//! | targets | none | Polyak averaging, `rl.polyak` per update |
//!
//! The three losses touch disjoint parameters by construction (the actor loss goes
//! through [`CriticEnsemble::forward_frozen`] on a detached `z`; the critic loss uses
//! the policy only for detached candidates and targets), so one backward pass over
//! their sum gives each group exactly its own loss's gradient. The tests check this.

use crate::TrainError;
use crate::config::{ActionHead, ActorInit, BcTarget, TrainConfig};
use crate::data::{Batch, Dataset, Inputs, States};
use seg_nets::checkpoint::{self, CHECKPOINT_FORMAT, CheckpointMeta, DatasetRef};
use seg_nets::{
    Actor, Checkpoint, CriticEnsemble, Encoder, GridProjector, NetConfig, NormTensors, Normaliser, Part, PolicyHead,
};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::{Device, Kind, Tensor, nn, nn::OptimizerConfig};

/// The training algorithms of `seg-train fit --algo`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// BC-pretrained encoder + CQL with Wolpertinger targets (the paper's method).
    Cql,
    /// Soft actor-critic on the fixed data (twin critics).
    Sac,
    /// SAC with an ensemble of `sac.n_critics_sac_n` critics (min over the ensemble).
    SacN,
    /// Behaviour cloning (stage 1 continued in stage 2).
    Bc,
    /// TD3 with a BC term (`td3bc.alpha`).
    Td3Bc,
}

impl Algo {
    /// The name used on the command line and in checkpoints.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cql => "cql",
            Self::Sac => "sac",
            Self::SacN => "sac-n",
            Self::Bc => "bc",
            Self::Td3Bc => "td3-bc",
        }
    }

    /// Its policy head under `cfg` (`bc.head` for the deterministic methods).
    pub fn head(self, cfg: &TrainConfig) -> PolicyHead {
        match self {
            Self::Sac | Self::SacN => PolicyHead::Gaussian,
            Self::Cql | Self::Bc | Self::Td3Bc => stage1_head(cfg),
        }
    }

    /// Critics it trains (0 for BC).
    pub fn critics(self, cfg: &TrainConfig) -> usize {
        match self {
            Self::Bc => 0,
            Self::SacN => cfg.sac.n_critics_sac_n,
            Self::Cql | Self::Sac | Self::Td3Bc => 2,
        }
    }

    /// Whether it has a temperature.
    pub fn has_alpha(self) -> bool {
        matches!(self, Self::Sac | Self::SacN)
    }
}

/// The head of stage 1's action head `f` (`bc.head`).
pub fn stage1_head(cfg: &TrainConfig) -> PolicyHead {
    match cfg.bc.head {
        ActionHead::Tanh => PolicyHead::Deterministic,
        ActionHead::Categorical => PolicyHead::Categorical,
    }
}

/// TD3-BC's actor loss (Fujimoto & Gu 2021): `-lambda Q + bc`, with `bc` the BC term
/// ([`Learner::bc_term`]) and `lambda = alpha / mean|Q|` held constant (no gradient
/// through it).
fn td3bc_actor_loss(q: &Tensor, bc: &Tensor, alpha: f64) -> Tensor {
    let lambda = alpha / (q.abs().mean(Kind::Float).detach() + 1e-6);
    -q.mean(Kind::Float) * lambda + bc
}

/// Stage 1 or stage 2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// BC pretraining of the encoder and the action head.
    Pretrain,
    /// The algorithm proper.
    Rl,
}

/// Per-step quantities logged to the metrics CSV.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// BC loss `E ||f(phi(s)) - a||_2` (stage 1 and BC).
    BcLoss,
    /// Critic loss per critic (TD + conservative term).
    CriticLoss,
    /// Actor loss.
    ActorLoss,
    /// TD loss per critic, `E (Q(s,a) - y)^2`.
    TdLoss,
    /// CQL gap `E [tau log mean_c exp(Q(s,a_c)/tau) - Q(s,a)]` over the candidates.
    CqlGap,
    /// Mean `Q(s, a)` on data actions.
    QData,
    /// Mean `Q(s, Pi(pi(s)))` on the (projected) policy action.
    QPolicy,
    /// Mean `||pi(s) - a||_2` to the data action (policy's acting action).
    BcErr,
    /// SAC temperature.
    Alpha,
}

impl Metric {
    /// Every metric, in CSV column order.
    pub const ALL: [Self; 9] = [
        Self::BcLoss,
        Self::CriticLoss,
        Self::ActorLoss,
        Self::TdLoss,
        Self::CqlGap,
        Self::QData,
        Self::QPolicy,
        Self::BcErr,
        Self::Alpha,
    ];

    /// CSV column name.
    pub fn name(self) -> &'static str {
        match self {
            Self::BcLoss => "bc_loss",
            Self::CriticLoss => "critic_loss",
            Self::ActorLoss => "actor_loss",
            Self::TdLoss => "td_loss",
            Self::CqlGap => "cql_gap",
            Self::QData => "q_data",
            Self::QPolicy => "q_policy",
            Self::BcErr => "bc_err",
            Self::Alpha => "alpha",
        }
    }
}

/// One step's metrics (absent ones are `None`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    values: [Option<f64>; 9],
}

impl StepStats {
    /// Value of `m`.
    pub fn get(&self, m: Metric) -> Option<f64> {
        self.values[m as usize]
    }

    fn set(&mut self, m: Metric, v: f64) {
        self.values[m as usize] = Some(v);
    }
}

/// The losses of one batch, before any backward pass.
#[derive(Debug)]
pub struct Losses {
    /// Critic loss (gradient to critics and, for RL methods, the encoder).
    pub critic: Option<Tensor>,
    /// Actor loss (gradient to the actor; for BC also the encoder).
    pub actor: Option<Tensor>,
    /// Temperature loss.
    pub alpha: Option<Tensor>,
    scalars: Vec<(Metric, Tensor)>,
}

impl Losses {
    /// The sum of the present losses.
    pub fn total(&self) -> Option<Tensor> {
        [&self.critic, &self.actor, &self.alpha]
            .into_iter()
            .flatten()
            .fold(None, |acc: Option<Tensor>, l| Some(acc.map_or_else(|| l.shallow_clone(), |a| a + l)))
    }

    /// The logged scalars.
    pub fn stats(&self) -> Result<StepStats, TrainError> {
        let mut s = StepStats::default();
        for (m, t) in &self.scalars {
            s.set(*m, f64::try_from(t.detach())?);
        }
        Ok(s)
    }
}

/// Target networks with `(target, online)` tensor pairs for Polyak averaging.
#[derive(Debug)]
pub struct Targets {
    /// Target encoder.
    pub encoder: Part<Encoder>,
    /// Target actor.
    pub actor: Part<Actor>,
    /// Target critics.
    pub critic: Part<CriticEnsemble>,
    pairs: Vec<(Tensor, Tensor)>,
}

fn pairs(target: &nn::VarStore, online: &nn::VarStore) -> Result<Vec<(Tensor, Tensor)>, TrainError> {
    let src = online.variables();
    let mut out: Vec<(String, Tensor, Tensor)> = Vec::new();
    for (name, t) in target.variables() {
        let s =
            src.get(&name).ok_or_else(|| TrainError::Other(format!("target variable {name} has no online twin")))?;
        out.push((name, t, s.shallow_clone()));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out.into_iter().map(|(_, t, s)| (t, s)).collect())
}

/// An exponential moving average of the encoder and the actor (`bc.ema` in stage 1,
/// `rl.ema` in stage 2).
#[derive(Debug)]
struct Average {
    decay: f64,
    encoder: Part<Encoder>,
    actor: Part<Actor>,
    pairs: Vec<(Tensor, Tensor)>,
}

impl Average {
    fn of(
        decay: f64,
        encoder: &Part<Encoder>,
        actor: &Part<Actor>,
        net: &NetConfig,
        head: PolicyHead,
    ) -> Result<Option<Self>, TrainError> {
        if decay <= 0.0 {
            return Ok(None);
        }
        let e = encoder.frozen_copy(|p| Encoder::new(p, net))?;
        let a = actor.frozen_copy(|p| Ok(Actor::new(p, net, head)))?;
        let mut both = pairs(&e.vs, &encoder.vs)?;
        both.extend(pairs(&a.vs, &actor.vs)?);
        Ok(Some(Self { decay, encoder: e, actor: a, pairs: both }))
    }

    /// Exchanges the averaged and the online weights (in place, the same tensors).
    fn swap(&self) {
        tch::no_grad(|| {
            for (avg, online) in &self.pairs {
                let tmp = online.copy();
                let (mut o, mut a) = (online.shallow_clone(), avg.shallow_clone());
                o.copy_(avg);
                a.copy_(&tmp);
            }
        });
    }
}

/// One named optimiser over one part, with its configured learning rate.
#[derive(Debug)]
struct ParamGroup {
    name: &'static str,
    opt: nn::Optimizer,
    /// The configured learning rate ([`Learner::scale_lr`] multiplies it).
    lr: f64,
}

/// The heads' inputs of every transition of a data set under a frozen encoder
/// ([`Learner::encoder_frozen`]), computed once so that stage 2's updates skip the
/// encoder (its forward pass on both observations) and the scan gathering; the same
/// function as the per-update encoding, evaluated in chunks.
#[derive(Debug)]
pub struct StateCache {
    /// `[N, S]`: of each transition's `s_t`.
    pub s: Tensor,
    /// `[N, S]`: of each transition's `s_t+1`.
    pub s2: Tensor,
}

impl StateCache {
    /// Rows per encoder pass while building.
    pub const CHUNK: i64 = 4096;

    fn build(l: &Learner, ds: &Dataset) -> Self {
        let n = ds.len() as i64;
        let dev = ds.frames.device();
        let (mut s, mut s2) = (Vec::new(), Vec::new());
        let mut start = 0;
        while start < n {
            let len = Self::CHUNK.min(n - start);
            let (obs, next_obs) = ds.observations(&Tensor::arange_start(start, start + len, (Kind::Int64, dev)));
            s.push(l.encode(&obs));
            s2.push(l.encode(&next_obs));
            start += len;
        }
        Self { s: Tensor::cat(&s, 0), s2: Tensor::cat(&s2, 0) }
    }

    /// The states of rows `idx` (`[B]` i64).
    pub fn select(&self, idx: &Tensor) -> States {
        States { s: self.s.index_select(0, idx), s2: self.s2.index_select(0, idx) }
    }

    /// The transitions of rows `idx` of `ds` with their states from the cache (no scans
    /// gathered).
    pub fn batch(&self, ds: &Dataset, idx: &Tensor) -> Batch {
        ds.batch_of(idx, Inputs::States(self.select(idx)))
    }
}

/// A learner: networks, targets, optimisers and the update rule of one algorithm.
#[derive(Debug)]
pub struct Learner {
    /// The algorithm (stage 1 is [`Algo::Bc`] with [`Stage::Pretrain`]).
    pub algo: Algo,
    /// Which stage.
    pub stage: Stage,
    cfg: TrainConfig,
    /// Input normalisation statistics.
    pub normaliser: Normaliser,
    norm: NormTensors,
    /// The action grid.
    pub grid: GridProjector,
    /// Encoder `phi`.
    pub encoder: Part<Encoder>,
    /// Policy head (the action head `f` in stage 1).
    pub actor: Part<Actor>,
    /// Critic ensemble (none for BC).
    pub critic: Option<Part<CriticEnsemble>>,
    /// Target networks (none for BC).
    pub targets: Option<Targets>,
    /// `log alpha` (SAC, SAC-N).
    pub log_alpha: Option<Part<Tensor>>,
    opts: Vec<ParamGroup>,
    average: Option<Average>,
    /// Gradient steps taken by this learner.
    pub steps: u64,
}

/// The device named by `cfg.device` (`cpu`, `cuda`, `cuda:N`).
pub fn device_of(cfg: &TrainConfig) -> Result<Device, TrainError> {
    match cfg.device.as_str() {
        "cpu" => Ok(Device::Cpu),
        "cuda" => Ok(Device::Cuda(0)),
        s => s
            .strip_prefix("cuda:")
            .and_then(|n| n.parse().ok())
            .map(Device::Cuda)
            .ok_or_else(|| TrainError::Device(s.to_owned())),
    }
}

/// Steps between diagnostic passes (`bc_err`, `q_policy` of non-CQL methods, `alpha`).
pub const METRIC_EVERY: u64 = 10;

fn adam(vs: &nn::VarStore, lr: f64, wd: f64) -> Result<nn::Optimizer, TrainError> {
    Ok(nn::Adam { wd, ..Default::default() }.build(vs, lr)?)
}

impl Learner {
    /// Stage 1: a fresh encoder and action head `f`, Adam at `bc.lr` with `bc.weight_decay`.
    pub fn pretrain(cfg: &TrainConfig, normaliser: Normaliser) -> Result<Self, TrainError> {
        let device = device_of(cfg)?;
        let net = &cfg.net;
        let head = stage1_head(cfg);
        let encoder = Part::build(device, |p| Encoder::new(p, net))?;
        let actor = Part::build(device, |p| Ok(Actor::new(p, net, head)))?;
        let opts = vec![
            ParamGroup { name: "encoder", opt: adam(&encoder.vs, cfg.bc.lr, cfg.bc.weight_decay)?, lr: cfg.bc.lr },
            ParamGroup { name: "actor", opt: adam(&actor.vs, cfg.bc.lr, cfg.bc.weight_decay)?, lr: cfg.bc.lr },
        ];
        let average = Average::of(cfg.bc.ema, &encoder, &actor, net, head)?;
        Ok(Self {
            algo: Algo::Bc,
            stage: Stage::Pretrain,
            cfg: cfg.clone(),
            norm: normaliser.tensors(device),
            normaliser,
            grid: GridProjector::new(net.grid, device),
            encoder,
            actor,
            critic: None,
            targets: None,
            log_alpha: None,
            opts,
            average,
            steps: 0,
        })
    }

    /// Stage 2 of `algo`, starting from the stage 1 learner `pre` (its encoder; for BC,
    /// or with `rl.actor_init = "bc-head"`, also its action head). `None` starts from a
    /// fresh encoder (tests).
    pub fn rl(
        algo: Algo,
        cfg: &TrainConfig,
        normaliser: Normaliser,
        pre: Option<&Learner>,
    ) -> Result<Self, TrainError> {
        let device = device_of(cfg)?;
        let net = &cfg.net;
        let head = algo.head(cfg);
        let mut encoder = Part::build(device, |p| Encoder::new(p, net))?;
        let mut actor = Part::build(device, |p| Ok(Actor::new(p, net, head)))?;
        if let Some(pre) = pre {
            encoder.vs.copy(&pre.encoder.vs)?;
            let copy_head = algo == Algo::Bc || (cfg.rl.actor_init == ActorInit::BcHead && head == stage1_head(cfg));
            if copy_head {
                actor.vs.copy(&pre.actor.vs)?;
            }
        }
        let average = Average::of(cfg.rl.ema, &encoder, &actor, net, head)?;
        let n = algo.critics(cfg);
        let critic = if n > 0 { Some(Part::build(device, |p| Ok(CriticEnsemble::new(p, net, n)))?) } else { None };
        let targets = match &critic {
            Some(c) => {
                let te = encoder.frozen_copy(|p| Encoder::new(p, net))?;
                let ta = actor.frozen_copy(|p| Ok(Actor::new(p, net, head)))?;
                let tc = c.frozen_copy(|p| Ok(CriticEnsemble::new(p, net, n)))?;
                let mut all = pairs(&te.vs, &encoder.vs)?;
                all.extend(pairs(&ta.vs, &actor.vs)?);
                all.extend(pairs(&tc.vs, &c.vs)?);
                Some(Targets { encoder: te, actor: ta, critic: tc, pairs: all })
            }
            None => None,
        };
        let log_alpha = if algo.has_alpha() {
            let init = cfg.sac.init_alpha.ln();
            Some(Part::build(device, |p| Ok(p.var("log_alpha", &[1], nn::Init::Const(init))))?)
        } else {
            None
        };
        let rl = &cfg.rl;
        let mut opts = vec![
            ParamGroup { name: "encoder", opt: adam(&encoder.vs, rl.encoder_lr, 0.0)?, lr: rl.encoder_lr },
            ParamGroup { name: "actor", opt: adam(&actor.vs, rl.actor_lr, 0.0)?, lr: rl.actor_lr },
        ];
        if let Some(c) = &critic {
            opts.push(ParamGroup { name: "critic", opt: adam(&c.vs, rl.critic_lr, 0.0)?, lr: rl.critic_lr });
        }
        if let Some(a) = &log_alpha {
            opts.push(ParamGroup { name: "log_alpha", opt: adam(&a.vs, rl.alpha_lr, 0.0)?, lr: rl.alpha_lr });
        }
        Ok(Self {
            algo,
            stage: Stage::Rl,
            cfg: cfg.clone(),
            norm: normaliser.tensors(device),
            normaliser,
            grid: GridProjector::new(net.grid, device),
            encoder,
            actor,
            critic,
            targets,
            log_alpha,
            opts,
            average,
            steps: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// Current temperature `alpha` (SAC variants), else `None`.
    pub fn alpha(&self) -> Option<Tensor> {
        self.log_alpha.as_ref().map(|a| a.net.detach().exp())
    }

    /// Whether step `steps` updates the actor (TD3-BC delays it).
    fn actor_step(&self) -> bool {
        if self.stage == Stage::Pretrain {
            return true;
        }
        if self.algo != Algo::Bc && self.steps < self.cfg.rl.actor_warmup_steps {
            return false;
        }
        self.algo != Algo::Td3Bc || self.steps.is_multiple_of(self.cfg.td3bc.policy_delay as u64)
    }

    /// Whether this learner's encoder never changes: stage 2 with `rl.encoder_lr = 0`
    /// (its Adam steps are then exactly zero, its target and average stay equal to it).
    /// The heads' inputs are then a function of the observation alone: the updates
    /// compute them without gradient, or take them from a [`StateCache`].
    pub fn encoder_frozen(&self) -> bool {
        self.stage == Stage::Rl && self.cfg.rl.encoder_lr == 0.0
    }

    /// The heads' input `s = [z, m, near-field pose]` of `obs` through `encoder` (with
    /// gradient unless the caller turned it off).
    fn state(&self, encoder: &Encoder, obs: &seg_nets::Obs) -> Tensor {
        let f = self.norm.apply(obs);
        let z = encoder.forward(&f);
        f.state(&z, &self.cfg.net.pose_scales_m)
    }

    /// The heads' input `s = [z, m, near-field pose]` of `obs`, without gradient.
    pub fn encode(&self, obs: &seg_nets::Obs) -> Tensor {
        tch::no_grad(|| self.state(&self.encoder.net, obs))
    }

    /// The states of every transition of `ds`, when the encoder is frozen
    /// ([`Learner::encoder_frozen`]); `None` otherwise.
    pub fn state_cache(&self, ds: &Dataset) -> Option<StateCache> {
        self.encoder_frozen().then(|| StateCache::build(self, ds))
    }

    /// The losses of `b` for the next update (no backward pass, nothing changes). A
    /// batch of cached states needs a frozen encoder (its gradient would be lost).
    pub fn losses(&self, b: &Batch) -> Result<Losses, TrainError> {
        let s = match &b.inputs {
            Inputs::States(st) if self.encoder_frozen() => st.s.shallow_clone(),
            Inputs::States(_) => {
                return Err(TrainError::Other(
                    "a batch of cached states for a learner whose encoder trains (rl.encoder_lr > 0 or stage 1)".into(),
                ));
            }
            Inputs::Observations { obs, .. } if self.encoder_frozen() => self.encode(obs),
            Inputs::Observations { obs, .. } => self.state(&self.encoder.net, obs),
        };
        let mut scalars = Vec::new();
        if self.stage == Stage::Pretrain || self.algo == Algo::Bc {
            let target = self.bc_target(b);
            let a = self.actor.net.act(&s);
            let sq = (a - target).square().sum_dim_intlist(-1, false, Kind::Float);
            // eq. 4: the L2 norm, not its square (eps keeps the gradient finite at 0).
            let err = (&sq + 1e-8).sqrt().mean(Kind::Float);
            let loss = match (self.actor.net.two_hot_loss(&s, target), self.cfg.bc.loss) {
                (Some(cross_entropy), _) => cross_entropy,
                (None, crate::config::BcLoss::L2Norm) => err.shallow_clone(),
                (None, crate::config::BcLoss::SquaredError) => sq.mean(Kind::Float),
            };
            scalars.push((Metric::BcLoss, loss.detach()));
            scalars.push((Metric::BcErr, err.detach()));
            return Ok(Losses { critic: None, actor: Some(loss), alpha: None, scalars });
        }
        let s_d = s.detach();
        let y = self.td_target(b);
        let critic_loss = self.critic_loss(b, &s, &s_d, &y, &mut scalars);
        let (actor, alpha) = if self.actor_step() { self.actor_loss(b, &s_d, &mut scalars) } else { (None, None) };
        // Diagnostics that need extra passes, every METRIC_EVERY steps (epoch means are
        // over those steps).
        if self.steps.is_multiple_of(METRIC_EVERY) {
            self.diagnostics(b, &s_d, &mut scalars);
        }
        Ok(Losses { critic: critic_loss, actor, alpha, scalars })
    }

    /// The BC term of TD3-BC's (and CQL's `cql.bc_alpha`) actor loss for the policy's
    /// action `a` on states `s`: `mean (a - target)^2` (TD3-BC's), or for a categorical
    /// head the cross-entropy to the labels' two-hot distributions (stage 1's loss).
    fn bc_term(&self, s: &Tensor, a: &Tensor, b: &Batch) -> Tensor {
        let target = self.bc_target(b);
        self.actor.net.two_hot_loss(s, target).unwrap_or_else(|| (a - target).square().mean(Kind::Float))
    }

    /// The labels of the BC loss (stage 1, BC, and TD3-BC's BC term): `bc.target`.
    fn bc_target<'a>(&self, b: &'a Batch) -> &'a Tensor {
        match self.cfg.bc.target {
            BcTarget::Executed => &b.action,
            BcTarget::Expert => &b.expert_action,
            BcTarget::Proposal => &b.expert_proposal,
        }
    }

    fn diagnostics(&self, b: &Batch, s_d: &Tensor, scalars: &mut Vec<(Metric, Tensor)>) {
        tch::no_grad(|| {
            let a = self.actor.net.act(s_d);
            let err = (&a - self.bc_target(b)).square().sum_dim_intlist(-1, false, Kind::Float).sqrt();
            scalars.push((Metric::BcErr, err.mean(Kind::Float)));
            if let Some(c) = &self.critic
                && self.algo != Algo::Cql
            {
                let (_, ag) = self.grid.project(&a);
                scalars.push((Metric::QPolicy, c.net.forward(s_d, &ag.unsqueeze(1)).mean(Kind::Float)));
            }
            if let Some(al) = self.alpha() {
                scalars.push((Metric::Alpha, al.squeeze()));
            }
        });
    }

    /// `y = r + gamma (1 - done) [min_j Q'_j(s', Pi(a')) (- alpha log pi(a'|s'))]`, no gradient:
    /// `a' = pi'(s')` (CQL), `pi'(s') + clipped noise` (TD3-BC), `a' ~ pi(s')` (SAC).
    fn td_target(&self, b: &Batch) -> Tensor {
        tch::no_grad(|| {
            let Some(t) = &self.targets else { return b.reward.zeros_like() };
            let s2 = match &b.inputs {
                // Only a frozen encoder's states are cached, and its target is itself.
                Inputs::States(st) => st.s2.shallow_clone(),
                Inputs::Observations { next_obs, .. } => self.state(&t.encoder.net, next_obs),
            };
            let (a2, log_prob) = match self.algo {
                Algo::Td3Bc => {
                    let a = t.actor.net.act(&s2);
                    let c = &self.cfg.td3bc;
                    let noise = (a.randn_like() * c.policy_noise).clamp(-c.noise_clip, c.noise_clip);
                    ((a + noise).clamp(-1.0, 1.0), None)
                }
                Algo::Sac | Algo::SacN => {
                    let smp = self.actor.net.sample(&s2);
                    (smp.action, Some(smp.log_prob))
                }
                Algo::Cql | Algo::Bc => (t.actor.net.act(&s2), None),
            };
            let (_, a2) = self.grid.project(&a2);
            let q2 = CriticEnsemble::min_over_members(&t.critic.net.forward(&s2, &a2.unsqueeze(1))).squeeze_dim(-1);
            let v2 = match (log_prob, self.alpha()) {
                (Some(lp), Some(al)) => q2 - al * lp,
                _ => q2,
            };
            &b.reward + (1.0 - &b.done) * v2 * self.cfg.rl.gamma
        })
    }

    fn critic_loss(
        &self,
        b: &Batch,
        s: &Tensor,
        s_d: &Tensor,
        y: &Tensor,
        out: &mut Vec<(Metric, Tensor)>,
    ) -> Option<Tensor> {
        let critic = self.critic.as_ref()?;
        let n = critic.net.len() as f64;
        let a_data = b.action.unsqueeze(1);
        if self.algo == Algo::Cql {
            let c = &self.cfg.cql;
            let bsz = b.action.size()[0];
            let (nu, np) = (c.n_uniform as i64, c.n_policy as i64);
            let cands = tch::no_grad(|| {
                let mut parts = vec![a_data.shallow_clone()];
                if nu > 0 {
                    parts.push(self.grid.uniform(bsz, nu));
                }
                if np > 0 {
                    let a_pi = self.actor.net.act(s_d).unsqueeze(1);
                    // Candidate 0 is Pi(pi(s)) itself, the others perturbed copies.
                    let noise = Tensor::randn([bsz, np, 3], (Kind::Float, a_pi.device())) * c.policy_noise;
                    let _ = noise.narrow(1, 0, 1).zero_();
                    let (_, proj) = self.grid.project(&(a_pi + noise));
                    parts.push(proj);
                }
                Tensor::cat(&parts, 1)
            });
            let q = critic.net.forward(s, &cands); // [N, B, 1 + C]
            let q_data = q.select(2, 0);
            let q_c = q.narrow(2, 1, nu + np);
            let td = (&q_data - y.unsqueeze(0)).square().mean(Kind::Float);
            // tau * log-mean-exp (= log-sum-exp - tau ln C: the same gradient as eq. 6).
            let lme = (q_c / c.tau).logsumexp([2], false) * c.tau - c.tau * ((nu + np) as f64).ln();
            let gap = (lme - &q_data).mean(Kind::Float);
            let per_critic = &td + &gap * c.alpha;
            out.push((Metric::TdLoss, td.detach()));
            out.push((Metric::CqlGap, gap.detach()));
            out.push((Metric::CriticLoss, per_critic.detach()));
            out.push((Metric::QData, q_data.detach().mean(Kind::Float)));
            if np > 0 {
                out.push((Metric::QPolicy, q.select(2, 1 + nu).detach().mean(Kind::Float)));
            }
            // Summed over members: each critic gets the gradient of its own loss.
            Some(per_critic * n)
        } else {
            let q = critic.net.forward(s, &a_data).squeeze_dim(-1); // [N, B]
            let td = (&q - y.unsqueeze(0)).square().mean(Kind::Float);
            out.push((Metric::TdLoss, td.detach()));
            out.push((Metric::CriticLoss, td.detach()));
            out.push((Metric::QData, q.detach().mean(Kind::Float)));
            Some(td * n)
        }
    }

    fn actor_loss(&self, b: &Batch, s_d: &Tensor, out: &mut Vec<(Metric, Tensor)>) -> (Option<Tensor>, Option<Tensor>) {
        let Some(critic) = &self.critic else { return (None, None) };
        match self.algo {
            Algo::Td3Bc => {
                let a = self.actor.net.act(s_d);
                let q1 = critic.net.forward_frozen(s_d, &a.unsqueeze(1)).get(0).squeeze_dim(-1);
                let loss = td3bc_actor_loss(&q1, &self.bc_term(s_d, &a, b), self.cfg.td3bc.alpha);
                out.push((Metric::ActorLoss, loss.detach()));
                (Some(loss), None)
            }
            Algo::Sac | Algo::SacN => {
                let smp = self.actor.net.sample(s_d);
                let q = CriticEnsemble::min_over_members(&critic.net.forward_frozen(s_d, &smp.action.unsqueeze(1)))
                    .squeeze_dim(-1);
                let alpha = self.alpha().unwrap_or_else(|| Tensor::ones([1], (Kind::Float, s_d.device())));
                let loss = (alpha * &smp.log_prob - q).mean(Kind::Float);
                out.push((Metric::ActorLoss, loss.detach()));
                let target_entropy = self.cfg.sac.target_entropy.unwrap_or(-(seg_nets::ACTION_DIM as f64));
                let alpha_loss = self
                    .log_alpha
                    .as_ref()
                    .map(|la| -(&la.net * (smp.log_prob.detach() + target_entropy)).mean(Kind::Float));
                (Some(loss), alpha_loss)
            }
            Algo::Cql | Algo::Bc => {
                let a = self.actor.net.act(s_d);
                let q =
                    CriticEnsemble::min_over_members(&critic.net.forward_frozen(s_d, &a.unsqueeze(1))).squeeze_dim(-1);
                let loss = if self.cfg.cql.bc_alpha > 0.0 {
                    // TD3-BC's actor on CQL's critics (`cql.bc_alpha`).
                    td3bc_actor_loss(&q, &self.bc_term(s_d, &a, b), self.cfg.cql.bc_alpha)
                } else {
                    -q.mean(Kind::Float)
                };
                out.push((Metric::ActorLoss, loss.detach()));
                (Some(loss), None)
            }
        }
    }

    /// Sets every optimiser's learning rate to `factor` times its configured one (a
    /// schedule's step; 1 restores the configured rates).
    pub fn scale_lr(&mut self, factor: f64) {
        for o in &mut self.opts {
            o.opt.set_lr(o.lr * factor);
        }
    }

    /// Sets every gradient to none.
    pub fn zero_grad(&mut self) {
        for o in &mut self.opts {
            o.opt.zero_grad();
        }
    }

    /// One gradient step on `b`: losses, one backward pass, every optimiser steps
    /// (parameters without a gradient are skipped), then the targets move.
    pub fn update(&mut self, b: &Batch) -> Result<StepStats, TrainError> {
        let actor_step = self.actor_step();
        let losses = self.losses(b)?;
        self.zero_grad();
        if let Some(total) = losses.total() {
            total.backward();
        }
        for o in &mut self.opts {
            o.opt.step();
        }
        let moves_targets = self.algo != Algo::Td3Bc || actor_step;
        if moves_targets && let Some(t) = &self.targets {
            let rho = self.cfg.rl.polyak;
            tch::no_grad(|| {
                for (tgt, src) in &t.pairs {
                    let mut tgt = tgt.shallow_clone();
                    let _ = tgt.lerp_(src, rho);
                }
            });
        }
        if let Some(avg) = &self.average {
            let w = 1.0 - avg.decay;
            tch::no_grad(|| {
                for (tgt, src) in &avg.pairs {
                    let mut tgt = tgt.shallow_clone();
                    let _ = tgt.lerp_(src, w);
                }
            });
        }
        self.steps += 1;
        losses.stats()
    }

    /// Replaces the encoder and actor by their moving average (`bc.ema`, `rl.ema`;
    /// nothing without one) and stops averaging: the end of a stage.
    pub fn adopt_average(&mut self) -> Result<(), TrainError> {
        if let Some(avg) = self.average.take() {
            self.encoder.vs.copy(&avg.encoder.vs)?;
            self.actor.vs.copy(&avg.actor.vs)?;
        }
        Ok(())
    }

    /// Writes a checkpoint of the weights that [`Self::adopt_average`] would leave (the
    /// moving average where there is one); the learner is as before afterwards.
    pub fn save_averaged(&self, path: &Path, dataset: Option<DatasetRef>, total_steps: u64) -> Result<(), TrainError> {
        let Some(avg) = &self.average else { return self.save(path, dataset, total_steps) };
        avg.swap();
        let saved = self.save(path, dataset, total_steps);
        avg.swap();
        saved
    }

    /// Names of the optimised groups, in order.
    pub fn groups(&self) -> Vec<&'static str> {
        self.opts.iter().map(|o| o.name).collect()
    }

    /// The parts stored in a checkpoint, with their names.
    pub fn parts(&self) -> Vec<(&'static str, &nn::VarStore)> {
        let mut v: Vec<(&'static str, &nn::VarStore)> = vec![("encoder", &self.encoder.vs), ("actor", &self.actor.vs)];
        if let Some(c) = &self.critic {
            v.push(("critic", &c.vs));
        }
        if let Some(t) = &self.targets {
            v.push(("target_encoder", &t.encoder.vs));
            v.push(("target_actor", &t.actor.vs));
            v.push(("target_critic", &t.critic.vs));
        }
        if let Some(a) = &self.log_alpha {
            v.push(("log_alpha", &a.vs));
        }
        v
    }

    /// Writes a checkpoint of every part (see `seg_nets::checkpoint`).
    pub fn save(&self, path: &Path, dataset: Option<DatasetRef>, total_steps: u64) -> Result<(), TrainError> {
        let parts = self.parts();
        let meta = CheckpointMeta {
            format: CHECKPOINT_FORMAT.to_owned(),
            algorithm: match self.stage {
                Stage::Pretrain => "bc-pretrain".to_owned(),
                Stage::Rl => self.algo.name().to_owned(),
            },
            policy: self.actor.net.head(),
            net: self.cfg.net.clone(),
            critics: self.critic.as_ref().map_or(0, |c| c.net.len()),
            normaliser: self.normaliser.clone(),
            parts: parts.iter().map(|(n, _)| (*n).to_owned()).collect(),
            steps: total_steps,
            dataset,
            git_revision: crate::git_revision(),
            config: serde_json::to_value(&self.cfg).map_err(|e| TrainError::Other(format!("config to JSON: {e}")))?,
            executor: self.cfg.executor,
            combine: seg_nets::EnsembleCombine::Mean,
        };
        checkpoint::save(path, &meta, &parts)?;
        Ok(())
    }

    /// Loads the parts of a checkpoint this learner has (the encoder and actor at least),
    /// after checking that its architecture is this learner's.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), TrainError> {
        check_net(ck, &self.cfg.net)?;
        ck.load_part("encoder", &mut self.encoder.vs)?;
        ck.load_part("actor", &mut self.actor.vs)?;
        if let Some(c) = &mut self.critic
            && ck.has_part("critic")
        {
            ck.load_part("critic", &mut c.vs)?;
        }
        Ok(())
    }
}

/// Fails unless the checkpoint's architecture is `net`.
pub fn check_net(ck: &Checkpoint, net: &NetConfig) -> Result<(), TrainError> {
    checkpoint::expect_shape(&ck.meta, &ck.path, net.k, net.l)?;
    if &ck.meta.net != net {
        return Err(TrainError::Net(seg_nets::NetError::Mismatch {
            path: ck.path.clone(),
            what: "architecture".into(),
            expected: serde_json::to_string(net).unwrap_or_default(),
            found: serde_json::to_string(&ck.meta.net).unwrap_or_default(),
        }));
    }
    Ok(())
}
