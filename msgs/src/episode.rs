//! `seg_msgs/msg/EpisodeEvent` (episode start with its [`Scenario`], episode end with
//! its outcome and [`EpisodeMetrics`]) and the enumerations they carry.

use crate::builtin::Header;
use crate::geometry::Pose2D;
use crate::vehicle::{AGENT_NONE, Agent};
use crate::{InvalidValue, impl_message, optional, wire_enum};
use serde::{Deserialize, Serialize};

wire_enum! {
    /// The paper's task types (section V).
    pub enum TaskType: u8 {
        /// (i): no other vehicle.
        Solo = 1,
        /// (ii): the OV has low priority and yields to the EV.
        OvYields = 2,
        /// (iii): the OV has high priority and goes first; the EV must wait.
        EvYields = 3,
    }
}

impl TaskType {
    /// The paper's roman numeral: `"i"`, `"ii"` or `"iii"`.
    pub fn roman(self) -> &'static str {
        match self {
            TaskType::Solo => "i",
            TaskType::OvYields => "ii",
            TaskType::EvYields => "iii",
        }
    }

    /// Parses `"i"`, `"ii"` or `"iii"` (case-insensitive), or `"1"`..`"3"`.
    pub fn from_roman(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "i" | "1" => Some(TaskType::Solo),
            "ii" | "2" => Some(TaskType::OvYields),
            "iii" | "3" => Some(TaskType::EvYields),
            _ => None,
        }
    }

    /// Whether an other vehicle takes part.
    pub fn has_ov(self) -> bool {
        self != TaskType::Solo
    }
}

wire_enum! {
    /// Start or end of an episode (`EpisodeEvent::kind`).
    pub enum EventKind: u8 {
        /// The episode starts; `scenario` is set.
        Start = 0,
        /// The episode ended; `outcome`, `metrics` and `ticks` are set.
        End = 1,
    }
}

wire_enum! {
    /// How an episode ended (`outcome` fields; the wire value 0 is `OUTCOME_NONE`,
    /// "not ended", which converts to `None`).
    pub enum Outcome: u8 {
        /// Parked within 1.2 m and 15 deg of the slot.
        Success = 1,
        /// Stopped near the slot but outside the tolerances.
        TargetFailure = 2,
        /// A collision.
        Collision = 3,
        /// The time limit passed.
        Timeout = 4,
        /// The run stopped before the episode ended (e.g. shutdown).
        Aborted = 5,
    }
}

/// Wire value of `outcome` fields while an episode runs.
pub const OUTCOME_NONE: u8 = 0;

wire_enum! {
    /// What a car collided with (`collision_kind` fields; the wire value 0 is
    /// `COLLISION_NONE`, which converts to `None`).
    pub enum CollisionKind: u8 {
        /// A wall or curb of the lot.
        Wall = 1,
        /// A static parked car (its slot in `collision_slot`).
        ParkedCar = 2,
        /// The other driven vehicle.
        Vehicle = 3,
    }
}

/// Wire value of `collision_kind` fields when nothing collided.
pub const COLLISION_NONE: u8 = 0;

/// Wire value for "no slot" (`ov_slot` without an OV, `collision_slot` without a
/// parked-car collision). Slots are numbered 1..=32.
pub const SLOT_NONE: u8 = 0;

/// `seg_msgs/msg/Scenario`: everything that determines an episode's initial state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// The seed the scenario was drawn from.
    pub seed: u64,
    /// One of `TASK_TYPE_I`, `TASK_TYPE_II`, `TASK_TYPE_III`.
    pub task_type: u8,
    /// The EV's target slot (1..=32).
    pub ev_slot: u8,
    /// The OV's target slot, or [`Self::SLOT_NONE`] without an OV.
    pub ov_slot: u8,
    /// The EV's start pose (rear axle, metres, radians).
    pub ev_start: Pose2D,
    /// The OV's start pose (rear axle; meaningless without an OV).
    pub ov_start: Pose2D,
    /// Whether an OV takes part.
    pub has_ov: bool,
    /// The slots holding a static parked car.
    pub parked_slots: Vec<u8>,
    /// The parked cars' centre poses, one per entry of `parked_slots`.
    pub parked_poses: Vec<Pose2D>,
    /// The episode's time limit, seconds.
    pub time_limit_s: f64,
}

impl Scenario {
    /// `task_type` (i): no OV.
    pub const TASK_TYPE_I: u8 = TaskType::Solo as u8;
    /// `task_type` (ii): the OV yields.
    pub const TASK_TYPE_II: u8 = TaskType::OvYields as u8;
    /// `task_type` (iii): the EV yields.
    pub const TASK_TYPE_III: u8 = TaskType::EvYields as u8;
    /// No slot.
    pub const SLOT_NONE: u8 = SLOT_NONE;

    /// The typed `task_type`.
    pub fn task_type(&self) -> Result<TaskType, InvalidValue> {
        TaskType::try_from(self.task_type)
    }
}

/// `seg_msgs/msg/EpisodeMetrics`: per-episode figures (DESIGN.md §2).
///
/// Errors are measured between the EV's final pose and its target slot; they are
/// meaningful for success and target-failure outcomes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Episode duration, seconds (the paper's APT averages it).
    pub duration_s: f64,
    /// Distance from the slot centre, metres (APE).
    pub position_error_m: f64,
    /// Heading error to the slot axis, degrees (AOE).
    pub yaw_error_deg: f64,
    /// Position error across the slot axis, metres.
    pub lateral_error_m: f64,
    /// Position error along the slot axis, metres.
    pub longitudinal_error_m: f64,
    /// Success by the strict tolerances (0.6 m lateral, 1.0 m longitudinal, 10 deg).
    pub strict_success: bool,
    /// The car that collided, or [`Self::AGENT_NONE`].
    pub collision_agent: u8,
    /// What it hit: one of `COLLISION_*`.
    pub collision_kind: u8,
    /// The slot of the parked car hit, or [`Self::SLOT_NONE`].
    pub collision_slot: u8,
}

impl EpisodeMetrics {
    /// `collision_agent`: the ego vehicle.
    pub const AGENT_EGO: u8 = Agent::Ego as u8;
    /// `collision_agent`: the other vehicle.
    pub const AGENT_OV: u8 = Agent::Ov as u8;
    /// `collision_agent`: nobody.
    pub const AGENT_NONE: u8 = AGENT_NONE;
    /// `collision_kind`: no collision.
    pub const COLLISION_NONE: u8 = COLLISION_NONE;
    /// `collision_kind`: a wall.
    pub const COLLISION_WALL: u8 = CollisionKind::Wall as u8;
    /// `collision_kind`: a parked car.
    pub const COLLISION_PARKED_CAR: u8 = CollisionKind::ParkedCar as u8;
    /// `collision_kind`: the other vehicle.
    pub const COLLISION_VEHICLE: u8 = CollisionKind::Vehicle as u8;
    /// `collision_slot`: none.
    pub const SLOT_NONE: u8 = SLOT_NONE;

    /// The typed `collision_agent` (`None` for `AGENT_NONE`).
    pub fn collision_agent(&self) -> Result<Option<Agent>, InvalidValue> {
        optional(self.collision_agent, AGENT_NONE)
    }

    /// The typed `collision_kind` (`None` for `COLLISION_NONE`).
    pub fn collision_kind(&self) -> Result<Option<CollisionKind>, InvalidValue> {
        optional(self.collision_kind, COLLISION_NONE)
    }
}

impl Default for EpisodeMetrics {
    fn default() -> Self {
        Self {
            duration_s: 0.0,
            position_error_m: 0.0,
            yaw_error_deg: 0.0,
            lateral_error_m: 0.0,
            longitudinal_error_m: 0.0,
            strict_success: false,
            collision_agent: AGENT_NONE,
            collision_kind: COLLISION_NONE,
            collision_slot: SLOT_NONE,
        }
    }
}

/// `seg_msgs/msg/EpisodeEvent`: published on `{ns}/episode` when an episode starts
/// (`kind = KIND_START`, with the full scenario) and when it ends (`KIND_END`, with
/// the scenario again, the outcome, the metrics and the tick count).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEvent {
    /// Stamp: sim time of the first (start) or last (end) tick.
    pub header: Header,
    /// Episode number.
    pub episode: u32,
    /// [`Self::KIND_START`] or [`Self::KIND_END`].
    pub kind: u8,
    /// The episode's scenario.
    pub scenario: Scenario,
    /// One of `OUTCOME_*` ([`Self::OUTCOME_NONE`] at start).
    pub outcome: u8,
    /// Per-episode figures (defaults at start).
    pub metrics: EpisodeMetrics,
    /// Ticks the episode took (0 at start).
    pub ticks: u32,
}

impl EpisodeEvent {
    /// `kind`: the episode starts.
    pub const KIND_START: u8 = EventKind::Start as u8;
    /// `kind`: the episode ended.
    pub const KIND_END: u8 = EventKind::End as u8;
    /// `outcome`: not ended.
    pub const OUTCOME_NONE: u8 = OUTCOME_NONE;
    /// `outcome`: success.
    pub const OUTCOME_SUCCESS: u8 = Outcome::Success as u8;
    /// `outcome`: target failure.
    pub const OUTCOME_TARGET_FAILURE: u8 = Outcome::TargetFailure as u8;
    /// `outcome`: collision.
    pub const OUTCOME_COLLISION: u8 = Outcome::Collision as u8;
    /// `outcome`: timeout.
    pub const OUTCOME_TIMEOUT: u8 = Outcome::Timeout as u8;
    /// `outcome`: aborted (the run stopped mid-episode).
    pub const OUTCOME_ABORTED: u8 = Outcome::Aborted as u8;

    /// The typed `kind`.
    pub fn kind(&self) -> Result<EventKind, InvalidValue> {
        EventKind::try_from(self.kind)
    }

    /// The typed `outcome` (`None` for `OUTCOME_NONE`).
    pub fn outcome(&self) -> Result<Option<Outcome>, InvalidValue> {
        optional(self.outcome, OUTCOME_NONE)
    }
}

pub(crate) const SCENARIO_MSG: &str = "\
# Everything that determines an episode's initial state.
uint8 TASK_TYPE_I=1
uint8 TASK_TYPE_II=2
uint8 TASK_TYPE_III=3
uint8 SLOT_NONE=0

uint64 seed
# TASK_TYPE_I (no OV), TASK_TYPE_II (OV yields), TASK_TYPE_III (EV yields).
uint8 task_type
# Target slots, 1..32 (ov_slot is SLOT_NONE without an OV).
uint8 ev_slot
uint8 ov_slot
# Start poses, rear axle (m, rad).
geometry_msgs/Pose2D ev_start
geometry_msgs/Pose2D ov_start
bool has_ov
# Slots holding a static parked car, and the cars' centre poses.
uint8[] parked_slots
geometry_msgs/Pose2D[] parked_poses
# Time limit of the episode, s.
float64 time_limit_s
";

pub(crate) const EPISODE_METRICS_MSG: &str = "\
# Per-episode figures; errors are between the EV's final pose and its slot.
uint8 AGENT_EGO=0
uint8 AGENT_OV=1
uint8 AGENT_NONE=255
uint8 COLLISION_NONE=0
uint8 COLLISION_WALL=1
uint8 COLLISION_PARKED_CAR=2
uint8 COLLISION_VEHICLE=3
uint8 SLOT_NONE=0

float64 duration_s
float64 position_error_m
float64 yaw_error_deg
float64 lateral_error_m
float64 longitudinal_error_m
# 0.6 m lateral, 1.0 m longitudinal, 10 deg.
bool strict_success
# AGENT_* (AGENT_NONE without collision), COLLISION_*, slot of the car hit.
uint8 collision_agent
uint8 collision_kind
uint8 collision_slot
";

pub(crate) const EPISODE_EVENT_MSG: &str = "\
# Start (with the scenario) or end (with outcome and metrics) of an episode.
uint8 KIND_START=0
uint8 KIND_END=1
uint8 OUTCOME_NONE=0
uint8 OUTCOME_SUCCESS=1
uint8 OUTCOME_TARGET_FAILURE=2
uint8 OUTCOME_COLLISION=3
uint8 OUTCOME_TIMEOUT=4
uint8 OUTCOME_ABORTED=5

std_msgs/Header header
uint32 episode
# KIND_START or KIND_END.
uint8 kind
seg_msgs/Scenario scenario
# OUTCOME_* (OUTCOME_NONE at start).
uint8 outcome
seg_msgs/EpisodeMetrics metrics
# Ticks the episode took (0 at start).
uint32 ticks
";

impl_message!(Scenario, "seg_msgs/msg/Scenario", SCENARIO_MSG, [Pose2D]);
impl_message!(EpisodeMetrics, "seg_msgs/msg/EpisodeMetrics", EPISODE_METRICS_MSG, []);
impl_message!(EpisodeEvent, "seg_msgs/msg/EpisodeEvent", EPISODE_EVENT_MSG, [Header, Scenario, EpisodeMetrics]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, constants_match, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn scenario_round_trips(v in arb::scenario()) {
            round_trip(&v)?;
        }

        #[test]
        fn episode_metrics_round_trips(v in arb::episode_metrics()) {
            round_trip(&v)?;
        }

        #[test]
        fn episode_event_round_trips(v in arb::episode_event()) {
            round_trip(&v)?;
        }
    }

    #[test]
    fn constants_match_the_schema() {
        constants_match::<Scenario>(&[
            ("TASK_TYPE_I", Scenario::TASK_TYPE_I.into()),
            ("TASK_TYPE_II", Scenario::TASK_TYPE_II.into()),
            ("TASK_TYPE_III", Scenario::TASK_TYPE_III.into()),
            ("SLOT_NONE", Scenario::SLOT_NONE.into()),
        ]);
        constants_match::<EpisodeMetrics>(&[
            ("AGENT_EGO", EpisodeMetrics::AGENT_EGO.into()),
            ("AGENT_OV", EpisodeMetrics::AGENT_OV.into()),
            ("AGENT_NONE", EpisodeMetrics::AGENT_NONE.into()),
            ("COLLISION_NONE", EpisodeMetrics::COLLISION_NONE.into()),
            ("COLLISION_WALL", EpisodeMetrics::COLLISION_WALL.into()),
            ("COLLISION_PARKED_CAR", EpisodeMetrics::COLLISION_PARKED_CAR.into()),
            ("COLLISION_VEHICLE", EpisodeMetrics::COLLISION_VEHICLE.into()),
            ("SLOT_NONE", EpisodeMetrics::SLOT_NONE.into()),
        ]);
        constants_match::<EpisodeEvent>(&[
            ("KIND_START", EpisodeEvent::KIND_START.into()),
            ("KIND_END", EpisodeEvent::KIND_END.into()),
            ("OUTCOME_NONE", EpisodeEvent::OUTCOME_NONE.into()),
            ("OUTCOME_SUCCESS", EpisodeEvent::OUTCOME_SUCCESS.into()),
            ("OUTCOME_TARGET_FAILURE", EpisodeEvent::OUTCOME_TARGET_FAILURE.into()),
            ("OUTCOME_COLLISION", EpisodeEvent::OUTCOME_COLLISION.into()),
            ("OUTCOME_TIMEOUT", EpisodeEvent::OUTCOME_TIMEOUT.into()),
            ("OUTCOME_ABORTED", EpisodeEvent::OUTCOME_ABORTED.into()),
        ]);
    }

    #[test]
    fn typed_helpers() {
        let mut e = EpisodeEvent::default();
        assert_eq!(e.kind(), Ok(EventKind::Start));
        assert_eq!(e.outcome(), Ok(None));
        e.outcome = EpisodeEvent::OUTCOME_TIMEOUT;
        assert_eq!(e.outcome(), Ok(Some(Outcome::Timeout)));
        e.outcome = 77;
        assert!(e.outcome().is_err());
        let m = EpisodeMetrics::default();
        assert_eq!(m.collision_agent(), Ok(None));
        assert_eq!(m.collision_kind(), Ok(None));
        let m = EpisodeMetrics { collision_agent: 1, collision_kind: 2, collision_slot: 14, ..m };
        assert_eq!(m.collision_agent(), Ok(Some(Agent::Ov)));
        assert_eq!(m.collision_kind(), Ok(Some(CollisionKind::ParkedCar)));
        let s = Scenario { task_type: 3, ..Scenario::default() };
        assert_eq!(s.task_type(), Ok(TaskType::EvYields));
        assert!(Scenario::default().task_type().is_err());
    }

    #[test]
    fn task_type_names() {
        for &t in TaskType::ALL {
            assert_eq!(TaskType::from_roman(t.roman()), Some(t));
            assert_eq!(TaskType::from_roman(&t.to_wire().to_string()), Some(t));
        }
        assert_eq!(TaskType::from_roman("III"), Some(TaskType::EvYields));
        assert_eq!(TaskType::from_roman("iv"), None);
        assert!(!TaskType::Solo.has_ov());
        assert!(TaskType::EvYields.has_ov());
    }
}
