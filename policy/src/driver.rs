//! [`PolicyDriver`]: a checkpoint's policy driving the EV, one grid action per tick.
//!
//! The policy sees the state exactly as the data set builder (`seg-train dataset`,
//! `trainer/src/dataset/build.rs`) builds it for training:
//!
//! - `D_t`: the last `K` scans of the EV, oldest first, padded at the episode start by
//!   repeating the first scan ([`seg_lidar::ObservationBuilder`]); the scans are the
//!   lidar node's (in the graph) or [`seg_eval::scene::scan_env`]'s (in-process), which
//!   are the same;
//! - `p_t`: [`seg_lidar::observation::target_in_ev_frame`] of the EV state and the
//!   episode's target (slot centre, nose-in heading, `Env::ev_target`);
//! - `m_t`: `(v, dv/dt, steering angle)` of the EV state.
//!
//! The executed action is a grid action made from the policy's continuous action
//! `pi(s)` by the checkpoint's [`Executor`] ([`seg_nets::CheckpointMeta::executor`],
//! overridable with [`PolicyDriver::set_executor`]): `nearest` is the paper's `Pi(pi(s))`
//! tick by tick; `error-diffusion` carries each tick's rounding error into the next, so
//! that the executed atoms average to `pi(s)` (a steering of a quarter of an atom is
//! not rounded away).
//!
//! With [`PolicyDriver::set_shield`] the lidar [`Shield`] checks each grid action
//! before it is executed and turns it into full braking where its stopping path meets
//! the scan (off by default; `seg-policy eval --shield`).

use crate::shield::{Shield, ShieldConfig};
use crate::timing::InferenceTimes;
use anyhow::Context;
use seg_lidar::{LidarConfig, Observation, ObservationBuilder, ObservationConfig, Scan};
use seg_nets::{Obs, Policy};
use seg_world::{Action, Executor, Pose2, Quantizer, VehicleParams, VehicleState};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Tensor};

/// File name of the final checkpoint in a training run folder (`seg-train fit --out DIR`).
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";

/// `DIR` (a training run: `DIR/checkpoint.safetensors`) or a checkpoint file; a clear
/// error when neither exists.
pub fn resolve_checkpoint(path: &Path) -> anyhow::Result<PathBuf> {
    if path.is_dir() {
        let file = path.join(CHECKPOINT_FILE);
        anyhow::ensure!(
            file.is_file(),
            "checkpoint folder {} has no {CHECKPOINT_FILE} (is it a finished `seg-train fit` run?)",
            path.display()
        );
        return Ok(file);
    }
    anyhow::ensure!(path.is_file(), "checkpoint {} does not exist", path.display());
    Ok(path.to_path_buf())
}

/// Libtorch runs single-threaded in the policy: batch-1 inference gains nothing from
/// more threads, the evaluation runs episodes on threads of its own, and one thread
/// gives the same floating-point results in every process.
pub fn single_threaded_torch() {
    tch::set_num_threads(1);
}

/// One grid action of the policy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolicyAction {
    /// Grid index of the action.
    pub index: u16,
    /// The grid action (executed).
    pub action: Action,
    /// The policy's continuous action `pi(s)` it was made from.
    pub continuous: Action,
}

/// Critic-guided action choice (off by default; not the paper's method): each tick the
/// trained critics score the grid actions within `radius` atoms of the executed one in
/// acceleration and steering (same gear), and the best is executed when its value beats
/// the policy's own by more than `margin`. A test-time use of the offline critics, as
/// `BCQ` and `EMaQ` choose among candidate actions by their Q; the candidates stay next to
/// the policy's action, where the conservative critics have seen data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QSelectConfig {
    /// Atoms either side in acceleration and steering (1: the 3 x 3 neighbourhood).
    pub radius: u16,
    /// How much higher a neighbour's value must be, in the critics' units.
    pub margin: f64,
}

impl Default for QSelectConfig {
    fn default() -> Self {
        Self { radius: 1, margin: 0.0 }
    }
}

/// The policy of a checkpoint with the observation state of the current episode.
#[derive(Debug)]
pub struct PolicyDriver {
    policy: Policy,
    path: PathBuf,
    builder: ObservationBuilder,
    vehicle: VehicleParams,
    target: Option<Pose2>,
    obs: Observation,
    times: InferenceTimes,
    quantizer: Quantizer,
    shield: Option<Shield>,
    q_select: Option<QSelectConfig>,
    /// Ticks of this episode on which the critics' choice replaced the policy's action.
    q_overrides: u32,
}

impl PolicyDriver {
    /// Loads the checkpoint at `path` (a file or a run folder) for the default lidar
    /// (`L` beams, which the checkpoint must match) and stacks as many scans per state
    /// as the checkpoint was trained on (its `K`: the data set's, `seg-train dataset
    /// --set k=N`). The driver builds the stack itself from one scan per tick, so any
    /// `K >= 2` runs in-process and in the graph alike.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        Self::load_with(path, None, &LidarConfig::default(), VehicleParams::default())
    }

    /// [`Self::load`] for a given observation shape (the checkpoint must have its `K`),
    /// lidar and EV.
    pub fn load_for(
        path: &Path,
        obs: &ObservationConfig,
        lidar: &LidarConfig,
        vehicle: VehicleParams,
    ) -> anyhow::Result<Self> {
        Self::load_with(path, Some(obs.k), lidar, vehicle)
    }

    /// Reads the checkpoint once; `k`: the `K` it must have (`None`: its own).
    fn load_with(path: &Path, k: Option<usize>, lidar: &LidarConfig, vehicle: VehicleParams) -> anyhow::Result<Self> {
        let file = resolve_checkpoint(path)?;
        let context = || format!("loading the policy checkpoint {}", file.display());
        let ck = seg_nets::Checkpoint::read(&file).with_context(context)?;
        let k = k.unwrap_or(ck.meta.net.k);
        seg_nets::checkpoint::expect_shape(&ck.meta, &file, k, lidar.beams).with_context(context)?;
        let policy = Policy::from_checkpoint(&ck, Device::Cpu).with_context(context)?;
        let obs = ObservationConfig { k, motion_compensate: ck.meta.net.motion_compensate };
        let builder = ObservationBuilder::new(&obs, lidar).context("observation settings")?;
        let quantizer = Quantizer::new(policy.meta.executor);
        Ok(Self {
            quantizer,
            policy,
            path: file,
            builder,
            vehicle,
            target: None,
            obs: Observation::default(),
            times: InferenceTimes::default(),
            shield: None,
            q_select: None,
            q_overrides: 0,
        })
    }

    /// The checkpoint file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The checkpoint's training algorithm (`cql`, `sac`, ...): the method's name in
    /// the tables.
    pub fn algorithm(&self) -> &str {
        &self.policy.meta.algorithm
    }

    /// The loaded policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// Starts an episode with this target (car-centre pose in the slot): the next tick
    /// pads the scan stack, and nothing is carried over by the executor.
    pub fn start_episode(&mut self, target: Pose2) {
        self.builder.reset();
        self.quantizer.reset();
        if let Some(shield) = &mut self.shield {
            shield.start_episode();
        }
        self.q_overrides = 0;
        self.target = Some(target);
    }

    /// How the continuous actions become grid actions (default: the checkpoint's).
    pub fn executor(&self) -> Executor {
        self.quantizer.executor()
    }

    /// Executes with `executor` from the next episode on (e.g. `seg-policy eval
    /// --executor`).
    pub fn set_executor(&mut self, executor: Executor) {
        self.quantizer = Quantizer::new(executor);
    }

    /// Puts the lidar [`Shield`] between the policy and the car (`None`: off, the
    /// default): an action whose stopping path meets the scan becomes full braking.
    pub fn set_shield(&mut self, shield: Option<ShieldConfig>) {
        self.shield = shield.map(|cfg| Shield::new(cfg, self.vehicle.clone()));
    }

    /// Turns the critic-guided choice on ([`QSelectConfig`]) or off (`None`, the
    /// default); loads the checkpoint's critics the first time. An error for a
    /// checkpoint without critics (an ensemble, BC).
    pub fn set_q_select(&mut self, cfg: Option<QSelectConfig>) -> anyhow::Result<()> {
        if cfg.is_some() && !self.policy.has_critic() {
            let ck = seg_nets::Checkpoint::read(&self.path)
                .with_context(|| format!("reading the critics of {}", self.path.display()))?;
            self.policy
                .load_critic(&ck)
                .with_context(|| format!("--q-select needs the checkpoint's critics: {}", self.path.display()))?;
        }
        self.q_select = cfg;
        Ok(())
    }

    /// Ticks of the current episode on which the critics' choice was executed instead
    /// of the policy's action ([`Self::set_q_select`]).
    pub fn q_overrides(&self) -> u32 {
        self.q_overrides
    }

    /// The shield, where one is on.
    pub fn shield(&self) -> Option<&Shield> {
        self.shield.as_ref()
    }

    /// The observation of the last tick.
    pub fn observation(&self) -> &Observation {
        &self.obs
    }

    /// Per-tick inference times so far (observation + network + projection).
    pub fn times(&self) -> &InferenceTimes {
        &self.times
    }

    /// Starts the episode of a START event's scenario, as the node does: its target is
    /// `Env::ev_target` of that scenario in the default world.
    pub fn start_episode_msg(&mut self, scenario: &seg_msgs::Scenario) -> anyhow::Result<()> {
        let sc = seg_convert::scenario_from_msg(scenario).context("the START event's scenario")?;
        let env = seg_world::Env::with_scenario(seg_world::EnvConfig::default(), &sc)
            .context("the START event's scenario")?;
        self.start_episode(env.ev_target());
        Ok(())
    }

    /// One tick from the messages the node receives (`ego/scan`, `ego/state`), converted
    /// as the node converts them; then [`Self::act`].
    pub fn act_msg(
        &mut self,
        scan: &seg_msgs::LaserScan,
        state: &seg_msgs::VehicleState,
    ) -> anyhow::Result<PolicyAction> {
        self.act(&Scan::from_msg(scan), &seg_convert::vehicle_state_from_msg(state))
    }

    /// One tick: the EV's scan and state (before the step) -> the grid action.
    pub fn act(&mut self, scan: &Scan, ego: &VehicleState) -> anyhow::Result<PolicyAction> {
        let started = Instant::now();
        let target = self.target.context("PolicyDriver::act before start_episode (no target)")?;
        self.builder.push_into(scan, ego, &self.vehicle, &target, &mut self.obs).context("building the observation")?;
        let continuous = continuous_action(&self.policy, &self.obs)?;
        // The grid's own atoms (f64), as the expert's grid actions are: exactly the values
        // the data set's actions take.
        let grid = &self.policy.meta.net.grid;
        let (mut index, mut action) = self.quantizer.project(grid, continuous);
        if let Some(q) = self.q_select {
            // As the shield's braking, the critics' choice is not diffused into later
            // ticks: the executor keeps the error of the policy's own action.
            let (i, a) = q_choose(&self.policy, &self.obs, grid, index, action, q)?;
            if i != index {
                self.q_overrides += 1;
                (index, action) = (i, a);
            }
        }
        if let Some(shield) = &mut self.shield {
            // The executor keeps its own carried error: the shield's braking is not the
            // policy's action and is not diffused into later ticks.
            (index, action) = shield.filter(grid, scan, ego, index, action);
        }
        self.times.record(started.elapsed());
        Ok(PolicyAction { index, action, continuous })
    }
}

/// The grid action [`QSelectConfig`] picks for `obs` around the executed `(index,
/// action)`: the neighbour the critics value highest, if it beats `index` by more than
/// the margin, else `(index, action)` itself.
pub fn q_choose(
    policy: &Policy,
    obs: &Observation,
    grid: &seg_world::ActionGrid,
    index: u16,
    action: Action,
    cfg: QSelectConfig,
) -> anyhow::Result<(u16, Action)> {
    let Some(at) = grid.atoms(index) else { return Ok((index, action)) };
    let r = i32::from(cfg.radius);
    let mut cands: Vec<(u16, Action)> = Vec::new();
    for da in -r..=r {
        for ds in -r..=r {
            let (ja, js) = (i32::from(at[0]) + da, i32::from(at[1]) + ds);
            if !(0..i32::from(grid.n[0])).contains(&ja) || !(0..i32::from(grid.n[1])).contains(&js) {
                continue;
            }
            let i = grid.index_of([ja as u16, js as u16, at[2]]);
            if let Some(act) = grid.action(i) {
                cands.push((i, act));
            }
        }
    }
    let flat: Vec<f32> = cands.iter().flat_map(|(_, c)| c.to_array().map(|v| v as f32)).collect();
    let t = Tensor::from_slice(&flat).reshape([1, cands.len() as i64, 3]);
    let q = policy.q_values(&obs_tensors(obs), &t)?;
    let q = Vec::<f32>::try_from(q.reshape([-1])).context("reading the critics' values")?;
    let own = cands.iter().position(|(i, _)| *i == index).map(|k| q[k]);
    let best = (0..cands.len()).max_by(|&x, &y| q[x].total_cmp(&q[y]));
    Ok(match (own, best) {
        (Some(own), Some(b)) if f64::from(q[b]) > f64::from(own) + cfg.margin => cands[b],
        _ => (index, action),
    })
}

/// The observation as the network's batch of one (the tensors the trainer builds from
/// the data set's rows for the same tick).
pub fn obs_tensors(o: &Observation) -> Obs {
    let (k, l) = (o.k as i64, o.beams as i64);
    Obs {
        scans_m: Tensor::from_slice(&o.scans).reshape([1, k, l]),
        pose: Tensor::from_slice(&o.target_pose).reshape([1, 3]),
        motion: Tensor::from_slice(&o.ego_motion).reshape([1, o.ego_motion.len() as i64]),
    }
}

/// `pi(s)` of one observation, in `[-1, 1]^3`.
pub fn continuous_action(policy: &Policy, o: &Observation) -> anyhow::Result<Action> {
    let a = policy.act(&obs_tensors(o))?;
    let v = Vec::<f32>::try_from(a.reshape([-1])).context("reading the policy's action")?;
    anyhow::ensure!(v.len() == 3, "the policy gave {} action values, expected 3", v.len());
    Ok(Action::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
}
