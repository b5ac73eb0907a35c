//! Training configuration: serde structs with defaults in code (the paper's values
//! where it gives them, else the algorithm's own paper's; see the README), loadable
//! from TOML and overridable with `--set key=value`.

use seg_nets::NetConfig;
use serde::{Deserialize, Serialize};

/// Errors of the configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A `--set` argument that is not `key=value`, or whose key cannot be set (the
    /// stack's one `--set` rule, `seg_common::params`).
    #[error(transparent)]
    Set(#[from] seg_common::params::ParamsError),
    /// The configuration does not deserialise (unknown key, wrong type).
    #[error("{source_name}: {message}")]
    Parse {
        /// Where the configuration came from (file name or `--set`).
        source_name: String,
        /// The parser's message (names the key and, for files, the line).
        message: String,
    },
    /// A value out of range.
    #[error("invalid configuration: {0}")]
    Invalid(String),
    /// Reading the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// What the BC loss imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BcTarget {
    /// The executed action `a_t` of the data set (the paper's eq. 4: `(s, a) ~ D`).
    Executed,
    /// The expert's action `a*_t` (noise-free labels).
    Expert,
    /// The expert's continuous proposal `a~_t` before the grid projection (noise-free
    /// and sub-atom: the expert steers finely by alternating atoms, whose mean is this).
    Proposal,
}

/// Stage 1: BC pretraining of the encoder and the action head `f` (paper §IV-C, §V-A).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Adam learning rate (paper: 1e-4).
    pub lr: f64,
    /// Adam weight decay, L2 (paper: 1e-5).
    pub weight_decay: f64,
    /// Labels of the BC loss.
    pub target: BcTarget,
    /// The form of the BC loss per transition.
    pub loss: BcLoss,
    /// Decay of an exponential moving average of stage 1's weights, per gradient step
    /// (`w_avg <- ema w_avg + (1 - ema) w`; 0: off). When on, stage 1's result (the
    /// `pretrain` checkpoint, its snapshots, and the start of stage 2) is the average.
    pub ema: f64,
    /// How the learning rate moves over stage 1 (the paper names none: constant).
    pub schedule: LrSchedule,
    /// The action head `f` of stage 1, which BC, CQL and TD3-BC carry on in stage 2
    /// (SAC and SAC-N keep their Gaussian head).
    pub head: ActionHead,
}

/// The form of the deterministic policy head (`bc.head`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionHead {
    /// `a = tanh(MLP(z ++ m))`, the regression head (the paper's form).
    #[default]
    Tanh,
    /// One softmax per dimension over the grid's atoms, trained on two-hot labels and
    /// acting with the mode-local mean (`seg_nets::PolicyHead::Categorical`); `bc.loss`
    /// does not apply (the loss is the cross-entropy).
    Categorical,
}

/// A learning-rate schedule over a stage's gradient steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    /// The configured rate throughout.
    #[default]
    Constant,
    /// Cosine decay from the configured rate at the first step to 0 after the last:
    /// `lr_t = lr (1 + cos(pi t / T)) / 2`.
    Cosine,
}

impl LrSchedule {
    /// The factor on the configured rate at step `t` of `total` (0-based).
    pub fn factor(self, t: u64, total: u64) -> f64 {
        match self {
            Self::Constant => 1.0,
            Self::Cosine if total == 0 => 1.0,
            Self::Cosine => 0.5 * (1.0 + (std::f64::consts::PI * t as f64 / total as f64).cos()),
        }
    }
}

/// The BC loss of one transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BcLoss {
    /// `||f(phi(s)) - a||_2`, the paper's eq. 4: every transition pulls with the same
    /// force, however far off.
    L2Norm,
    /// `||f(phi(s)) - a||_2^2`: a transition pulls in proportion to its error, so the
    /// rare large ones (a stop at a cusp, a gear change) weigh more.
    SquaredError,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            weight_decay: 1e-5,
            target: BcTarget::Executed,
            loss: BcLoss::L2Norm,
            ema: 0.0,
            schedule: LrSchedule::Constant,
            head: ActionHead::Tanh,
        }
    }
}

/// How stage 2 initialises the policy head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorInit {
    /// Fresh random weights (the paper carries over only the encoder).
    Fresh,
    /// A copy of the BC action head `f` (deterministic heads only).
    BcHead,
}

/// Stage 2 optimisers (paper §V-A, used for every algorithm so that they compare).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RlConfig {
    /// Actor learning rate (paper: 1e-4).
    pub actor_lr: f64,
    /// Critic learning rate (paper: 3e-4).
    pub critic_lr: f64,
    /// Encoder fine-tuning learning rate (paper: 1e-5).
    pub encoder_lr: f64,
    /// SAC temperature learning rate (SAC paper: 3e-4).
    pub alpha_lr: f64,
    /// Discount (paper: 0.95).
    pub gamma: f64,
    /// Polyak rate of the target networks, `theta' <- (1 - rho) theta' + rho theta`
    /// (not in the paper; 0.005 as in SAC, TD3, CQL).
    pub polyak: f64,
    /// Policy head initialisation of the RL methods (BC always continues the head).
    pub actor_init: ActorInit,
    /// Stage 2 steps during which only the critics learn (the actor, and for SAC its
    /// temperature, wait): an actor started from the stage 1 head is not pushed around
    /// by the gradients of untrained critics. `0`: off (the paper).
    pub actor_warmup_steps: u64,
    /// Decay of an exponential moving average of stage 2's encoder and actor, per step
    /// (as `bc.ema`; 0: off). When on, the checkpoints (final and per epoch) hold the
    /// average; the critics stay as trained.
    pub ema: f64,
}

impl Default for RlConfig {
    fn default() -> Self {
        Self {
            actor_lr: 1e-4,
            critic_lr: 3e-4,
            encoder_lr: 1e-5,
            alpha_lr: 3e-4,
            gamma: 0.95,
            polyak: 0.005,
            actor_init: ActorInit::Fresh,
            actor_warmup_steps: 0,
            ema: 0.0,
        }
    }
}

/// CQL (paper eq. 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CqlConfig {
    /// `alpha`: weight of the conservative term (paper: 1).
    pub alpha: f64,
    /// `tau`: temperature of the log-sum-exp (paper: 1).
    pub tau: f64,
    /// Candidates per state drawn uniformly from the grid.
    pub n_uniform: usize,
    /// Candidates per state from the current policy: `Pi(pi(s))` and
    /// `n_policy - 1` projections of `pi(s) + N(0, policy_noise^2)`.
    pub n_policy: usize,
    /// Spread of the perturbed policy candidates (one grid step is 0.2).
    pub policy_noise: f64,
    /// A BC term in the actor's loss, as TD3-BC's: `-lambda min_j Q_j(s, pi(s)) +
    /// mean (pi(s) - a)^2` with `lambda = bc_alpha / mean|Q|` and `a` the labels of
    /// `bc.target`. `0`: off, the actor maximises Q alone (the paper).
    pub bc_alpha: f64,
}

impl Default for CqlConfig {
    fn default() -> Self {
        Self { alpha: 1.0, tau: 1.0, n_uniform: 8, n_policy: 2, policy_noise: 0.2, bc_alpha: 0.0 }
    }
}

/// TD3-BC (Fujimoto & Gu 2021), values of that paper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3BcConfig {
    /// `alpha` of `lambda = alpha / mean|Q|` (2.5).
    pub alpha: f64,
    /// Target policy smoothing noise (0.2).
    pub policy_noise: f64,
    /// Its clip (0.5).
    pub noise_clip: f64,
    /// Actor and target updates every this many critic updates (2).
    pub policy_delay: usize,
}

impl Default for Td3BcConfig {
    fn default() -> Self {
        Self { alpha: 2.5, policy_noise: 0.2, noise_clip: 0.5, policy_delay: 2 }
    }
}

/// SAC (Haarnoja et al. 2018) and SAC-N (An et al. 2021).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Initial temperature (1, as the SAC-N reference code).
    pub init_alpha: f64,
    /// Entropy target; `None` means `-|A| = -3` (SAC paper).
    pub target_entropy: Option<f64>,
    /// Critics of SAC-N (paper: 20).
    pub n_critics_sac_n: usize,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self { init_alpha: 1.0, target_entropy: None, n_critics_sac_n: 20 }
    }
}

/// How training batches are drawn from the data set (every stage, every algorithm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingConfig {
    /// A standstill run (consecutive transitions of one episode whose state has
    /// `|v| < still_speed_mps`) longer than this many ticks is down-weighted so that the
    /// whole run weighs this many transitions. A 20 s wait for the other car is one
    /// decision repeated 200 times; sampled uniformly (the paper's), the waits of type
    /// iii outnumber the ticks where the expert sets off by about 70 to 1, and the
    /// learned policy does not leave its start. `0`: uniform sampling. On the 300-episode
    /// data set (`--pretrained` BC, lr 1e-3, 20 epochs) the BC action at tick 0 of type
    /// i (label 0.6) went from -0.73 (uniform) to -0.25 (0.25 m/s, 3 ticks).
    pub still_run_cap_ticks: usize,
    /// Speed below which a state counts as standing, m/s. 0.25, not the world's 0.05:
    /// the epsilon noise keeps nudging a waiting car to ~0.2 m/s, and 0.05 would cut
    /// every wait into short runs that the cap never reaches.
    pub still_speed_mps: f64,
    /// The standstill states whose expert action sets off (`a*_1 > 0`) are weighted up
    /// to at least this share of the standstill draws (class balancing of the one
    /// decision a standing car makes). `0`: off.
    pub setoff_share: f64,
    /// In a standstill run longer than [`Self::still_run_cap_ticks`], the states whose
    /// expert action sets off (`a*_1 > 0`: the release at the end of a wait) weigh this
    /// much each instead of the run's `cap / length` share. Capped, a 20 s hold's release
    /// weighs 1/70 of a transition while the set-off at an episode's start weighs about
    /// 1: the one decision that ends a long wait is nearly absent from the draws.
    /// `0`: off (every state of the run gets the share).
    pub release_weight: f64,
    /// Transitions whose target slot is nearer than this (the EV's `p_t`, metres) weigh
    /// [`Self::near_target_weight`] times as much: the manoeuvre into the slot is a
    /// small share of the ticks (the drive along the aisle dominates) and the one that
    /// needs precision. `0`: off.
    pub near_target_m: f64,
    /// The weight of those transitions (1: off).
    pub near_target_weight: f64,
    /// Transitions of the episodes whose expert switches gear (its proposal's `a3`
    /// changes sign: a multi-point manoeuvre, as into the row-end slots S16 and S17)
    /// weigh this many times as much (on top of the other weights; 1: off). On data
    /// of every slot they are a few per cent, and a policy trained on them drives the
    /// one-sweep entry of the other slots into S16 (docs/findings, 2026-12-22).
    pub cusp_episode_weight: f64,
    /// The stops far from the target (a standstill run that begins more than
    /// [`Self::hold_far_m`] from it, after the car has moved in its episode: the type
    /// iii wait at the hold pose) weigh this many times as much, their run and the
    /// [`Self::hold_lead_ticks`] transitions before it (the braking). 1: off. Measured
    /// (docs/findings, row 75): on the main job's data most such stops are the expert
    /// standing to plan afresh after the noise, not waits for the OV, and x5 on them
    /// teaches stopping without teaching the wait.
    pub hold_weight: f64,
    /// How far from the target a stop must begin to count as a hold, metres.
    pub hold_far_m: f64,
    /// Transitions before a hold's standstill run that [`Self::hold_weight`] also raises.
    pub hold_lead_ticks: usize,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        Self {
            still_run_cap_ticks: 3,
            still_speed_mps: 0.25,
            setoff_share: 0.0,
            release_weight: 0.0,
            near_target_m: 0.0,
            near_target_weight: 1.0,
            cusp_episode_weight: 1.0,
            hold_weight: 1.0,
            hold_far_m: 8.0,
            hold_lead_ticks: 20,
        }
    }
}

/// Everything `seg-train fit` uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of the torch generator (initialisation, noise, candidates) and the batch sampler.
    pub seed: u64,
    /// Intra-op threads of libtorch (0: libtorch's default, one per core).
    pub threads: usize,
    /// `cpu` or `cuda` (`cuda:N`).
    pub device: String,
    /// Mini-batch size (paper: 256).
    pub batch_size: usize,
    /// Which transitions batches are drawn from, and how often.
    pub sampling: SamplingConfig,
    /// Stage 1 epochs (paper: 20).
    pub epochs_bc: usize,
    /// Stage 2 epochs (paper: 80).
    pub epochs_rl: usize,
    /// Also write a checkpoint after every epoch: `pretrain-epoch-NNN` in stage 1,
    /// `epoch-NNN` in stage 2.
    pub checkpoint_every_epoch: bool,
    /// Network sizes (`k` and `l` are taken from the data set).
    pub net: NetConfig,
    /// Stage 1.
    pub bc: BcConfig,
    /// Stage 2 optimisers and targets.
    pub rl: RlConfig,
    /// CQL.
    pub cql: CqlConfig,
    /// TD3-BC.
    pub td3bc: Td3BcConfig,
    /// SAC and SAC-N.
    pub sac: SacConfig,
    /// How the policy's continuous actions become grid actions when it drives (stored
    /// in the checkpoint for `seg-policy`; training itself projects with `Pi` as the
    /// paper does): `nearest` (the paper's) or `error-diffusion`.
    pub executor: seg_world::Executor,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            threads: 0,
            device: "cpu".to_owned(),
            batch_size: 256,
            sampling: SamplingConfig::default(),
            epochs_bc: 20,
            epochs_rl: 80,
            checkpoint_every_epoch: false,
            net: NetConfig::default(),
            bc: BcConfig::default(),
            rl: RlConfig::default(),
            cql: CqlConfig::default(),
            td3bc: Td3BcConfig::default(),
            sac: SacConfig::default(),
            executor: seg_world::Executor::Nearest,
        }
    }
}

impl TrainConfig {
    /// Defaults, then the TOML text `base` (if any), then each `key=value` of `sets`
    /// (values parsed as TOML, else taken as strings).
    pub fn resolve(base: Option<(&str, &str)>, sets: &[String]) -> Result<Self, ConfigError> {
        let mut tree = toml::Value::try_from(Self::default())
            .map_err(|e| ConfigError::Invalid(format!("serialising defaults: {e}")))?;
        if let Some((name, text)) = base {
            let file: toml::Value = toml::from_str(text)
                .map_err(|e| ConfigError::Parse { source_name: name.to_owned(), message: e.to_string() })?;
            seg_common::params::merge(&mut tree, file);
            // Check the file alone first, so that an error names the file.
            let _: Self = tree.clone().try_into().map_err(|e: toml::de::Error| ConfigError::Parse {
                source_name: name.to_owned(),
                message: e.to_string(),
            })?;
        }
        for s in sets {
            // The one `--set` rule of the stack (seg_common::params).
            let toml::Value::Table(table) = &mut tree else {
                return Err(ConfigError::Invalid("the defaults are not a table".into()));
            };
            seg_common::params::apply_set(table, s)?;
            let _: Self = tree.clone().try_into().map_err(|e: toml::de::Error| ConfigError::Parse {
                source_name: format!("--set {s}"),
                message: e.to_string(),
            })?;
        }
        let cfg: Self = tree.try_into().map_err(|e: toml::de::Error| ConfigError::Parse {
            source_name: "config".into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Range checks.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if self.batch_size == 0 {
            return bad("batch_size must be > 0".into());
        }
        if !(0.0..1.0).contains(&self.rl.gamma) {
            return bad(format!("rl.gamma = {} must be in [0, 1)", self.rl.gamma));
        }
        if !(self.rl.polyak > 0.0 && self.rl.polyak <= 1.0) {
            return bad(format!("rl.polyak = {} must be in (0, 1]", self.rl.polyak));
        }
        if self.cql.tau <= 0.0 || self.cql.alpha < 0.0 {
            return bad("cql.tau must be > 0 and cql.alpha >= 0".into());
        }
        if self.cql.n_uniform + self.cql.n_policy == 0 {
            return bad("CQL needs at least one candidate (cql.n_uniform + cql.n_policy)".into());
        }
        if !(self.sampling.still_speed_mps.is_finite() && self.sampling.still_speed_mps >= 0.0) {
            return bad(format!("sampling.still_speed_mps = {} must be >= 0", self.sampling.still_speed_mps));
        }
        if !(self.sampling.release_weight >= 0.0 && self.sampling.release_weight.is_finite()) {
            return bad(format!("sampling.release_weight = {} must be finite and >= 0", self.sampling.release_weight));
        }
        if !(0.0..1.0).contains(&self.sampling.setoff_share) {
            return bad(format!("sampling.setoff_share = {} must be in [0, 1)", self.sampling.setoff_share));
        }
        let cusp = self.sampling.cusp_episode_weight;
        if !(cusp.is_finite() && cusp > 0.0) {
            return bad(format!("sampling.cusp_episode_weight = {cusp} must be finite and > 0"));
        }
        let hold = self.sampling.hold_weight;
        if !(hold.is_finite() && hold > 0.0) {
            return bad(format!("sampling.hold_weight = {hold} must be finite and > 0"));
        }
        if !(self.sampling.hold_far_m.is_finite() && self.sampling.hold_far_m >= 0.0) {
            return bad(format!("sampling.hold_far_m = {} must be >= 0", self.sampling.hold_far_m));
        }
        if !(0.0..1.0).contains(&self.bc.ema) {
            return bad(format!("bc.ema = {} must be in [0, 1)", self.bc.ema));
        }
        if !(0.0..1.0).contains(&self.rl.ema) {
            return bad(format!("rl.ema = {} must be in [0, 1)", self.rl.ema));
        }
        if self.td3bc.policy_delay == 0 {
            return bad("td3bc.policy_delay must be >= 1".into());
        }
        if self.sac.n_critics_sac_n == 0 || self.sac.init_alpha <= 0.0 {
            return bad("sac.n_critics_sac_n must be >= 1 and sac.init_alpha > 0".into());
        }
        Ok(())
    }

    /// The configuration as TOML text.
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string_pretty(self).map_err(|e| ConfigError::Invalid(format!("serialising: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_decays_from_the_rate_to_zero() {
        let c = LrSchedule::Cosine;
        assert_eq!(c.factor(0, 100), 1.0);
        assert!((c.factor(50, 100) - 0.5).abs() < 1e-12);
        assert!(c.factor(99, 100) < 1e-3 && c.factor(99, 100) > 0.0);
        assert!((1..100).all(|t| c.factor(t, 100) < c.factor(t - 1, 100)), "not decreasing");
        assert!((0..100).all(|t| LrSchedule::Constant.factor(t, 100) == 1.0));
        assert_eq!(c.factor(0, 0), 1.0);
        let cfg = TrainConfig::resolve(None, &["bc.schedule=cosine".to_owned()]).unwrap();
        assert_eq!((cfg.bc.schedule, TrainConfig::default().bc.schedule), (LrSchedule::Cosine, LrSchedule::Constant));
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = TrainConfig::default();
        assert_eq!((c.batch_size, c.epochs_bc, c.epochs_rl), (256, 20, 80));
        assert_eq!((c.bc.lr, c.bc.weight_decay), (1e-4, 1e-5));
        assert_eq!((c.rl.actor_lr, c.rl.critic_lr, c.rl.encoder_lr, c.rl.gamma), (1e-4, 3e-4, 1e-5, 0.95));
        assert_eq!((c.cql.alpha, c.cql.tau), (1.0, 1.0));
        assert_eq!(c.td3bc.alpha, 2.5);
        assert_eq!(c.sac.n_critics_sac_n, 20);
        c.validate().unwrap();
    }

    #[test]
    fn set_overrides_nested_keys_and_rejects_unknown_ones() {
        let c = TrainConfig::resolve(None, &["cql.alpha=0.5".into(), "net.d_model=32".into(), "device=cpu".into()])
            .unwrap();
        assert_eq!(c.cql.alpha, 0.5);
        assert_eq!(c.net.d_model, 32);
        let e = TrainConfig::resolve(None, &["cql.alhpa=0.5".into()]).unwrap_err().to_string();
        assert!(e.contains("alhpa"), "{e}");
        let e = TrainConfig::resolve(None, &["rl.gamma=1.5".into()]).unwrap_err().to_string();
        assert!(e.contains("gamma"), "{e}");
        let e = TrainConfig::resolve(None, &["novalue".into()]).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Set(seg_common::params::ParamsError::BadSet { arg, .. }) if arg == "--set novalue"),
            "{e:?}"
        );
        assert!(e.to_string().contains("key=value"), "{e}");
        let e = TrainConfig::resolve(None, &["cql.alpha.x=1".into()]).unwrap_err().to_string();
        assert!(e.contains("`alpha` is not a table"), "{e}");
    }

    #[test]
    fn file_errors_name_the_file() {
        let e = TrainConfig::resolve(Some(("my.toml", "[cql]\nalpah = 1\n")), &[]).unwrap_err().to_string();
        assert!(e.contains("my.toml") && e.contains("alpah"), "{e}");
        let c = TrainConfig::resolve(Some(("my.toml", "seed = 7\n[td3bc]\nalpha = 1.0\n")), &[]).unwrap();
        assert_eq!((c.seed, c.td3bc.alpha), (7, 1.0));
    }

    #[test]
    fn toml_round_trip() {
        let c = TrainConfig::default();
        let back = TrainConfig::resolve(Some(("x", &c.to_toml().unwrap())), &[]).unwrap();
        assert_eq!(back, c);
    }
}
