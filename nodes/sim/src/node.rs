//! The simulator node (`seg-sim node`): owns the world, runs the scenario list of its
//! params through the graph in lock-step (or free-running) mode, and publishes clock,
//! states, step status and episode events. The protocol is in `nodes/node/README.md`.
//!
//! Scenario seeds and the episode order come from [`crate::rollout::episode_specs`],
//! so the graph runs exactly the episodes `seg-sim rollout` runs with the same
//! `(task types, slots, episodes per cell, seed)`.

use crate::rollout::{EpisodeSpec, episode_specs};
use seg_msgs::topics::suffix;
use seg_msgs::{Clock, ControlCommand, EpisodeEvent, ExpertAction, Header, LaserScan, StepStatus, VehicleState};
use seg_node::convert::{
    action_from_cmd, episode_result_to_msg, scenario_to_msg, step_status_to_msg, vehicle_state_to_msg,
};
use seg_node::{Gather, Node, NodeError, Publisher, Subscriber, tick_stamp, wait_for_ack};
use seg_world::{Action, Agent, Env, EnvConfig, Gear, Scenario, TaskType};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// How the sim advances.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SimMode {
    /// Publish tick k, wait for every required answer of tick k, step.
    Lockstep,
    /// Step every `dt / realtime_rate` of wall time with the latest commands.
    Realtime,
}

/// The sim node's params (`--params FILE`, `--set key=value`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimParams {
    /// Task types to run (`"i"`, `"ii"`, `"iii"`).
    pub task_types: Vec<TaskType>,
    /// The EV's target slots.
    pub slots: Vec<u8>,
    /// Episodes per (task type, slot) cell.
    pub episodes_per_cell: u32,
    /// Base seed (as `seg-sim rollout --seed`).
    pub seed: u64,
    /// `lockstep` or `realtime`.
    pub mode: SimMode,
    /// Lock-step: how long to wait for one tick's answers.
    pub tick_timeout_s: f64,
    /// How long to wait for the required participants' liveliness before episode 0.
    pub ready_timeout_s: f64,
    /// How long to wait for the recorder's acknowledgement of the last episode.
    pub ack_timeout_s: f64,
    /// Realtime: sim seconds per wall second.
    pub realtime_rate: f64,
    /// Role of the node that answers `ego/scan` (`""`: no lidar in the graph).
    pub lidar: String,
    /// Role of the EV's driver (answers `ego/cmd`).
    pub ego_driver: String,
    /// Role of the OV's driver (answers `ov/cmd` in episodes with an OV).
    pub ov_driver: String,
    /// Role of the recorder (`""`: none; no readiness or acknowledgement wait).
    pub recorder: String,
    /// Lock-step: also wait for `ego/expert` (an expert ego driver), which gives the
    /// unsafe-action reward term of `status`. Set false for a policy driver.
    pub wait_for_expert: bool,
    /// Role of the node that answers `ego/expert` when [`Self::wait_for_expert`]
    /// (`""`: the `ego_driver`). Another role than the driver's: an expert that labels
    /// the ticks another driver drives (`launch/collect-dagger.toml`).
    pub ego_expert: String,
    /// Further roles to wait for before episode 0 (a viewer, a test probe, ...).
    pub participants: Vec<String>,
    /// Write a JSON summary of every episode (outcome, ticks, final poses) here.
    pub summary_path: Option<PathBuf>,
    /// Lock-step: how many times one episode may restart after a tick timeout (0: the
    /// timeout ends the sim). On a timeout the sim ends the attempt with an END event of
    /// outcome `ABORTED`, waits (up to `ready_timeout_s`) until the node it waited for
    /// is alive again (respawned by the launcher), and runs the episode again from its
    /// START: the same scenario and seeds, so the same ticks as an undisturbed run; the
    /// aborted attempt's messages carry earlier stamps, and the data set builder drops
    /// them.
    pub episode_restarts: u32,
    /// Parallel worlds: this sim runs the episodes `e` of the list with `e % worlds ==
    /// world`, each numbered as in the whole list, so `worlds` sims with `world = 0 ..
    /// worlds - 1` share the list out, disjoint and deterministic. The launcher's
    /// `[graph] worlds` sets both. Default 0 of 1: the whole list.
    pub world: u32,
    /// See [`Self::world`].
    pub worlds: u32,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            task_types: TaskType::ALL.to_vec(),
            slots: vec![15, 16],
            episodes_per_cell: 1,
            seed: 1,
            mode: SimMode::Lockstep,
            tick_timeout_s: 30.0,
            ready_timeout_s: 60.0,
            ack_timeout_s: 30.0,
            realtime_rate: 1.0,
            lidar: "lidar".to_owned(),
            ego_driver: "ego_expert".to_owned(),
            ov_driver: "ov_expert".to_owned(),
            recorder: "recorder".to_owned(),
            wait_for_expert: true,
            ego_expert: String::new(),
            participants: Vec::new(),
            summary_path: None,
            episode_restarts: 0,
            world: 0,
            worlds: 1,
        }
    }
}

impl SimParams {
    /// The roles that must be alive before the first episode.
    pub fn required_roles(&self) -> Vec<String> {
        let any_ov = self.task_types.iter().any(|t| t.has_ov());
        let mut roles = vec![self.ego_driver.clone()];
        if self.wait_for_expert {
            roles.push(self.ego_expert_role().to_owned());
        }
        if any_ov {
            roles.push(self.ov_driver.clone());
        }
        roles.push(self.lidar.clone());
        roles.push(self.recorder.clone());
        roles.extend(self.participants.iter().cloned());
        roles.retain(|r| !r.is_empty());
        let mut seen = std::collections::BTreeSet::new();
        roles.retain(|r| seen.insert(r.clone()));
        roles
    }

    /// The role that answers `ego/expert`: [`Self::ego_expert`], or the EV's driver.
    pub fn ego_expert_role(&self) -> &str {
        if self.ego_expert.is_empty() { &self.ego_driver } else { &self.ego_expert }
    }

    fn check(&self) -> Result<(), NodeError> {
        let bad = |m: String| Err(NodeError::Invalid(format!("sim params: {m}")));
        if self.task_types.is_empty() || self.slots.is_empty() || self.episodes_per_cell == 0 {
            return bad("task_types, slots and episodes_per_cell must not be empty/zero".to_owned());
        }
        if self.ego_driver.is_empty() {
            return bad("ego_driver must name a role".to_owned());
        }
        if self.worlds == 0 || self.world >= self.worlds {
            return bad(format!("world must be in 0..worlds, got world {} of {}", self.world, self.worlds));
        }
        for (name, v) in [
            ("tick_timeout_s", self.tick_timeout_s),
            ("ready_timeout_s", self.ready_timeout_s),
            ("ack_timeout_s", self.ack_timeout_s),
            ("realtime_rate", self.realtime_rate),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        Ok(())
    }
}

pub use seg_eval::summary::{EpisodeSummary, RunSummary};

struct Io {
    clock: Publisher<Clock>,
    ego_state: Publisher<VehicleState>,
    ov_state: Publisher<VehicleState>,
    status: Publisher<StepStatus>,
    episode: Publisher<EpisodeEvent>,
    ego_cmd: Subscriber<ControlCommand>,
    ov_cmd: Subscriber<ControlCommand>,
    ego_expert: Subscriber<ExpertAction>,
    scan: Subscriber<LaserScan>,
}

/// Runs the sim node until its scenario list is done (or shutdown): declares its
/// topics, announces `node`'s role, waits for the participants, runs every episode,
/// waits for the recorder's acknowledgement, and closes the node.
pub fn run(params: &SimParams, mut node: Node) -> Result<RunSummary, NodeError> {
    let result = run_inner(params, &mut node);
    node.close();
    result
}

fn run_inner(params: &SimParams, node: &mut Node) -> Result<RunSummary, NodeError> {
    params.check()?;
    let env_cfg = EnvConfig::default();
    let dt_nanos = (env_cfg.dt_s * 1e9).round() as u64;
    let mut io = Io {
        clock: node.publisher(suffix::CLOCK)?,
        ego_state: node.publisher(suffix::EGO_STATE)?,
        ov_state: node.publisher(suffix::OV_STATE)?,
        status: node.publisher(suffix::STATUS)?,
        episode: node.publisher(suffix::EPISODE)?,
        ego_cmd: node.subscriber(suffix::EGO_CMD)?,
        ov_cmd: node.subscriber(suffix::OV_CMD)?,
        ego_expert: node.subscriber(suffix::EGO_EXPERT)?,
        scan: node.subscriber(suffix::EGO_SCAN)?,
    };
    // world/map: the current scenario as CDR.
    let current: Arc<Mutex<Option<Vec<u8>>>> = Arc::default();
    let cb_current = Arc::clone(&current);
    let _map = node.declare_queryable(suffix::WORLD_MAP, move || {
        cb_current.lock().unwrap_or_else(PoisonError::into_inner).clone().ok_or_else(|| "no episode running".to_owned())
    })?;
    node.announce()?;

    let roles = params.required_roles();
    tracing::info!(?roles, "waiting for participants");
    node.wait_for_roles(&roles, Duration::from_secs_f64(params.ready_timeout_s))?;
    tracing::info!("all participants up");

    let specs = episode_specs(&params.task_types, &params.slots, params.episodes_per_cell, params.seed);
    let started = Instant::now();
    let mut g: u64 = 0;
    let mut episodes = Vec::with_capacity(specs.len().div_ceil(params.worlds as usize));
    // This world's share of the list (every episode for one world).
    let mine = specs.iter().enumerate().filter(|(e, _)| *e % params.worlds as usize == params.world as usize);
    for (e, spec) in mine {
        if node.shutdown().is_triggered() {
            return Err(NodeError::Shutdown);
        }
        let e = u32::try_from(e).map_err(|_| NodeError::Invalid("too many episodes".to_owned()))?;
        let scenario =
            Scenario::generate(&env_cfg, spec.seed, spec.task_type, spec.slot).map_err(|source| NodeError::World {
                context: format!("scenario type {} slot S{} seed {}", spec.task_type, spec.slot, spec.seed),
                source,
            })?;
        let mut attempt = 0;
        let summary = loop {
            // A fresh Env per episode (and per attempt), as the in-process rollout does.
            let mut env = Env::with_scenario(env_cfg.clone(), &scenario)
                .map_err(|source| NodeError::World { context: format!("the world of episode {e}"), source })?;
            match run_episode(params, node, &mut io, &mut env, &current, spec, e, &mut g, dt_nanos) {
                Ok(summary) => break summary,
                Err(err) => {
                    let producer = match &err {
                        NodeError::Timeout { producer, .. } if attempt < params.episode_restarts => producer.clone(),
                        _ => return Err(err),
                    };
                    attempt += 1;
                    tracing::warn!(
                        "episode {e}: {err}; restarting the episode (restart {attempt} of {}) once `{producer}` is alive",
                        params.episode_restarts
                    );
                    restart_episode(params, node, &mut io, &env, e, &mut g, dt_nanos, &producer)?;
                }
            }
        };
        tracing::info!(
            "episode {e} type {} S{} seed {}: {} after {} ticks",
            spec.task_type,
            spec.slot,
            spec.seed,
            summary.outcome,
            summary.ticks
        );
        episodes.push(summary);
    }
    let wall_s = started.elapsed().as_secs_f64();
    if !params.recorder.is_empty()
        && let Some(last) = episodes.last()
    {
        tracing::info!("waiting for the recorder to acknowledge episode {}", last.episode);
        wait_for_ack(node, last.episode, Duration::from_secs_f64(params.ack_timeout_s))?;
    }
    let summary = RunSummary { episodes, ticks: g, wall_s };
    tracing::info!(
        "{} episodes, {} ticks in {:.2} s ({:.0} ticks/s)",
        summary.episodes.len(),
        g,
        wall_s,
        g as f64 / wall_s.max(1e-9)
    );
    if let Some(path) = &params.summary_path {
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| NodeError::Write { path: path.clone(), source: std::io::Error::other(e) })?;
        std::fs::write(path, text).map_err(|source| NodeError::Write { path: path.clone(), source })?;
    }
    Ok(summary)
}

fn header(stamp: seg_msgs::Time) -> Header {
    Header::new(stamp, "map")
}

#[allow(clippy::too_many_lines)]
fn run_episode(
    params: &SimParams,
    node: &Node,
    io: &mut Io,
    env: &mut Env,
    current: &Mutex<Option<Vec<u8>>>,
    spec: &EpisodeSpec,
    e: u32,
    g: &mut u64,
    dt_nanos: u64,
) -> Result<EpisodeSummary, NodeError> {
    let sc_msg = scenario_to_msg(env.scenario());
    let sc_bytes = seg_msgs::encode(&sc_msg).map_err(|err| NodeError::Encode {
        topic: "world/map (the scenario it answers)".to_owned(),
        type_name: <seg_msgs::Scenario as seg_msgs::Message>::TYPE_NAME,
        message: err.to_string(),
    })?;
    *current.lock().unwrap_or_else(PoisonError::into_inner) = Some(sc_bytes);
    let has_ov = env.ov().is_some();
    io.episode.put(&EpisodeEvent {
        header: header(tick_stamp(*g, dt_nanos)),
        episode: e,
        kind: EpisodeEvent::KIND_START,
        scenario: sc_msg.clone(),
        ..EpisodeEvent::default()
    })?;
    let timeout = Duration::from_secs_f64(params.tick_timeout_s);
    let period = Duration::from_secs_f64(env.config().dt_s / params.realtime_rate);
    let (mut ev_gear, mut ov_gear) = (Gear::Forward, Gear::Forward);
    let (mut ev_hold, mut ov_hold) = (Action::new(0.0, 0.0, 0.0), Action::new(0.0, 0.0, 0.0));
    let mut ev_actions = Vec::new();
    let mut next_tick_at = Instant::now();
    while !env.done() {
        if node.shutdown().is_triggered() {
            return Err(NodeError::Shutdown);
        }
        let k = u32::try_from(env.tick()).unwrap_or(u32::MAX);
        let stamp = tick_stamp(*g, dt_nanos);
        io.clock.put(&Clock { clock: stamp })?;
        io.ego_state.put(&vehicle_state_to_msg(env.ev(), Agent::Ego, header(stamp), e, k, ev_gear))?;
        if let Some(ov) = env.ov() {
            io.ov_state.put(&vehicle_state_to_msg(ov, Agent::Ov, header(stamp), e, k, ov_gear))?;
        }
        let (ev_action, ov_action, expert) = match params.mode {
            SimMode::Lockstep => {
                let gather = Gather::new(stamp, timeout, format!("tick {k} of episode {e}"));
                if !params.lidar.is_empty() {
                    gather.take(&mut io.scan, &params.lidar)?;
                }
                let expert = if params.wait_for_expert {
                    Some(gather.take(&mut io.ego_expert, params.ego_expert_role())?)
                } else {
                    None
                };
                let ev = action_from_cmd(&gather.take(&mut io.ego_cmd, &params.ego_driver)?);
                let ov =
                    if has_ov { Some(action_from_cmd(&gather.take(&mut io.ov_cmd, &params.ov_driver)?)) } else { None };
                (ev, ov, expert)
            }
            SimMode::Realtime => {
                next_tick_at += period;
                let now = Instant::now();
                if next_tick_at > now {
                    std::thread::sleep(next_tick_at - now);
                }
                if let Some(c) = latest_of_episode(&mut io.ego_cmd, e) {
                    ev_hold = action_from_cmd(&c);
                }
                if let Some(c) = latest_of_episode(&mut io.ov_cmd, e) {
                    ov_hold = action_from_cmd(&c);
                }
                let _ = io.scan.latest();
                let expert = io.ego_expert.latest().filter(|x| x.episode == e);
                (ev_hold, has_ov.then_some(ov_hold), expert)
            }
        };
        let status = env.step(ev_action, ov_action);
        ev_gear = Gear::from_action(ev_action.gear);
        if let Some(a) = ov_action {
            ov_gear = Gear::from_action(a.gear);
        }
        ev_actions.push(ev_action.to_array());
        let r_unsafe = expert.map_or(0.0, |x| {
            seg_world::reward::unsafe_penalty(&env.config().reward, ev_action, Action::from_array(x.expert_action))
        });
        io.status.put(&step_status_to_msg(&status, header(stamp), e, k, r_unsafe))?;
        *g += 1;
    }
    let result = env
        .episode_result()
        .cloned()
        .ok_or_else(|| NodeError::Invalid(format!("episode {e} ended without a result")))?;
    let ticks = u32::try_from(env.tick()).unwrap_or(u32::MAX);
    let (outcome, metrics) = episode_result_to_msg(&result);
    io.episode.put(&EpisodeEvent {
        header: header(tick_stamp(g.saturating_sub(1), dt_nanos)),
        episode: e,
        kind: EpisodeEvent::KIND_END,
        scenario: sc_msg,
        outcome,
        metrics,
        ticks,
    })?;
    Ok(EpisodeSummary {
        episode: e,
        task_type: spec.task_type,
        slot: spec.slot,
        index: spec.index,
        seed: spec.seed,
        outcome: result.outcome.as_str().to_owned(),
        ticks,
        ev_final: env.ev().pose,
        ov_final: env.ov().map(|s| s.pose),
        ev_actions,
    })
}

/// Ends the attempt of episode `e` that `env` holds after a tick timeout: an END event
/// with outcome `ABORTED` stamped with the unfinished tick, whose stamp no later message
/// reuses (`g` moves past it, so a late answer of the aborted attempt can never be taken
/// for one of the next); then waits until `producer` is alive and drops every queued
/// answer.
#[allow(clippy::too_many_arguments)]
fn restart_episode(
    params: &SimParams,
    node: &Node,
    io: &mut Io,
    env: &Env,
    e: u32,
    g: &mut u64,
    dt_nanos: u64,
    producer: &str,
) -> Result<(), NodeError> {
    io.episode.put(&EpisodeEvent {
        header: header(tick_stamp(*g, dt_nanos)),
        episode: e,
        kind: EpisodeEvent::KIND_END,
        scenario: scenario_to_msg(env.scenario()),
        outcome: EpisodeEvent::OUTCOME_ABORTED,
        ticks: u32::try_from(env.tick()).unwrap_or(u32::MAX),
        ..EpisodeEvent::default()
    })?;
    *g += 1;
    node.wait_for_roles(&[producer.to_owned()], Duration::from_secs_f64(params.ready_timeout_s))?;
    while io.ego_cmd.try_recv().is_some() {}
    while io.ov_cmd.try_recv().is_some() {}
    while io.ego_expert.try_recv().is_some() {}
    while io.scan.try_recv().is_some() {}
    Ok(())
}

/// The newest queued command of episode `e` (older episodes' commands are dropped).
fn latest_of_episode(sub: &mut Subscriber<ControlCommand>, e: u32) -> Option<ControlCommand> {
    let mut last = None;
    while let Some(c) = sub.try_recv() {
        if c.episode == e {
            last = Some(c);
        }
    }
    last
}

/// `seg-sim node [args]`: the common args only.
pub use seg_node::NodeArgs;

/// Runs `seg-sim node` with parsed args: tracing, params, session, [`run`].
pub fn main(args: &NodeArgs) -> anyhow::Result<()> {
    let params: SimParams = args.common.init()?;
    let node = Node::open("sim", &args.common, seg_node::Shutdown::on_signals())?;
    match run(&params, node) {
        Ok(_) => Ok(()),
        // SIGINT/SIGTERM (also while waiting on a peer): a clean stop before the episode
        // list was done, exit status 130 as for an interrupted command, no error trace.
        Err(NodeError::Shutdown) => {
            tracing::warn!("stopped by a signal before the last episode");
            std::process::exit(130);
        }
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_defaults_roles_and_overrides() {
        let p: SimParams = seg_node::load_params(None, &[]).unwrap();
        assert_eq!(p.required_roles(), vec!["ego_expert", "ov_expert", "lidar", "recorder"]);
        let p: SimParams = seg_node::load_params(
            None,
            &["task_types=[\"i\"]".into(), "recorder=".into(), "mode=realtime".into(), "episodes_per_cell=2".into()],
        )
        .unwrap();
        assert_eq!(p.required_roles(), vec!["ego_expert", "lidar"]);
        assert_eq!((p.mode, p.episodes_per_cell), (SimMode::Realtime, 2));
        let err = seg_node::load_params::<SimParams>(None, &["episode_per_cell=2".into()]).unwrap_err().to_string();
        assert!(err.contains("episode_per_cell"), "{err}");
    }

    #[test]
    fn an_expert_that_only_labels_is_waited_for_beside_the_driver() {
        let sets = ["ego_driver=policy".to_owned(), "ego_expert=ego_expert".to_owned()];
        let p: SimParams = seg_node::load_params(None, &sets).unwrap();
        assert_eq!(p.ego_expert_role(), "ego_expert");
        assert_eq!(p.required_roles(), vec!["policy", "ego_expert", "ov_expert", "lidar", "recorder"]);
        // A policy alone (launch/eval.toml): no expert to wait for.
        let sets = ["ego_driver=policy".to_owned(), "wait_for_expert=false".to_owned()];
        let p: SimParams = seg_node::load_params(None, &sets).unwrap();
        assert_eq!(p.required_roles(), vec!["policy", "ov_expert", "lidar", "recorder"]);
        // Unset: the driver answers `ego/expert` itself.
        let p: SimParams = seg_node::load_params(None, &["ego_driver=mine".to_owned()]).unwrap();
        assert_eq!((p.ego_expert_role(), p.required_roles()[0].as_str()), ("mine", "mine"));
    }
}
