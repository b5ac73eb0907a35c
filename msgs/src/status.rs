//! `seg_msgs/msg/StepStatus`: what happened in one sim step, with the reward terms.

use crate::builtin::Header;
use crate::episode::{COLLISION_NONE, CollisionKind, OUTCOME_NONE, Outcome};
use crate::vehicle::{AGENT_NONE, Agent};
use crate::{InvalidValue, impl_message, optional};
use serde::{Deserialize, Serialize};

/// `seg_msgs/msg/StepStatus`: published by the sim on `{ns}/status` after each step.
///
/// The reward terms follow DESIGN.md §7 (paper eqs. 8-12): `reward = r_goal +
/// r_progress + r_collision + r_unsafe`. `r_unsafe` needs a* and is filled by whoever
/// knows it (the dataset builder); the sim sends 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepStatus {
    /// Stamp: sim time of the tick reached by the step.
    pub header: Header,
    /// Episode number.
    pub episode: u32,
    /// Tick reached by the step.
    pub tick: u32,
    /// Whether a collision happened in this step.
    pub collision: bool,
    /// The car that collided, or [`Self::AGENT_NONE`].
    pub collision_agent: u8,
    /// What it hit: one of `COLLISION_*`.
    pub collision_kind: u8,
    /// Whether the EV counts as parked (stood still near its slot long enough).
    pub ev_parked: bool,
    /// Whether the OV counts as parked.
    pub ov_parked: bool,
    /// Whether the EV is near its target slot (centre within 3 m of the slot centre).
    pub near_target: bool,
    /// Whether the episode ended with this step.
    pub done: bool,
    /// One of `OUTCOME_*` ([`Self::OUTCOME_NONE`] until `done`).
    pub outcome: u8,
    /// The EV's SE(2) distance to its target pose (`d_t` of the progress reward).
    pub distance_to_target: f64,
    /// Goal bonus `r_g`.
    pub r_goal: f64,
    /// Progress reward `r_p`.
    pub r_progress: f64,
    /// Collision penalty `r_c`.
    pub r_collision: f64,
    /// Unsafe-action penalty `r_u` (0 from the sim).
    pub r_unsafe: f64,
    /// Total reward.
    pub reward: f64,
}

impl StepStatus {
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
    /// `outcome`: aborted.
    pub const OUTCOME_ABORTED: u8 = Outcome::Aborted as u8;

    /// The typed `collision_agent` (`None` for `AGENT_NONE`).
    pub fn collision_agent(&self) -> Result<Option<Agent>, InvalidValue> {
        optional(self.collision_agent, AGENT_NONE)
    }

    /// The typed `collision_kind` (`None` for `COLLISION_NONE`).
    pub fn collision_kind(&self) -> Result<Option<CollisionKind>, InvalidValue> {
        optional(self.collision_kind, COLLISION_NONE)
    }

    /// The typed `outcome` (`None` for `OUTCOME_NONE`).
    pub fn outcome(&self) -> Result<Option<Outcome>, InvalidValue> {
        optional(self.outcome, OUTCOME_NONE)
    }

    /// Sum of the four reward terms.
    pub fn reward_sum(&self) -> f64 {
        self.r_goal + self.r_progress + self.r_collision + self.r_unsafe
    }
}

impl Default for StepStatus {
    fn default() -> Self {
        Self {
            header: Header::default(),
            episode: 0,
            tick: 0,
            collision: false,
            collision_agent: AGENT_NONE,
            collision_kind: COLLISION_NONE,
            ev_parked: false,
            ov_parked: false,
            near_target: false,
            done: false,
            outcome: OUTCOME_NONE,
            distance_to_target: 0.0,
            r_goal: 0.0,
            r_progress: 0.0,
            r_collision: 0.0,
            r_unsafe: 0.0,
            reward: 0.0,
        }
    }
}

pub(crate) const STEP_STATUS_MSG: &str = "\
# What happened in one sim step, with the reward terms (reward = sum of r_*).
uint8 AGENT_EGO=0
uint8 AGENT_OV=1
uint8 AGENT_NONE=255
uint8 COLLISION_NONE=0
uint8 COLLISION_WALL=1
uint8 COLLISION_PARKED_CAR=2
uint8 COLLISION_VEHICLE=3
uint8 OUTCOME_NONE=0
uint8 OUTCOME_SUCCESS=1
uint8 OUTCOME_TARGET_FAILURE=2
uint8 OUTCOME_COLLISION=3
uint8 OUTCOME_TIMEOUT=4
uint8 OUTCOME_ABORTED=5

std_msgs/Header header
uint32 episode
uint32 tick
bool collision
# AGENT_* (AGENT_NONE without collision) and COLLISION_*.
uint8 collision_agent
uint8 collision_kind
bool ev_parked
bool ov_parked
# EV centre within 3 m of its slot centre.
bool near_target
bool done
# OUTCOME_* (OUTCOME_NONE until done).
uint8 outcome
# SE(2) distance of the EV to its target pose.
float64 distance_to_target
float64 r_goal
float64 r_progress
float64 r_collision
# Unsafe-action penalty: 0 from the sim, filled by whoever knows a*.
float64 r_unsafe
float64 reward
";

impl_message!(StepStatus, "seg_msgs/msg/StepStatus", STEP_STATUS_MSG, [Header]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, constants_match, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn step_status_round_trips(v in arb::step_status()) {
            round_trip(&v)?;
        }
    }

    #[test]
    fn constants_match_the_schema() {
        constants_match::<StepStatus>(&[
            ("AGENT_EGO", StepStatus::AGENT_EGO.into()),
            ("AGENT_OV", StepStatus::AGENT_OV.into()),
            ("AGENT_NONE", StepStatus::AGENT_NONE.into()),
            ("COLLISION_NONE", StepStatus::COLLISION_NONE.into()),
            ("COLLISION_WALL", StepStatus::COLLISION_WALL.into()),
            ("COLLISION_PARKED_CAR", StepStatus::COLLISION_PARKED_CAR.into()),
            ("COLLISION_VEHICLE", StepStatus::COLLISION_VEHICLE.into()),
            ("OUTCOME_NONE", StepStatus::OUTCOME_NONE.into()),
            ("OUTCOME_SUCCESS", StepStatus::OUTCOME_SUCCESS.into()),
            ("OUTCOME_TARGET_FAILURE", StepStatus::OUTCOME_TARGET_FAILURE.into()),
            ("OUTCOME_COLLISION", StepStatus::OUTCOME_COLLISION.into()),
            ("OUTCOME_TIMEOUT", StepStatus::OUTCOME_TIMEOUT.into()),
            ("OUTCOME_ABORTED", StepStatus::OUTCOME_ABORTED.into()),
        ]);
    }

    #[test]
    fn typed_helpers() {
        let s = StepStatus::default();
        assert_eq!((s.collision_agent(), s.collision_kind(), s.outcome()), (Ok(None), Ok(None), Ok(None)));
        let s = StepStatus {
            collision: true,
            collision_agent: 0,
            collision_kind: 3,
            done: true,
            outcome: 3,
            r_goal: 1.0,
            r_progress: 0.5,
            r_collision: -2.0,
            r_unsafe: -0.25,
            ..s
        };
        assert_eq!(s.collision_agent(), Ok(Some(Agent::Ego)));
        assert_eq!(s.collision_kind(), Ok(Some(CollisionKind::Vehicle)));
        assert_eq!(s.outcome(), Ok(Some(Outcome::Collision)));
        assert_eq!(s.reward_sum(), -0.75);
    }
}
