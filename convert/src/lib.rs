//! Conversions between the world library's types (seg-world) and the wire types
//! (seg-msgs), without any transport: the nodes (through `seg_node::convert`), the data
//! set builder and the viewer all convert with these. Every `f64` travels unchanged, so
//! a node that rebuilds world state from messages has bit-identical inputs to the
//! in-process loop.

use seg_msgs as m;
use seg_world as w;

/// A message that has no world value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// A `task_type` outside the wire's values.
    #[error("scenario task_type: {0}")]
    TaskType(String),
    /// A scenario whose parked-car lists differ in length.
    #[error("scenario has {slots} parked slots but {poses} parked poses")]
    ParkedLists {
        /// `parked_slots.len()`.
        slots: usize,
        /// `parked_poses.len()`.
        poses: usize,
    },
}

/// `Pose2` -> `geometry_msgs/Pose2D`.
pub fn pose_to_msg(p: &w::Pose2) -> m::Pose2D {
    m::Pose2D { x: p.x_m, y: p.y_m, theta: p.yaw_rad }
}

/// `geometry_msgs/Pose2D` -> `Pose2`.
pub fn pose_from_msg(p: &m::Pose2D) -> w::Pose2 {
    w::Pose2::new(p.x, p.y, p.theta)
}

/// World task type -> wire value.
pub fn task_type_to_msg(t: w::TaskType) -> u8 {
    match t {
        w::TaskType::I => m::Scenario::TASK_TYPE_I,
        w::TaskType::Ii => m::Scenario::TASK_TYPE_II,
        w::TaskType::Iii => m::Scenario::TASK_TYPE_III,
    }
}

/// Wire value -> world task type.
pub fn task_type_from_msg(v: u8) -> Result<w::TaskType, ConvertError> {
    match m::TaskType::try_from(v) {
        Ok(m::TaskType::Solo) => Ok(w::TaskType::I),
        Ok(m::TaskType::OvYields) => Ok(w::TaskType::Ii),
        Ok(m::TaskType::EvYields) => Ok(w::TaskType::Iii),
        Err(e) => Err(ConvertError::TaskType(e.to_string())),
    }
}

/// World scenario -> `seg_msgs/Scenario` (the START event's payload).
pub fn scenario_to_msg(s: &w::Scenario) -> m::Scenario {
    m::Scenario {
        seed: s.seed,
        task_type: task_type_to_msg(s.task_type),
        ev_slot: s.ev_slot,
        ov_slot: s.ov_slot.unwrap_or(m::Scenario::SLOT_NONE),
        ev_start: pose_to_msg(&s.ev_start),
        ov_start: s.ov_start.as_ref().map(pose_to_msg).unwrap_or_default(),
        has_ov: s.ov_start.is_some(),
        parked_slots: s.parked.iter().map(|(slot, _)| *slot).collect(),
        parked_poses: s.parked.iter().map(|(_, p)| pose_to_msg(p)).collect(),
        time_limit_s: s.time_limit_s,
    }
}

/// `seg_msgs/Scenario` -> world scenario (exact inverse of [`scenario_to_msg`]).
pub fn scenario_from_msg(s: &m::Scenario) -> Result<w::Scenario, ConvertError> {
    if s.parked_slots.len() != s.parked_poses.len() {
        return Err(ConvertError::ParkedLists { slots: s.parked_slots.len(), poses: s.parked_poses.len() });
    }
    Ok(w::Scenario {
        seed: s.seed,
        task_type: task_type_from_msg(s.task_type)?,
        ev_slot: s.ev_slot,
        ov_slot: s.has_ov.then_some(s.ov_slot),
        ev_start: pose_from_msg(&s.ev_start),
        ov_start: s.has_ov.then(|| pose_from_msg(&s.ov_start)),
        parked: s.parked_slots.iter().zip(&s.parked_poses).map(|(slot, p)| (*slot, pose_from_msg(p))).collect(),
        time_limit_s: s.time_limit_s,
    })
}

/// World agent -> wire value.
pub fn agent_to_msg(a: w::Agent) -> u8 {
    match a {
        w::Agent::Ego => m::VehicleState::AGENT_EGO,
        w::Agent::Ov => m::VehicleState::AGENT_OV,
    }
}

/// A driven car's state as a `seg_msgs/VehicleState` (`gear` is the gear of the last
/// applied action, forward after reset).
pub fn vehicle_state_to_msg(
    s: &w::VehicleState,
    agent: w::Agent,
    header: m::Header,
    episode: u32,
    tick: u32,
    gear: w::Gear,
) -> m::VehicleState {
    m::VehicleState {
        header,
        episode,
        tick,
        agent: agent_to_msg(agent),
        pose: pose_to_msg(&s.pose),
        speed_mps: s.speed_mps,
        accel_mps2: s.accel_mps2,
        steer_rad: s.steer_rad,
        gear: gear_to_msg(gear),
    }
}

/// `seg_msgs/VehicleState` -> the world's kinematic state.
pub fn vehicle_state_from_msg(s: &m::VehicleState) -> w::VehicleState {
    w::VehicleState {
        pose: pose_from_msg(&s.pose),
        speed_mps: s.speed_mps,
        steer_rad: s.steer_rad,
        accel_mps2: s.accel_mps2,
    }
}

/// A command's normalised action.
pub fn action_from_cmd(c: &m::ControlCommand) -> w::Action {
    w::Action::new(c.accel, c.steer, c.gear)
}

/// World collision kind -> (`collision_kind`, `collision_slot`) wire values.
pub fn collision_kind_to_msg(with: &w::ObstacleKind) -> (u8, u8) {
    match with {
        w::ObstacleKind::Wall => (m::StepStatus::COLLISION_WALL, m::EpisodeMetrics::SLOT_NONE),
        w::ObstacleKind::ParkedCar { slot } => (m::StepStatus::COLLISION_PARKED_CAR, *slot),
        w::ObstacleKind::Vehicle(_) => (m::StepStatus::COLLISION_VEHICLE, m::EpisodeMetrics::SLOT_NONE),
    }
}

/// World outcome -> wire value.
pub fn outcome_to_msg(o: Option<w::Outcome>) -> u8 {
    match o {
        None => m::StepStatus::OUTCOME_NONE,
        Some(w::Outcome::Success) => m::StepStatus::OUTCOME_SUCCESS,
        Some(w::Outcome::TargetFailure) => m::StepStatus::OUTCOME_TARGET_FAILURE,
        Some(w::Outcome::Collision) => m::StepStatus::OUTCOME_COLLISION,
        Some(w::Outcome::Timeout) => m::StepStatus::OUTCOME_TIMEOUT,
    }
}

/// One step's status as `seg_msgs/StepStatus` (`r_unsafe` is the caller's: it needs the
/// expert's action; `reward` is the sum of the four terms).
pub fn step_status_to_msg(
    s: &w::StepStatus,
    header: m::Header,
    episode: u32,
    tick: u32,
    r_unsafe: f64,
) -> m::StepStatus {
    let (agent, kind) = match &s.collision {
        Some(c) => (agent_to_msg(c.agent), collision_kind_to_msg(&c.with).0),
        None => (m::StepStatus::AGENT_NONE, m::StepStatus::COLLISION_NONE),
    };
    m::StepStatus {
        header,
        episode,
        tick,
        collision: s.collision.is_some(),
        collision_agent: agent,
        collision_kind: kind,
        ev_parked: s.ev_parked,
        ov_parked: s.ov_parked,
        near_target: s.near_target,
        done: s.done.is_some(),
        outcome: outcome_to_msg(s.done),
        distance_to_target: s.distance_to_target_m,
        r_goal: s.reward.goal,
        r_progress: s.reward.progress,
        r_collision: s.reward.collision,
        r_unsafe,
        reward: s.reward.sum() + r_unsafe,
    }
}

/// An episode's result as (`outcome`, `seg_msgs/EpisodeMetrics`) for the END event.
pub fn episode_result_to_msg(r: &w::EpisodeResult) -> (u8, m::EpisodeMetrics) {
    let (agent, kind, slot) = match &r.collision {
        Some(c) => {
            let (kind, slot) = collision_kind_to_msg(&c.with);
            (agent_to_msg(c.agent), kind, slot)
        }
        None => (m::EpisodeMetrics::AGENT_NONE, m::EpisodeMetrics::COLLISION_NONE, m::EpisodeMetrics::SLOT_NONE),
    };
    (
        outcome_to_msg(Some(r.outcome)),
        m::EpisodeMetrics {
            duration_s: r.duration_s,
            position_error_m: r.position_error_m,
            yaw_error_deg: r.yaw_error_deg,
            lateral_error_m: r.lateral_error_m,
            longitudinal_error_m: r.longitudinal_error_m,
            strict_success: r.strict_success,
            collision_agent: agent,
            collision_kind: kind,
            collision_slot: slot,
        },
    )
}

/// A gear as the `gear` field of `seg_msgs/VehicleState` and `seg_msgs/PathPoint` (both
/// the wire values of `seg_msgs::Gear`).
fn gear_to_msg(g: w::Gear) -> i8 {
    match g {
        w::Gear::Forward => m::Gear::Forward as i8,
        w::Gear::Reverse => m::Gear::Reverse as i8,
    }
}

/// The expert's driver status -> the `status` of `seg_msgs/ExpertAction`.
pub fn expert_status_to_msg(s: seg_expert::DriverStatus) -> u8 {
    use seg_expert::DriverStatus as D;
    match s {
        D::Waiting => m::ExpertAction::STATUS_WAITING,
        D::Planning => m::ExpertAction::STATUS_PLANNING,
        D::Tracking => m::ExpertAction::STATUS_TRACKING,
        D::Done => m::ExpertAction::STATUS_DONE,
        D::Failed => m::ExpertAction::STATUS_FAILED,
    }
}

/// One tick of the expert -> `seg_msgs/ExpertAction` (the `{agent}/expert` message);
/// `path`: the plan to attach (the expert node attaches it only when it changes, which
/// keeps messages small; `None`: no path).
pub fn expert_action_to_msg(
    out: &seg_expert::ExpertOutput,
    path: Option<&seg_expert::Path>,
    header: m::Header,
    episode: u32,
    tick: u32,
    agent: u8,
) -> m::ExpertAction {
    let path = path
        .map(|p| {
            p.points
                .iter()
                .map(|q| m::PathPoint {
                    pose: pose_to_msg(&q.pose),
                    gear: gear_to_msg(q.gear),
                    curvature_1pm: q.curvature_1pm,
                })
                .collect()
        })
        .unwrap_or_default();
    m::ExpertAction {
        header,
        episode,
        tick,
        agent,
        proposal: out.proposal.to_array(),
        expert_action: out.expert_action.to_array(),
        expert_index: out.expert_index,
        executed: out.executed.to_array(),
        executed_index: out.executed_index,
        noise: out.noise,
        status: expert_status_to_msg(out.status),
        path,
        replans: out.replans,
    }
}

/// The command of the expert's executed action (`source` EXPERT).
pub fn expert_command_to_msg(
    out: &seg_expert::ExpertOutput,
    header: m::Header,
    episode: u32,
    tick: u32,
    agent: u8,
) -> m::ControlCommand {
    let [accel, steer, gear] = out.executed.to_array();
    m::ControlCommand {
        header,
        episode,
        tick,
        agent,
        accel,
        steer,
        gear,
        grid_index: out.executed_index,
        source: m::ControlCommand::SOURCE_EXPERT,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenarios_round_trip_exactly() {
        let cfg = w::EnvConfig::default();
        for (seed, t) in [(1, w::TaskType::I), (2, w::TaskType::Ii), (3, w::TaskType::Iii)] {
            let s = w::Scenario::generate(&cfg, seed, t, 15).unwrap();
            let back = scenario_from_msg(&scenario_to_msg(&s)).unwrap();
            assert_eq!(back, s);
            // Through the codec too.
            let bytes = m::encode(&scenario_to_msg(&s)).unwrap();
            assert_eq!(scenario_from_msg(&m::decode::<m::Scenario>(&bytes).unwrap()).unwrap(), s);
        }
    }

    #[test]
    fn messages_without_a_world_value_are_typed_errors() {
        assert!(matches!(task_type_from_msg(9), Err(ConvertError::TaskType(_))));
        let mut msg =
            scenario_to_msg(&w::Scenario::generate(&w::EnvConfig::default(), 1, w::TaskType::Ii, 15).unwrap());
        msg.parked_poses.pop();
        let e = scenario_from_msg(&msg).unwrap_err();
        assert_eq!(e, ConvertError::ParkedLists { slots: msg.parked_slots.len(), poses: msg.parked_poses.len() });
        assert!(e.to_string().contains("parked poses"), "{e}");
    }

    /// The expert's tick as messages: every field carried, the status as the wire's
    /// value (parsed back by seg-msgs), the path only when given, the command the
    /// executed action.
    #[test]
    fn expert_output_becomes_its_action_and_command_messages() {
        let out = seg_expert::ExpertOutput {
            proposal: w::Action::new(0.13, -0.07, 1.0),
            expert_index: 7,
            expert_action: w::Action::new(0.2, 0.0, 1.0),
            executed_index: 9,
            executed: w::Action::new(-0.4, 0.2, -1.0),
            noise: true,
            status: seg_expert::DriverStatus::Done,
            replans: 3,
            tracking: None,
        };
        let point = |x: f64, gear| seg_expert::PathPoint {
            pose: w::Pose2::new(x, 1.0, 0.5),
            gear,
            curvature_1pm: 0.25,
            s_m: x,
        };
        let path = seg_expert::Path { points: vec![point(0.0, w::Gear::Forward), point(2.0, w::Gear::Reverse)] };
        let h = m::Header::new(m::Time::of_tick(4, 100_000_000), "map");
        let a = expert_action_to_msg(&out, Some(&path), h.clone(), 2, 4, m::ExpertAction::AGENT_OV);
        assert_eq!((a.episode, a.tick, a.agent, a.header.clone()), (2, 4, m::ExpertAction::AGENT_OV, h.clone()));
        assert_eq!((a.proposal, a.expert_action, a.executed), ([0.13, -0.07, 1.0], [0.2, 0.0, 1.0], [-0.4, 0.2, -1.0]));
        assert_eq!((a.expert_index, a.executed_index, a.noise, a.replans), (7, 9, true, 3));
        assert_eq!(a.status(), Ok(m::ExpertStatus::Done));
        let gears: Vec<i8> = a.path.iter().map(|p| p.gear).collect();
        assert_eq!(gears, [m::PathPoint::GEAR_FORWARD, m::PathPoint::GEAR_REVERSE]);
        assert_eq!(a.path[1].pose, pose_to_msg(&path.points[1].pose));
        assert!(expert_action_to_msg(&out, None, h.clone(), 2, 4, 0).path.is_empty());
        let c = expert_command_to_msg(&out, h, 2, 4, m::ControlCommand::AGENT_OV);
        assert_eq!(action_from_cmd(&c), out.executed);
        assert_eq!((c.grid_index, c.source), (9, m::ControlCommand::SOURCE_EXPERT));
    }

    #[test]
    fn vehicle_state_round_trips_exactly() {
        let s = w::VehicleState {
            pose: w::Pose2::new(1.0 / 3.0, -2.5e-7, 3.1),
            speed_mps: -0.1,
            steer_rad: 0.6,
            accel_mps2: f64::MIN_POSITIVE,
        };
        let msg = vehicle_state_to_msg(&s, w::Agent::Ov, m::Header::default(), 1, 2, w::Gear::Reverse);
        assert_eq!(vehicle_state_from_msg(&msg), s);
        assert_eq!(msg.gear, m::VehicleState::GEAR_REVERSE);
    }
}
