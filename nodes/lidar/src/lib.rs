//! The lidar node (`seg-lidar node`): for every `ego/state` of the graph, the EV's scan
//! against the static world of the current episode and the OV of the same tick,
//! published on `ego/scan` with the state's stamp (protocol: `nodes/node/README.md`).
//!
//! The static world is rebuilt from the START event's scenario with the shared default
//! `EnvConfig`, exactly as the sim builds it, and the scan is the one
//! `seg_sim::scene::scan_env` casts in-process: origin the EV's box centre, the OV's
//! footprint as the only dynamic box.

use seg_lidar::{Lidar, LidarConfig};
use seg_msgs::topics::suffix;
use seg_msgs::{EpisodeEvent, Header, LaserScan, VehicleState};
use seg_node::convert::pose_from_msg;
use seg_node::reactive::env_of;
use seg_node::{Answer, InputId, Node, NodeError, Publisher, Reactive, Reactor, Stamped, Tick, Want};
use seg_world::Env;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The lidar node's params.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarNodeParams {
    /// Beam count and ranges.
    pub lidar: LidarConfig,
    /// `frame_id` of the scans (the EV's box-centre frame).
    pub frame_id: String,
    /// How long to wait for the OV's state of a tick once the EV's has come.
    pub input_timeout_s: f64,
    /// Liveliness role (the sim's `lidar` param names it).
    pub role: String,
}

impl Default for LidarNodeParams {
    fn default() -> Self {
        LidarNodeParams {
            lidar: LidarConfig::default(),
            frame_id: "ego".to_owned(),
            input_timeout_s: 10.0,
            role: "lidar".to_owned(),
        }
    }
}

/// What the node did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LidarNodeStats {
    /// Scans published.
    pub scans: u64,
    /// States skipped (no episode started for them, or the OV's state never came).
    pub skipped: u64,
}

/// The node's logic without its transport: the scan that answers one `ego/state`,
/// given the episode's world and the OV's state of the same tick (`None` in an
/// episode without an OV). [`run`] wraps it in the lock-step loop; tests feed it
/// recorded inputs.
#[derive(Debug)]
pub struct LidarLogic {
    lidar: Lidar,
    frame_id: String,
}

impl LidarLogic {
    /// The logic of `params`.
    pub fn new(params: &LidarNodeParams) -> Result<Self, NodeError> {
        let lidar = Lidar::new(params.lidar.clone()).map_err(|e| NodeError::Invalid(format!("lidar params: {e}")))?;
        Ok(Self { lidar, frame_id: params.frame_id.clone() })
    }

    /// The scan of `state` (the EV's) in `env`, with the OV's footprint at `ov`, stamped
    /// with the state's stamp.
    pub fn scan(&self, env: &Env, state: &VehicleState, ov: Option<&VehicleState>) -> LaserScan {
        let v = &env.config().vehicle;
        let others: Vec<_> = ov.map(|o| v.footprint(&pose_from_msg(&o.pose))).into_iter().collect();
        let center = v.center_from_rear_axle(&pose_from_msg(&state.pose));
        let scan = self.lidar.scan(env.world(), &center, &others);
        scan.to_msg(Header::new(state.stamp(), self.frame_id.clone()), env.config().dt_s as f32)
    }
}

/// Runs the lidar node until shutdown; closes `node` at the end.
pub fn run(params: &LidarNodeParams, mut node: Node) -> Result<LidarNodeStats, NodeError> {
    let r = run_inner(params, &mut node);
    node.close();
    r
}

fn run_inner(params: &LidarNodeParams, node: &mut Node) -> Result<LidarNodeStats, NodeError> {
    let logic = LidarLogic::new(params)?;
    let timeout = Duration::from_secs_f64(params.input_timeout_s.max(0.0));
    let mut reactor = Reactor::new(node, suffix::EGO_STATE, timeout)?;
    let ov = reactor.input::<VehicleState>(node, suffix::OV_STATE, |s| s)?;
    let scans = node.publisher::<LaserScan>(suffix::EGO_SCAN)?;
    node.announce()?;
    let r = reactor.run(&mut LidarHandler { logic, ov, scans })?;
    let stats = LidarNodeStats { scans: r.answered, skipped: r.skipped() };
    tracing::info!("lidar: {} scans published, {} states skipped", stats.scans, stats.skipped);
    Ok(stats)
}

/// The node's tick handler: each `ego/state` (with the OV's state of its tick in an
/// episode with an OV) answered with its scan.
struct LidarHandler {
    logic: LidarLogic,
    ov: InputId,
    scans: Publisher<LaserScan>,
}

impl Reactive for LidarHandler {
    type Episode = Env;
    type Input = VehicleState;

    fn on_start(&mut self, ev: &EpisodeEvent) -> Result<Env, NodeError> {
        env_of(ev)
    }

    fn wants(&self, env: &Env, state: &VehicleState) -> Vec<Want> {
        if env.ov().is_some() { vec![Want { input: self.ov, stamp: state.stamp() }] } else { Vec::new() }
    }

    fn on_tick(&mut self, env: &mut Env, tick: Tick<VehicleState>) -> Result<Answer, NodeError> {
        self.scans.put(&self.logic.scan(env, &tick.state, tick.inputs.first()))?;
        Ok(Answer::Answered)
    }
}

/// The node's command line: the common args only.
pub use seg_node::NodeArgs;

/// Entry of `seg-lidar node`: tracing, params, session, [`run`].
pub fn main(args: &NodeArgs) -> anyhow::Result<()> {
    let params: LidarNodeParams = args.common.init()?;
    let node = Node::open(&params.role, &args.common, seg_node::Shutdown::on_signals())?;
    run(&params, node)?;
    Ok(())
}
