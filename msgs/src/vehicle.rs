//! `seg_msgs/msg/VehicleState` and `seg_msgs/msg/ControlCommand`, with the typed
//! enumerations they carry ([`Agent`], [`Gear`], [`CommandSource`]).

use crate::builtin::Header;
use crate::geometry::Pose2D;
use crate::{InvalidValue, impl_message, wire_enum};
use serde::{Deserialize, Serialize};

wire_enum! {
    /// Which driven car a message is about (`agent` fields).
    pub enum Agent: u8 {
        /// The ego vehicle (EV), the one that learns.
        Ego = 0,
        /// The other vehicle (OV), driven by its own expert.
        Ov = 1,
    }
}

/// Wire value for "no agent" (e.g. `collision_agent` when nothing collided).
pub const AGENT_NONE: u8 = 255;

wire_enum! {
    /// Driving direction (`gear` fields of type `int8`).
    pub enum Gear: i8 {
        /// Forward gear, `+1`.
        Forward = 1,
        /// Reverse gear, `-1`.
        Reverse = -1,
    }
}

impl Gear {
    /// `+1.0` forward, `-1.0` reverse.
    pub fn sign(self) -> f64 {
        f64::from(self.to_wire())
    }

    /// The gear a normalised action component `a3` selects (`>= 0` forward).
    pub fn from_action(a3: f64) -> Self {
        if a3 >= 0.0 { Gear::Forward } else { Gear::Reverse }
    }
}

wire_enum! {
    /// Who produced a [`ControlCommand`].
    pub enum CommandSource: u8 {
        /// The expert (hybrid A* + LQR), possibly with epsilon noise.
        Expert = 0,
        /// A learned policy.
        Policy = 1,
        /// Anything else (tests, teleoperation, replay).
        Other = 2,
    }
}

/// `seg_msgs/msg/VehicleState`: the state of one driven car at one tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Sim time of the tick; frame `"map"`.
    pub header: Header,
    /// Episode number (from 0, over the whole run).
    pub episode: u32,
    /// Tick within the episode (0 = the state after reset).
    pub tick: u32,
    /// [`Self::AGENT_EGO`] or [`Self::AGENT_OV`].
    pub agent: u8,
    /// Rear-axle pose in the world frame (metres, radians).
    pub pose: Pose2D,
    /// Signed speed along the heading, m/s (negative when reversing).
    pub speed_mps: f64,
    /// Signed longitudinal acceleration, m/s².
    pub accel_mps2: f64,
    /// Front-wheel steering angle, radians (positive = left).
    pub steer_rad: f64,
    /// [`Self::GEAR_FORWARD`] or [`Self::GEAR_REVERSE`].
    pub gear: i8,
}

impl VehicleState {
    /// `agent`: the ego vehicle.
    pub const AGENT_EGO: u8 = Agent::Ego as u8;
    /// `agent`: the other vehicle.
    pub const AGENT_OV: u8 = Agent::Ov as u8;
    /// `gear`: forward.
    pub const GEAR_FORWARD: i8 = Gear::Forward as i8;
    /// `gear`: reverse.
    pub const GEAR_REVERSE: i8 = Gear::Reverse as i8;

    /// The typed `agent`.
    pub fn agent(&self) -> Result<Agent, InvalidValue> {
        Agent::try_from(self.agent)
    }

    /// The typed `gear`.
    pub fn gear(&self) -> Result<Gear, InvalidValue> {
        Gear::try_from(self.gear)
    }
}

impl Default for VehicleState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            episode: 0,
            tick: 0,
            agent: Self::AGENT_EGO,
            pose: Pose2D::default(),
            speed_mps: 0.0,
            accel_mps2: 0.0,
            steer_rad: 0.0,
            gear: Self::GEAR_FORWARD,
        }
    }
}

/// `seg_msgs/msg/ControlCommand`: the action a driver sends for one car and tick.
///
/// The action is normalised (paper §III): `accel` scales to ± the acceleration limit
/// (negative brakes toward standstill), `steer` to ± the steering limit, `gear >= 0`
/// selects forward. `grid_index` is the index of the action on the 11 x 11 x 2 grid
/// (`(i_accel * 11 + i_steer) * 2 + i_gear`, see `seg_world::grid`), or
/// [`Self::GRID_INDEX_NONE`] for an action that is not on the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlCommand {
    /// Stamp: the sim time of the tick this command is for.
    pub header: Header,
    /// Episode number.
    pub episode: u32,
    /// Tick the command answers (the state of tick `tick` was its input).
    pub tick: u32,
    /// [`Self::AGENT_EGO`] or [`Self::AGENT_OV`].
    pub agent: u8,
    /// Normalised acceleration in `[-1, 1]`.
    pub accel: f64,
    /// Normalised steering in `[-1, 1]` (positive = left).
    pub steer: f64,
    /// Normalised gear in `[-1, 1]` (`>= 0` forward).
    pub gear: f64,
    /// Grid index of the action, or [`Self::GRID_INDEX_NONE`].
    pub grid_index: u16,
    /// [`Self::SOURCE_EXPERT`], [`Self::SOURCE_POLICY`] or [`Self::SOURCE_OTHER`].
    pub source: u8,
}

impl ControlCommand {
    /// `agent`: the ego vehicle.
    pub const AGENT_EGO: u8 = Agent::Ego as u8;
    /// `agent`: the other vehicle.
    pub const AGENT_OV: u8 = Agent::Ov as u8;
    /// `source`: the expert.
    pub const SOURCE_EXPERT: u8 = CommandSource::Expert as u8;
    /// `source`: a learned policy.
    pub const SOURCE_POLICY: u8 = CommandSource::Policy as u8;
    /// `source`: anything else.
    pub const SOURCE_OTHER: u8 = CommandSource::Other as u8;
    /// `grid_index` of an action that is not on the grid.
    pub const GRID_INDEX_NONE: u16 = u16::MAX;

    /// The action `[accel, steer, gear]`.
    pub fn action(&self) -> [f64; 3] {
        [self.accel, self.steer, self.gear]
    }

    /// Sets the action from `[accel, steer, gear]`.
    pub fn set_action(&mut self, a: [f64; 3]) {
        [self.accel, self.steer, self.gear] = a;
    }

    /// The typed `agent`.
    pub fn agent(&self) -> Result<Agent, InvalidValue> {
        Agent::try_from(self.agent)
    }

    /// The typed `source`.
    pub fn source(&self) -> Result<CommandSource, InvalidValue> {
        CommandSource::try_from(self.source)
    }

    /// `grid_index`, or `None` for [`Self::GRID_INDEX_NONE`].
    pub fn grid_index(&self) -> Option<u16> {
        (self.grid_index != Self::GRID_INDEX_NONE).then_some(self.grid_index)
    }
}

impl Default for ControlCommand {
    fn default() -> Self {
        Self {
            header: Header::default(),
            episode: 0,
            tick: 0,
            agent: Self::AGENT_EGO,
            accel: 0.0,
            steer: 0.0,
            gear: 0.0,
            grid_index: Self::GRID_INDEX_NONE,
            source: Self::SOURCE_OTHER,
        }
    }
}

pub(crate) const VEHICLE_STATE_MSG: &str = "\
# State of one driven car at one sim tick.
uint8 AGENT_EGO=0
uint8 AGENT_OV=1
int8 GEAR_FORWARD=1
int8 GEAR_REVERSE=-1

# Stamp: sim time of the tick; frame: map.
std_msgs/Header header
uint32 episode
uint32 tick
# AGENT_EGO or AGENT_OV.
uint8 agent
# Rear-axle pose in the world frame (m, rad).
geometry_msgs/Pose2D pose
# Signed speed along the heading, m/s (negative when reversing).
float64 speed_mps
# Longitudinal acceleration, m/s^2.
float64 accel_mps2
# Front-wheel steering angle, rad (positive = left).
float64 steer_rad
# GEAR_FORWARD or GEAR_REVERSE.
int8 gear
";

pub(crate) const CONTROL_COMMAND_MSG: &str = "\
# The normalised action a driver sends for one car and tick (paper section III).
uint8 AGENT_EGO=0
uint8 AGENT_OV=1
uint8 SOURCE_EXPERT=0
uint8 SOURCE_POLICY=1
uint8 SOURCE_OTHER=2
uint16 GRID_INDEX_NONE=65535

# Stamp: sim time of the tick the command answers.
std_msgs/Header header
uint32 episode
uint32 tick
# AGENT_EGO or AGENT_OV.
uint8 agent
# Normalised acceleration in [-1, 1] (negative brakes toward standstill).
float64 accel
# Normalised steering in [-1, 1] (positive = left).
float64 steer
# Normalised gear in [-1, 1] (>= 0 forward, < 0 reverse).
float64 gear
# Index on the 11 x 11 x 2 action grid, or GRID_INDEX_NONE.
uint16 grid_index
# SOURCE_EXPERT, SOURCE_POLICY or SOURCE_OTHER.
uint8 source
";

impl_message!(VehicleState, "seg_msgs/msg/VehicleState", VEHICLE_STATE_MSG, [Header, Pose2D]);
impl_message!(ControlCommand, "seg_msgs/msg/ControlCommand", CONTROL_COMMAND_MSG, [Header]);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{arb, constants_match, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn vehicle_state_round_trips(v in arb::vehicle_state()) {
            round_trip(&v)?;
        }

        #[test]
        fn control_command_round_trips(v in arb::control_command()) {
            round_trip(&v)?;
        }
    }

    #[test]
    fn constants_match_the_schema() {
        constants_match::<VehicleState>(&[
            ("AGENT_EGO", VehicleState::AGENT_EGO.into()),
            ("AGENT_OV", VehicleState::AGENT_OV.into()),
            ("GEAR_FORWARD", VehicleState::GEAR_FORWARD.into()),
            ("GEAR_REVERSE", VehicleState::GEAR_REVERSE.into()),
        ]);
        constants_match::<ControlCommand>(&[
            ("AGENT_EGO", ControlCommand::AGENT_EGO.into()),
            ("AGENT_OV", ControlCommand::AGENT_OV.into()),
            ("SOURCE_EXPERT", ControlCommand::SOURCE_EXPERT.into()),
            ("SOURCE_POLICY", ControlCommand::SOURCE_POLICY.into()),
            ("SOURCE_OTHER", ControlCommand::SOURCE_OTHER.into()),
            ("GRID_INDEX_NONE", ControlCommand::GRID_INDEX_NONE.into()),
        ]);
    }

    #[test]
    fn typed_enums_convert_both_ways() {
        for &a in Agent::ALL {
            assert_eq!(Agent::try_from(u8::from(a)), Ok(a));
        }
        for &g in Gear::ALL {
            assert_eq!(Gear::try_from(i8::from(g)), Ok(g));
        }
        for &s in CommandSource::ALL {
            assert_eq!(CommandSource::try_from(s.to_wire()), Ok(s));
        }
        assert_eq!(Agent::try_from(AGENT_NONE), Err(InvalidValue { type_name: "Agent", value: 255 }));
        assert_eq!(Gear::try_from(0), Err(InvalidValue { type_name: "Gear", value: 0 }));
        assert_eq!(Gear::Reverse.sign(), -1.0);
        assert_eq!(Gear::from_action(0.0), Gear::Forward);
        assert_eq!(Gear::from_action(-0.1), Gear::Reverse);
        let s = VehicleState { agent: 1, gear: -1, ..VehicleState::default() };
        assert_eq!(s.agent(), Ok(Agent::Ov));
        assert_eq!(s.gear(), Ok(Gear::Reverse));
    }

    #[test]
    fn command_helpers() {
        let mut c = ControlCommand::default();
        assert_eq!(c.grid_index(), None);
        assert_eq!(c.source(), Ok(CommandSource::Other));
        c.set_action([0.2, -0.4, 1.0]);
        c.grid_index = 7;
        assert_eq!(c.action(), [0.2, -0.4, 1.0]);
        assert_eq!(c.grid_index(), Some(7));
        assert_eq!(c.agent(), Ok(Agent::Ego));
    }
}
