//! Networks held with their variable stores, and the inference-side [`Policy`]
//! (encoder + policy head + normalisation + grid), loadable from a checkpoint.

use crate::NetError;
use crate::actor::{Actor, PolicyHead};
use crate::checkpoint::{Checkpoint, CheckpointMeta, EnsembleCombine, expect_shape};
use crate::critic::CriticEnsemble;
use crate::encoder::Encoder;
use crate::grid::GridProjector;
use crate::normalise::{NormTensors, Obs};
use std::path::Path;
use tch::{Device, Kind, Tensor, nn};

/// A network with the variable store that owns its parameters (one store per part, so
/// that each part gets its own optimiser, learning rate and checkpoint prefix).
#[derive(Debug)]
pub struct Part<M> {
    /// The parameters.
    pub vs: nn::VarStore,
    /// The module (its tensors share storage with `vs`).
    pub net: M,
}

impl<M> Part<M> {
    /// Builds a module in a fresh store on `device`.
    pub fn build(device: Device, f: impl FnOnce(&nn::Path) -> Result<M, NetError>) -> Result<Self, NetError> {
        let vs = nn::VarStore::new(device);
        let net = f(&vs.root())?;
        Ok(Self { vs, net })
    }

    /// A frozen copy (a target network): same architecture built by `f`, weights
    /// copied from `self`, no gradients.
    pub fn frozen_copy(&self, f: impl FnOnce(&nn::Path) -> Result<M, NetError>) -> Result<Self, NetError> {
        let mut copy = Self::build(self.vs.device(), f)?;
        copy.vs.copy(&self.vs)?;
        copy.vs.freeze();
        Ok(copy)
    }
}

/// What the policy node runs: `a = Pi(pi(phi(normalise(s)), m))`. A checkpoint may hold
/// an ensemble of such policies on one normaliser ([`member_parts`]); the policy then
/// acts with the mean of its members' actions, or with the mean over the members in the
/// voted gear ([`EnsembleCombine`], the checkpoint's `combine`).
#[derive(Debug)]
pub struct Policy {
    /// The checkpoint's metadata.
    pub meta: CheckpointMeta,
    members: Vec<(Part<Encoder>, Part<Actor>)>,
    norm: NormTensors,
    grid: GridProjector,
    /// The trained critics ([`Self::load_critic`]; `None` unless asked for).
    critic: Option<Part<CriticEnsemble>>,
}

/// The checkpoint parts of ensemble member `k`: `encoder` and `actor` for member 0 (every
/// checkpoint's policy), `member{k}.encoder` and `member{k}.actor` for the others.
pub fn member_parts(k: usize) -> (String, String) {
    if k == 0 {
        ("encoder".to_owned(), "actor".to_owned())
    } else {
        (format!("member{k}.encoder"), format!("member{k}.actor"))
    }
}

/// Members of the policy ensemble a checkpoint's part list describes: 1, plus one for
/// each `member{k}.actor` part with `k = 1, 2, ...` (consecutive).
pub fn ensemble_size(meta: &CheckpointMeta) -> usize {
    let has = |name: &str| meta.parts.iter().any(|p| p == name);
    // At most one member per listed part: the count is bounded by the metadata.
    (1..=meta.parts.len()).find(|&k| !has(&member_parts(k).1)).unwrap_or(1)
}

impl Policy {
    /// Loads parts `encoder` and `actor` of a checkpoint.
    pub fn load(path: &Path, device: Device) -> Result<Self, NetError> {
        let ck = Checkpoint::read(path)?;
        Self::from_checkpoint(&ck, device)
    }

    /// Like [`Self::load`], and fails unless the checkpoint is for `K = k`, `L = l`.
    pub fn load_expecting(path: &Path, device: Device, k: usize, l: usize) -> Result<Self, NetError> {
        let ck = Checkpoint::read(path)?;
        expect_shape(&ck.meta, path, k, l)?;
        Self::from_checkpoint(&ck, device)
    }

    /// Builds the networks of `ck.meta` and copies the weights in.
    pub fn from_checkpoint(ck: &Checkpoint, device: Device) -> Result<Self, NetError> {
        let meta = ck.meta.clone();
        meta.net.validate().map_err(|e| NetError::BadCheckpoint { path: ck.path.clone(), reason: e.to_string() })?;
        expect_shape(&meta, &ck.path, meta.net.k, meta.net.l)?;
        ck.check_policy_size()?;
        let mut members = Vec::new();
        for k in 0..ensemble_size(&meta) {
            let (enc, act) = member_parts(k);
            // Each member's tensors must be there before its networks are built.
            let need = meta.net.min_policy_weights();
            let have = ck.part_values(&enc) + ck.part_values(&act);
            if have < need {
                return Err(NetError::BadCheckpoint {
                    path: ck.path.clone(),
                    reason: format!("ensemble member {k} ({enc}, {act}) holds {have} values, its architecture {need}"),
                });
            }
            let mut encoder = Part::build(device, |p| Encoder::new(p, &meta.net))?;
            let mut actor = Part::build(device, |p| Ok(Actor::new(p, &meta.net, meta.policy)))?;
            ck.load_part(&enc, &mut encoder.vs)?;
            ck.load_part(&act, &mut actor.vs)?;
            encoder.vs.freeze();
            actor.vs.freeze();
            members.push((encoder, actor));
        }
        let norm = meta.normaliser.tensors(device);
        let grid = GridProjector::new(meta.net.grid, device);
        Ok(Self { meta, members, norm, grid, critic: None })
    }

    /// Loads the checkpoint's critic ensemble (part `critic`) beside the policy, for
    /// [`Self::q_values`]. Only a single policy has one: an ensemble checkpoint keeps
    /// its members' encoders and heads, not their critics.
    pub fn load_critic(&mut self, ck: &Checkpoint) -> Result<(), NetError> {
        let bad = |reason: String| NetError::BadCheckpoint { path: ck.path.clone(), reason };
        if self.members.len() != 1 {
            return Err(bad(format!("an ensemble of {} policies keeps no critics", self.members.len())));
        }
        if ck.meta.critics == 0 || !ck.meta.parts.iter().any(|p| p == "critic") {
            return Err(bad(format!("holds no critic (algorithm {}, parts {:?})", ck.meta.algorithm, ck.meta.parts)));
        }
        let device = self.norm_device();
        let mut critic = Part::build(device, |p| Ok(CriticEnsemble::new(p, &self.meta.net, ck.meta.critics)))?;
        ck.load_part("critic", &mut critic.vs)?;
        critic.vs.freeze();
        self.critic = Some(critic);
        Ok(())
    }

    /// Whether [`Self::load_critic`] has loaded the critics.
    pub fn has_critic(&self) -> bool {
        self.critic.is_some()
    }

    /// The critics' value of each candidate action in `actions` `[B, C, 3]` for the
    /// states of `obs` (batch `B`): the minimum over the critic ensemble, `[B, C]`, as
    /// the CQL target uses it. An error unless the critics are loaded.
    pub fn q_values(&self, obs: &Obs, actions: &Tensor) -> Result<Tensor, NetError> {
        obs.check(self.k(), self.l())?;
        let critic =
            self.critic.as_ref().ok_or_else(|| NetError::Input("no critic loaded (Policy::load_critic)".to_owned()))?;
        Ok(tch::no_grad(|| {
            let f = self.norm.apply(obs);
            let (encoder, _) = &self.members[0];
            let z = encoder.net.forward(&f);
            let state = f.state(&z, &self.meta.net.pose_scales_m);
            CriticEnsemble::min_over_members(&critic.net.forward(&state, actions))
        }))
    }

    fn norm_device(&self) -> Device {
        self.members.first().map_or(Device::Cpu, |(e, _)| e.vs.device())
    }

    /// Members of the ensemble (1: a single policy).
    pub fn members(&self) -> usize {
        self.members.len()
    }

    /// Member `k`'s encoder and policy head.
    pub fn member(&self, k: usize) -> Option<(&Encoder, &Actor)> {
        self.members.get(k).map(|(e, a)| (&e.net, &a.net))
    }

    /// Scans per state.
    pub fn k(&self) -> usize {
        self.meta.net.k
    }

    /// Beams per scan.
    pub fn l(&self) -> usize {
        self.meta.net.l
    }

    /// The policy head kind.
    pub fn head(&self) -> PolicyHead {
        self.meta.policy
    }

    /// The normalised network inputs of `obs` (what the encoder sees).
    pub fn features(&self, obs: &Obs) -> Result<crate::Features, NetError> {
        obs.check(self.k(), self.l())?;
        Ok(tch::no_grad(|| self.norm.apply(obs)))
    }

    /// The continuous action `pi(s)` in `[-1, 1]^3`, `[B, 3]` (the Gaussian head acts
    /// with its mean; an ensemble as its `combine` says: the mean of its members'
    /// actions, or their mean over the members in the voted gear).
    pub fn act(&self, obs: &Obs) -> Result<Tensor, NetError> {
        obs.check(self.k(), self.l())?;
        Ok(tch::no_grad(|| {
            let f = self.norm.apply(obs);
            let mut actions: Vec<Tensor> = self
                .members
                .iter()
                .map(|(encoder, actor)| {
                    let z = encoder.net.forward(&f);
                    actor.net.act(&f.state(&z, &self.meta.net.pose_scales_m))
                })
                .collect();
            let n = actions.len();
            match self.meta.combine {
                // A single policy acts as it is (no averaging arithmetic).
                _ if n <= 1 => actions.pop().unwrap_or_else(|| obs.pose.zeros_like()),
                // The mean as a running sum, in member order (as before the combinations).
                EnsembleCombine::Mean => {
                    actions.iter().skip(1).fold(actions[0].shallow_clone(), |a, b| a + b) / n as f64
                }
                EnsembleCombine::GearVote => gear_vote(&Tensor::stack(&actions, 0)),
            }
        }))
    }

    /// The executed action `Pi(pi(s))`: `(grid index [B] i64, grid action [B, 3])`.
    pub fn act_grid(&self, obs: &Obs) -> Result<(Tensor, Tensor), NetError> {
        let a = self.act(obs)?;
        Ok(self.grid.project(&a))
    }
}

/// [`EnsembleCombine::GearVote`] on the members' actions `[n, B, 3]`: the gear is the sign
/// of the mean gear output (forward at >= 0, as the grid's gear), and every dimension the
/// mean over the members whose gear output has that sign. At least one member does (the
/// mean of values all of the other sign has that sign too), so no division by zero.
pub fn gear_vote(actions: &Tensor) -> Tensor {
    let gear = actions.select(2, 2); // [n, B]
    let forward = gear.mean_dim(0, false, Kind::Float).ge(0.0); // [B]
    let agree = gear.ge(0.0).eq_tensor(&forward.unsqueeze(0)).to_kind(Kind::Float); // [n, B]
    let count = agree.sum_dim_intlist(0, false, Kind::Float).unsqueeze(-1); // [B, 1]
    (actions * agree.unsqueeze(-1)).sum_dim_intlist(0, false, Kind::Float) / count
}
