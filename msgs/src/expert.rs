//! `seg_msgs/msg/ExpertAction` (the expert's decision for one tick, with its planned
//! path) and `seg_msgs/msg/PathPoint`.

use crate::builtin::Header;
use crate::geometry::Pose2D;
use crate::vehicle::{Agent, Gear};
use crate::{InvalidValue, impl_message, wire_enum};
use serde::{Deserialize, Serialize};

wire_enum! {
    /// What the expert is doing (`ExpertAction::status`).
    pub enum ExpertStatus: u8 {
        /// Waiting for the higher-priority vehicle (task types ii and iii).
        Waiting = 0,
        /// Planning (or replanning) a path.
        Planning = 1,
        /// Tracking a planned path.
        Tracking = 2,
        /// Parked: the path is done.
        Done = 3,
        /// The planner found no path; the expert brakes.
        Failed = 4,
    }
}

/// `seg_msgs/msg/PathPoint`: one sample of a planned path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathPoint {
    /// Rear-axle pose (metres, radians).
    pub pose: Pose2D,
    /// [`Self::GEAR_FORWARD`] or [`Self::GEAR_REVERSE`] on the segment of this point.
    pub gear: i8,
    /// Signed curvature of the rear-axle path, 1/m (positive = turning left).
    pub curvature_1pm: f64,
}

impl PathPoint {
    /// `gear`: forward.
    pub const GEAR_FORWARD: i8 = Gear::Forward as i8;
    /// `gear`: reverse.
    pub const GEAR_REVERSE: i8 = Gear::Reverse as i8;

    /// The typed `gear`.
    pub fn gear(&self) -> Result<Gear, InvalidValue> {
        Gear::try_from(self.gear)
    }
}

impl Default for PathPoint {
    fn default() -> Self {
        Self { pose: Pose2D::default(), gear: Self::GEAR_FORWARD, curvature_1pm: 0.0 }
    }
}

/// `seg_msgs/msg/ExpertAction`: the expert's decision for one car and tick.
///
/// `proposal` is the LQR tracker's continuous action `ã_t`, `expert_action` its
/// projection a* onto the action grid (index `expert_index`), `executed` the action
/// actually sent (a*, or a uniform random grid action when `noise` is set, paper
/// eq. 3). Actions are normalised `[accel, steer, gear]` in `[-1, 1]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExpertAction {
    /// Stamp: sim time of the tick.
    pub header: Header,
    /// Episode number.
    pub episode: u32,
    /// Tick the action answers.
    pub tick: u32,
    /// [`Self::AGENT_EGO`] or [`Self::AGENT_OV`].
    pub agent: u8,
    /// Continuous LQR proposal `ã_t`.
    pub proposal: [f64; 3],
    /// a*: the proposal projected onto the grid.
    pub expert_action: [f64; 3],
    /// Grid index of a*.
    pub expert_index: u16,
    /// The action executed (a*, or the random one under noise).
    pub executed: [f64; 3],
    /// Grid index of the executed action.
    pub executed_index: u16,
    /// Whether epsilon noise replaced a* this tick.
    pub noise: bool,
    /// One of the `STATUS_*` constants.
    pub status: u8,
    /// The path being tracked (rear-axle poses; empty while waiting or planning).
    pub path: Vec<PathPoint>,
    /// Number of replans so far in this episode.
    pub replans: u32,
}

impl ExpertAction {
    /// `agent`: the ego vehicle.
    pub const AGENT_EGO: u8 = Agent::Ego as u8;
    /// `agent`: the other vehicle.
    pub const AGENT_OV: u8 = Agent::Ov as u8;
    /// `status`: waiting for the other vehicle.
    pub const STATUS_WAITING: u8 = ExpertStatus::Waiting as u8;
    /// `status`: planning.
    pub const STATUS_PLANNING: u8 = ExpertStatus::Planning as u8;
    /// `status`: tracking a path.
    pub const STATUS_TRACKING: u8 = ExpertStatus::Tracking as u8;
    /// `status`: parked.
    pub const STATUS_DONE: u8 = ExpertStatus::Done as u8;
    /// `status`: no path found.
    pub const STATUS_FAILED: u8 = ExpertStatus::Failed as u8;

    /// The typed `agent`.
    pub fn agent(&self) -> Result<Agent, InvalidValue> {
        Agent::try_from(self.agent)
    }

    /// The typed `status`.
    pub fn status(&self) -> Result<ExpertStatus, InvalidValue> {
        ExpertStatus::try_from(self.status)
    }
}

pub(crate) const PATH_POINT_MSG: &str = "\
# One sample of a planned path.
int8 GEAR_FORWARD=1
int8 GEAR_REVERSE=-1

# Rear-axle pose (m, rad).
geometry_msgs/Pose2D pose
# GEAR_FORWARD or GEAR_REVERSE on this point's segment.
int8 gear
# Signed curvature of the rear-axle path, 1/m (positive = left).
float64 curvature_1pm
";

pub(crate) const EXPERT_ACTION_MSG: &str = "\
# The expert's decision for one car and tick. Actions are normalised
# [accel, steer, gear] in [-1, 1].
uint8 AGENT_EGO=0
uint8 AGENT_OV=1
uint8 STATUS_WAITING=0
uint8 STATUS_PLANNING=1
uint8 STATUS_TRACKING=2
uint8 STATUS_DONE=3
uint8 STATUS_FAILED=4

std_msgs/Header header
uint32 episode
uint32 tick
# AGENT_EGO or AGENT_OV.
uint8 agent
# Continuous LQR proposal.
float64[3] proposal
# The proposal projected onto the action grid (a*), and its grid index.
float64[3] expert_action
uint16 expert_index
# The action executed (a*, or a random grid action under noise), and its index.
float64[3] executed
uint16 executed_index
# True when epsilon noise replaced a* this tick.
bool noise
# One of STATUS_*.
uint8 status
# The path being tracked.
seg_msgs/PathPoint[] path
# Replans so far in this episode.
uint32 replans
";

impl_message!(PathPoint, "seg_msgs/msg/PathPoint", PATH_POINT_MSG, [Pose2D]);
impl_message!(ExpertAction, "seg_msgs/msg/ExpertAction", EXPERT_ACTION_MSG, [Header, PathPoint]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, constants_match, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn path_point_round_trips(v in arb::path_point()) {
            round_trip(&v)?;
        }

        #[test]
        fn expert_action_round_trips(v in arb::expert_action()) {
            round_trip(&v)?;
        }
    }

    #[test]
    fn constants_match_the_schema() {
        constants_match::<PathPoint>(&[
            ("GEAR_FORWARD", PathPoint::GEAR_FORWARD.into()),
            ("GEAR_REVERSE", PathPoint::GEAR_REVERSE.into()),
        ]);
        constants_match::<ExpertAction>(&[
            ("AGENT_EGO", ExpertAction::AGENT_EGO.into()),
            ("AGENT_OV", ExpertAction::AGENT_OV.into()),
            ("STATUS_WAITING", ExpertAction::STATUS_WAITING.into()),
            ("STATUS_PLANNING", ExpertAction::STATUS_PLANNING.into()),
            ("STATUS_TRACKING", ExpertAction::STATUS_TRACKING.into()),
            ("STATUS_DONE", ExpertAction::STATUS_DONE.into()),
            ("STATUS_FAILED", ExpertAction::STATUS_FAILED.into()),
        ]);
    }

    #[test]
    fn typed_helpers() {
        let a = ExpertAction { agent: 1, status: ExpertAction::STATUS_TRACKING, ..ExpertAction::default() };
        assert_eq!(a.agent(), Ok(Agent::Ov));
        assert_eq!(a.status(), Ok(ExpertStatus::Tracking));
        assert!(ExpertStatus::try_from(9).is_err());
        let p = PathPoint { gear: PathPoint::GEAR_REVERSE, ..PathPoint::default() };
        assert_eq!(p.gear(), Ok(Gear::Reverse));
    }

    #[test]
    fn fixed_arrays_have_no_count() {
        // header (stamp 8 + frame "" 5 -> 13) pads to 16, episode, tick, agent ->
        // 25, pad to 32: proposal at 32..56, no length prefix.
        let a = ExpertAction { proposal: [1.0, 2.0, 3.0], ..ExpertAction::default() };
        let bytes = crate::encode(&a).unwrap();
        let body = &bytes[4..];
        assert_eq!(&body[32..40], &1.0f64.to_le_bytes());
        assert_eq!(&body[48..56], &3.0f64.to_le_bytes());
    }
}
