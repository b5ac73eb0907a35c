//! The expert node (`seg-expert node --agent ego|ov`): drives one car of the graph with
//! an [`ExpertDriver`], answering every state of its car with `{agent}/expert` then
//! `{agent}/cmd` for the same tick (protocol: `nodes/node/README.md`). With `drives =
//! false` it answers only `{agent}/expert`: it labels the ticks of a car another node
//! drives (DAgger's collection, `launch/collect-dagger.toml`).
//!
//! Its inputs are bit-identical to the in-process rollout's (`seg_sim::rollout`): the
//! world is rebuilt from the START event's scenario with the shared default
//! `EnvConfig`; the driver is built by [`ExpertPair::new`] with the rollout's noise
//! seed; the [`DriverInput`] of tick `k` holds the car's own state,
//! the other car's state and footprint of tick `k`, and the other car's parked flag from
//! the `status` of tick `k - 1` (false at tick 0), as `ev_input`/`ov_input` read them
//! from the Env (`ExpertPair::inputs`).

use seg_expert::HoldNoise;
use seg_expert::driver::{DriverInput, ExpertConfig, ExpertDriver, OtherVehicle};
use seg_expert::episode::ExpertPair;
use seg_msgs::topics::suffix;
use seg_msgs::{ControlCommand, EpisodeEvent, ExpertAction, Header, StepStatus, Time, VehicleState};
use seg_node::convert::{expert_action_to_msg, expert_command_to_msg, vehicle_state_from_msg};
use seg_node::reactive::env_of;
use seg_node::{Answer, InputId, Node, NodeError, Publisher, Reactive, Reactor, Stamped, Tick, Want};
use seg_world::{Agent, Env, EnvConfig};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The expert node's params.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertNodeParams {
    /// Behaviour noise of the EV's expert: probability per tick of a uniform random grid
    /// action (paper eq. 3). The OV's expert always runs without noise; a non-zero value
    /// for `--agent ov` is an error.
    pub epsilon: f64,
    /// How long to wait for the other car's state and the previous status of a tick.
    pub input_timeout_s: f64,
    /// Liveliness role; default `ego_expert` / `ov_expert`.
    pub role: Option<String>,
    /// Publish `{agent}/cmd` (drive the car). `false` (the EV's expert, no noise): only
    /// label it, `{agent}/expert` on every state, while another node drives (the policy
    /// in `launch/collect-dagger.toml`, whose ticks the expert labels for the data set),
    /// replanning from the moving car ([`ExpertConfig::labeller`]).
    pub drives: bool,
    /// Bursts of a held action on top of `epsilon` (the EV's only; not the paper's
    /// noise): probability per tick that one starts ([`HoldNoise`]). 0: none.
    pub hold_rate: f64,
    /// Ticks of such a burst, its first included (needed when `hold_rate` > 0).
    pub hold_ticks: u32,
    /// Overrides of the EV expert's settings ([`ExpertConfig`]'s keys, nested as in TOML:
    /// `--set 'ego_expert.config={ tracker = { profile = { decel_mps2 = 0.8 } } }'` to
    /// seg-launch, whose graph file declares `config = {}`), applied to the driving
    /// expert or the labeller; unknown keys and bad values are refused at start. Empty:
    /// the defaults. The OV's expert is part of the scene and refuses them.
    #[serde(skip_serializing_if = "toml::Table::is_empty")]
    pub config: toml::Table,
}

impl Default for ExpertNodeParams {
    fn default() -> Self {
        ExpertNodeParams {
            epsilon: 0.0,
            input_timeout_s: 10.0,
            role: None,
            drives: true,
            hold_rate: 0.0,
            hold_ticks: 0,
            config: toml::Table::new(),
        }
    }
}

impl ExpertNodeParams {
    /// The hold noise these params ask for (`None` when `hold_rate` is 0).
    pub fn hold_noise(&self) -> Option<HoldNoise> {
        (self.hold_rate != 0.0).then_some(HoldNoise { rate: self.hold_rate, ticks: self.hold_ticks })
    }
}

/// [`ExpertPair::driver_with`] with the node's error: the expert of `agent` configured by
/// `cfg` (the EV's noise, or [`ExpertConfig::labeller`] for an expert that only labels).
pub fn driver_for(agent: Agent, env: &Env, cfg: &ExpertConfig) -> Result<Option<ExpertDriver>, NodeError> {
    ExpertPair::driver_with(agent, env, cfg)
        .map_err(|e| NodeError::Driver { context: format!("building the {agent:?} expert"), message: e.to_string() })
}

/// The EV expert's configuration of `params`: behaviour noise `epsilon`, or with `drives
/// = false` the labeller ([`ExpertConfig::labeller`]); then the `config` overrides.
pub fn expert_config(params: &ExpertNodeParams) -> Result<ExpertConfig, NodeError> {
    let base = if params.drives {
        ExpertConfig { epsilon: params.epsilon, hold_noise: params.hold_noise(), ..ExpertConfig::default() }
    } else {
        ExpertConfig::labeller()
    };
    base.with_overrides(&params.config).map_err(|e| NodeError::Invalid(format!("config: {e}")))
}

/// One episode of the node's logic, without its transport: the world and the driver
/// built from the START event, and the answer to each state of the node's car. [`run`]
/// wraps it in the lock-step loop; tests feed it recorded inputs.
#[derive(Debug)]
pub struct ExpertEpisode {
    agent: Agent,
    number: u32,
    env: Env,
    driver: Option<ExpertDriver>,
    plans_seen: usize,
}

impl ExpertEpisode {
    /// The episode of the START event `ev`, for the expert of `agent` configured by `cfg`
    /// ([`expert_config`]; its noise seed from the episode's scenario, as in the rollout).
    pub fn start(agent: Agent, ev: &EpisodeEvent, cfg: &ExpertConfig) -> Result<Self, NodeError> {
        let env = env_of(ev)?;
        let driver = driver_for(agent, &env, cfg)?;
        Ok(Self { agent, number: ev.episode, env, driver, plans_seen: 0 })
    }

    /// Whether the episode has another car (whose state each tick needs).
    pub fn has_other(&self) -> bool {
        self.env.ov().is_some()
    }

    /// The driver input of `state`'s tick: the other car's state of the same tick
    /// (`None` without one) and its parked flag from the previous tick's status.
    pub fn input(&self, state: &VehicleState, other: Option<&VehicleState>, other_parked: bool) -> DriverInput {
        let other = other.map(|o| {
            let s = vehicle_state_from_msg(o);
            OtherVehicle { state: s, footprint: self.env.config().vehicle.footprint(&s.pose), parked: other_parked }
        });
        DriverInput {
            tick: state.tick,
            time_s: f64::from(state.tick) * self.env.config().dt_s,
            own: vehicle_state_from_msg(state),
            other,
        }
    }

    /// The answer to `state`: `{agent}/expert` (with the path when it changed) and
    /// `{agent}/cmd`, stamped with the state's stamp; `None` when the episode has no car
    /// for this expert to drive.
    pub fn answer(&mut self, state: &VehicleState, input: &DriverInput) -> Option<(ExpertAction, ControlCommand)> {
        let driver = self.driver.as_mut()?;
        let wire = match self.agent {
            Agent::Ego => ControlCommand::AGENT_EGO,
            Agent::Ov => ControlCommand::AGENT_OV,
        };
        let out = driver.act(input);
        let plans = driver.replans() as usize + usize::from(driver.path().is_some());
        let new_plan = plans > self.plans_seen;
        self.plans_seen = plans;
        let header = Header::new(state.stamp(), "map");
        // The path travels only when it changes (the last one sent is being tracked).
        let path = driver.path().filter(|_| new_plan);
        let expert = expert_action_to_msg(&out, path, header.clone(), state.episode, state.tick, wire);
        Some((expert, expert_command_to_msg(&out, header, state.episode, state.tick, wire)))
    }
}

/// What the node did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExpertNodeStats {
    /// Commands published.
    pub commands: u64,
    /// Labels published without a command (`drives = false`).
    pub labels: u64,
    /// States skipped (no episode for them, or an input missing).
    pub skipped: u64,
}

/// One of the node's other inputs: the status of the previous tick (the other car's
/// parked flag) or the other car's state of this tick.
enum ExpertInput {
    Status(StepStatus),
    Other(VehicleState),
}

/// The node's tick handler: each state of its car answered with `{agent}/expert` (and
/// `{agent}/cmd` when it drives).
struct ExpertHandler {
    agent: Agent,
    cfg: ExpertConfig,
    drives: bool,
    dt_nanos: i64,
    status: InputId,
    other: InputId,
    cmd: Publisher<ControlCommand>,
    expert: Publisher<ExpertAction>,
    commands: u64,
    labels: u64,
}

impl Reactive for ExpertHandler {
    type Episode = ExpertEpisode;
    type Input = ExpertInput;

    fn on_start(&mut self, ev: &EpisodeEvent) -> Result<ExpertEpisode, NodeError> {
        ExpertEpisode::start(self.agent, ev, &self.cfg)
    }

    /// The previous tick's status (from tick 1 on) and, in an episode with another car,
    /// its state of this tick.
    fn wants(&self, ep: &ExpertEpisode, state: &VehicleState) -> Vec<Want> {
        let stamp = state.stamp();
        let mut wants = Vec::with_capacity(2);
        if state.tick > 0 {
            wants.push(Want { input: self.status, stamp: Time::from_nanos(stamp.as_nanos() - self.dt_nanos) });
        }
        if ep.has_other() {
            wants.push(Want { input: self.other, stamp });
        }
        wants
    }

    fn on_tick(&mut self, ep: &mut ExpertEpisode, tick: Tick<ExpertInput>) -> Result<Answer, NodeError> {
        let state = tick.state;
        let (mut other, mut other_parked) = (None, false);
        for input in tick.inputs {
            match input {
                ExpertInput::Status(s) => {
                    other_parked = if state.agent == VehicleState::AGENT_EGO { s.ov_parked } else { s.ev_parked };
                }
                ExpertInput::Other(o) => other = Some(o),
            }
        }
        let input = ep.input(&state, other.as_ref(), other_parked);
        let Some((expert, cmd)) = ep.answer(&state, &input) else {
            tracing::warn!("episode {} has no {:?} to drive: state skipped", ep.number, self.agent);
            return Ok(Answer::Skipped);
        };
        self.expert.put(&expert)?;
        if self.drives {
            self.cmd.put(&cmd)?;
            self.commands += 1;
        } else {
            self.labels += 1;
        }
        Ok(Answer::Answered)
    }
}

/// Runs the expert node of `agent` until shutdown; closes `node` at the end.
pub fn run(agent: Agent, params: &ExpertNodeParams, mut node: Node) -> Result<ExpertNodeStats, NodeError> {
    let r = run_inner(agent, params, &mut node);
    node.close();
    r
}

/// Refuses params the node cannot run with, naming the field: epsilon outside [0, 1],
/// noise for the OV or for an expert that only labels, `config` overrides for the OV or
/// ones the expert refuses. Returns the EV expert's configuration they give
/// ([`expert_config`]).
pub fn validate(agent: Agent, params: &ExpertNodeParams) -> Result<ExpertConfig, NodeError> {
    if !(0.0..=1.0).contains(&params.epsilon) || (agent == Agent::Ov && params.epsilon != 0.0) {
        return Err(NodeError::Invalid(format!(
            "epsilon must be in [0, 1] (and 0 for the OV), got {} for {agent:?}",
            params.epsilon
        )));
    }
    if !params.drives && (params.epsilon != 0.0 || agent == Agent::Ov) {
        return Err(NodeError::Invalid(format!(
            "an expert that only labels (drives = false) is the EV's, without noise; got {agent:?}, epsilon {}",
            params.epsilon
        )));
    }
    if let Some(h) = params.hold_noise() {
        if agent == Agent::Ov || !params.drives {
            return Err(NodeError::Invalid(format!(
                "hold noise (hold_rate {}) is the driving EV expert's only; got {agent:?}, drives = {}",
                h.rate, params.drives
            )));
        }
        h.validate().map_err(|e| NodeError::Invalid(format!("hold_rate / hold_ticks: {e}")))?;
    }
    if agent == Agent::Ov && !params.config.is_empty() {
        return Err(NodeError::Invalid(format!(
            "config overrides ({}) are the EV expert's only: the OV is part of the scene",
            params.config
        )));
    }
    expert_config(params)
}

fn run_inner(agent: Agent, params: &ExpertNodeParams, node: &mut Node) -> Result<ExpertNodeStats, NodeError> {
    let cfg = validate(agent, params)?;
    let (own_state, other_state, cmd_topic, expert_topic) = match agent {
        Agent::Ego => (suffix::EGO_STATE, suffix::OV_STATE, suffix::EGO_CMD, suffix::EGO_EXPERT),
        Agent::Ov => (suffix::OV_STATE, suffix::EGO_STATE, suffix::OV_CMD, suffix::OV_EXPERT),
    };
    let timeout = Duration::from_secs_f64(params.input_timeout_s.max(0.0));
    let mut reactor = Reactor::new(node, own_state, timeout)?;
    let mut handler = ExpertHandler {
        agent,
        cfg,
        drives: params.drives,
        dt_nanos: (EnvConfig::default().dt_s * 1e9).round() as i64,
        status: reactor.input(node, suffix::STATUS, ExpertInput::Status)?,
        other: reactor.input(node, other_state, ExpertInput::Other)?,
        cmd: node.publisher(cmd_topic)?,
        expert: node.publisher(expert_topic)?,
        commands: 0,
        labels: 0,
    };
    node.announce()?;
    let r = reactor.run(&mut handler)?;
    let stats = ExpertNodeStats { commands: handler.commands, labels: handler.labels, skipped: r.skipped() };
    tracing::info!(
        "{agent:?} expert: {} commands and {} labels alone published, {} states skipped",
        stats.commands,
        stats.labels,
        stats.skipped
    );
    Ok(stats)
}

/// Which car an expert node drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AgentArg {
    /// The ego vehicle.
    Ego,
    /// The other vehicle.
    Ov,
}

/// `seg-expert node` command-line args.
#[derive(Debug, clap::Args)]
pub struct NodeArgs {
    /// The car to drive.
    #[arg(long, value_enum)]
    pub agent: AgentArg,
    #[command(flatten)]
    pub common: seg_node::CommonArgs,
}

/// Entry of `seg-expert node`: tracing, params, session, [`run`].
pub fn main(args: &NodeArgs) -> anyhow::Result<()> {
    let params: ExpertNodeParams = args.common.init()?;
    let (agent, default_role) = match args.agent {
        AgentArg::Ego => (Agent::Ego, "ego_expert"),
        AgentArg::Ov => (Agent::Ov, "ov_expert"),
    };
    let role = params.role.clone().unwrap_or_else(|| default_role.to_owned());
    let node = Node::open(&role, &args.common, seg_node::Shutdown::on_signals())?;
    run(agent, &params, node)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_noise_params_reach_the_ev_expert_and_are_refused_elsewhere() {
        let p = ExpertNodeParams { epsilon: 0.2, hold_rate: 0.03, hold_ticks: 8, ..ExpertNodeParams::default() };
        assert!(validate(Agent::Ego, &p).is_ok());
        assert_eq!(expert_config(&p).unwrap().hold_noise, Some(HoldNoise { rate: 0.03, ticks: 8 }));
        assert_eq!(expert_config(&ExpertNodeParams::default()).unwrap().hold_noise, None);
        let refused = |agent, p: ExpertNodeParams| validate(agent, &p).expect_err("refused").to_string();
        assert!(refused(Agent::Ov, ExpertNodeParams { epsilon: 0.0, ..p.clone() }).contains("hold noise"));
        assert!(
            refused(Agent::Ego, ExpertNodeParams { epsilon: 0.0, drives: false, ..p.clone() }).contains("hold noise")
        );
        assert!(refused(Agent::Ego, ExpertNodeParams { hold_ticks: 0, ..p.clone() }).contains("hold_ticks"));
        assert!(refused(Agent::Ego, ExpertNodeParams { hold_rate: 2.0, ..p }).contains("hold_rate"));
    }

    #[test]
    fn config_overrides_reach_the_ev_expert_and_bad_ones_are_refused_by_name() {
        let params = |text: &str| -> ExpertNodeParams { toml::from_str(text).expect("params") };
        let p = params("epsilon = 0.2\n[config.tracker.profile]\ndecel_mps2 = 0.8");
        assert!(validate(Agent::Ego, &p).is_ok());
        let cfg = expert_config(&p).unwrap();
        assert_eq!((cfg.epsilon, cfg.tracker.profile.decel_mps2), (0.2, 0.8));
        let labeller = expert_config(&ExpertNodeParams { drives: false, epsilon: 0.0, ..p.clone() }).unwrap();
        assert_eq!(labeller.tracker.profile.decel_mps2, 0.8);
        assert_eq!(labeller.max_replans, ExpertConfig::labeller().max_replans, "the labeller's own settings stay");
        let refused = |agent, p: &ExpertNodeParams| validate(agent, p).expect_err("refused").to_string();
        assert!(refused(Agent::Ov, &params("[config.tracker.profile]\ndecel_mps2 = 0.8")).contains("OV"));
        assert!(refused(Agent::Ego, &params("[config.tracker.profile]\ndecl_mps2 = 0.8")).contains("decl_mps2"));
        assert!(refused(Agent::Ego, &params("[config.planner]\nsafety_margin_m = -1.0")).contains("safety_margin_m"));
    }
}
