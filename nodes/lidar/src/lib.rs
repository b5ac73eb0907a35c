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
use seg_msgs::{Header, LaserScan, VehicleState};
use seg_node::convert::pose_from_msg;
use seg_node::follow::{self, EpisodeFollower, Next};
use seg_node::{Node, NodeError, Stamped};
use seg_world::Env;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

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
    let mut follow = EpisodeFollower::<Env>::new(node, suffix::EGO_STATE)?;
    let mut ov = node.subscriber::<VehicleState>(suffix::OV_STATE)?;
    let scans = node.publisher::<LaserScan>(suffix::EGO_SCAN)?;
    node.announce()?;
    let mut stats = LidarNodeStats::default();
    while let Next::State(state, env) = follow.next(node, follow::env_of)? {
        let ov_state = if env.ov().is_some() {
            let got = match ov.recv_stamped(state.stamp(), Instant::now() + timeout) {
                // SIGINT while waiting on the sim: stop as between ticks.
                Err(NodeError::Shutdown) => break,
                r => r?,
            };
            let Some(o) = got else {
                tracing::warn!(
                    "episode {} tick {}: no ov/state for it within {timeout:?}: skipped",
                    state.episode,
                    state.tick
                );
                stats.skipped += 1;
                continue;
            };
            Some(o)
        } else {
            None
        };
        scans.put(&logic.scan(env, &state, ov_state.as_ref()))?;
        stats.scans += 1;
    }
    stats.skipped += follow.skipped();
    tracing::info!("lidar: {} scans published, {} states skipped", stats.scans, stats.skipped);
    Ok(stats)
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
