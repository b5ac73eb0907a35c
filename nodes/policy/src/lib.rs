//! The policy node (`seg-policy node`): drives the EV of the graph with a checkpoint's
//! policy. Per lock-step tick it takes `ego/state` and the lidar's `ego/scan` of the
//! same stamp, builds the state as the data set did ([`PolicyDriver`]), and answers
//! `ego/cmd` (source `POLICY`, the grid index attached). The target comes from the
//! episode's START event (its scenario, rebuilt with the shared default `EnvConfig`).
//! Malformed payloads are counted and dropped by the subscribers; a tick whose scan
//! does not come in time is skipped with a warning (the sim then reports the missing
//! command). At shutdown the node logs its inference-time summary (p50/p95 per tick).
//!
//! Sim params for a policy driver: `ego_driver = "policy"` (this node's role) and
//! `wait_for_expert = false` (see `launch/eval.toml`).

use seg_msgs::topics::suffix;
use seg_msgs::{ControlCommand, EpisodeEvent, Header, LaserScan, VehicleState};
use seg_node::{Answer, InputId, Node, NodeError, Publisher, Reactive, Reactor, Stamped, Tick, Want};
use seg_policy::driver::{PolicyDriver, single_threaded_torch};
use seg_policy::timing::TimeSummary;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// The policy node's params (`--params FILE`, `--set key=value`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyNodeParams {
    /// The checkpoint: a `.safetensors` file or a training run folder.
    pub ckpt: PathBuf,
    /// Liveliness role (the sim's `ego_driver`).
    pub role: String,
    /// How long to wait for the scan of a state.
    pub input_timeout_s: f64,
    /// How the policy's actions become grid actions (`nearest`, `error-diffusion`);
    /// unset: the checkpoint's.
    pub executor: Option<seg_world::Executor>,
}

impl Default for PolicyNodeParams {
    fn default() -> Self {
        Self { ckpt: PathBuf::new(), role: "policy".to_owned(), input_timeout_s: 10.0, executor: None }
    }
}

/// What the node did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PolicyNodeStats {
    /// Commands published.
    pub commands: u64,
    /// States skipped (no episode for them, no scan in time, or a failed inference).
    pub skipped: u64,
    /// Per-tick inference time.
    pub inference: TimeSummary,
}

/// Loads the policy named by `params`.
pub fn load_driver(params: &PolicyNodeParams) -> Result<PolicyDriver, NodeError> {
    if params.ckpt.as_os_str().is_empty() {
        return Err(NodeError::Invalid(
            "policy params: ckpt (the checkpoint file or run folder) is not set".to_owned(),
        ));
    }
    let mut d = PolicyDriver::load(&params.ckpt).map_err(|e| NodeError::Driver {
        context: format!("loading the policy {}", params.ckpt.display()),
        message: format!("{e:#}"),
    })?;
    if let Some(e) = params.executor {
        d.set_executor(e);
    }
    Ok(d)
}

/// Runs the node until shutdown with `driver`; closes `node` at the end.
pub fn run(params: &PolicyNodeParams, driver: PolicyDriver, mut node: Node) -> Result<PolicyNodeStats, NodeError> {
    let r = run_inner(params, driver, &mut node);
    node.close();
    r
}

fn run_inner(params: &PolicyNodeParams, driver: PolicyDriver, node: &mut Node) -> Result<PolicyNodeStats, NodeError> {
    single_threaded_torch();
    let timeout = Duration::from_secs_f64(params.input_timeout_s.max(0.0));
    let mut reactor = Reactor::new(node, suffix::EGO_STATE, timeout)?;
    let scan = reactor.input::<LaserScan>(node, suffix::EGO_SCAN, |s| s)?;
    let cmd = node.publisher::<ControlCommand>(suffix::EGO_CMD)?;
    node.announce()?;
    tracing::info!("policy {} ({}) driving the EV", driver.path().display(), driver.algorithm());
    let mut handler = PolicyHandler { driver, scan, cmd };
    let r = reactor.run(&mut handler)?;
    let stats =
        PolicyNodeStats { commands: r.answered, skipped: r.skipped(), inference: handler.driver.times().summary() };
    tracing::info!("{} commands published, {} states skipped; {}", stats.commands, stats.skipped, stats.inference);
    Ok(stats)
}

/// The node's tick handler: each `ego/state` with the lidar's scan of its tick answered
/// with `ego/cmd`.
struct PolicyHandler {
    driver: PolicyDriver,
    scan: InputId,
    cmd: Publisher<ControlCommand>,
}

impl Reactive for PolicyHandler {
    type Episode = ();
    type Input = LaserScan;

    fn on_start(&mut self, ev: &EpisodeEvent) -> Result<(), NodeError> {
        self.driver.start_episode_msg(&ev.scenario).map_err(|e| NodeError::Driver {
            context: format!("starting the policy on episode {}", ev.episode),
            message: format!("{e:#}"),
        })
    }

    fn wants(&self, (): &(), state: &VehicleState) -> Vec<Want> {
        if state.agent == VehicleState::AGENT_EGO {
            vec![Want { input: self.scan, stamp: state.stamp() }]
        } else {
            Vec::new()
        }
    }

    fn on_tick(&mut self, (): &mut (), tick: Tick<LaserScan>) -> Result<Answer, NodeError> {
        let state = tick.state;
        // Only the EV's states want a scan (`wants`): any other is skipped here.
        let Some(scan) = tick.inputs.first() else { return Ok(Answer::Skipped) };
        let a = match self.driver.act_msg(scan, &state) {
            Ok(a) => a,
            Err(e) => {
                tracing::error!("episode {} tick {}: {e:#}", state.episode, state.tick);
                return Ok(Answer::Skipped);
            }
        };
        let [accel, steer, gear] = a.action.to_array();
        self.cmd.put(&ControlCommand {
            header: Header::new(state.stamp(), "map"),
            episode: state.episode,
            tick: state.tick,
            agent: ControlCommand::AGENT_EGO,
            accel,
            steer,
            gear,
            grid_index: a.index,
            source: ControlCommand::SOURCE_POLICY,
        })?;
        Ok(Answer::Answered)
    }
}

/// The node's command line: the common args only.
pub use seg_node::NodeArgs;

/// Entry of `seg-policy node`: tracing, params, the checkpoint, session, [`run`].
pub fn main(args: &NodeArgs) -> anyhow::Result<()> {
    let params: PolicyNodeParams = args.common.init()?;
    let driver = load_driver(&params)?;
    let node = Node::open(&params.role, &args.common, seg_node::Shutdown::on_signals())?;
    let stats = run(&params, driver, node)?;
    eprintln!("{}", stats.inference);
    Ok(())
}
