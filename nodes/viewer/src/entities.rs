//! The entity paths the viewer logs (the tests check for them in saved `.rrd` files).

/// Slot outlines (static).
pub const SLOTS: &str = "world/lot/slots";
/// Slot numbers, as labelled points (static).
pub const SLOT_NUMBERS: &str = "world/lot/slot_numbers";
/// Walls and curbs (static).
pub const WALLS: &str = "world/lot/walls";
/// The parked cars of the current episode.
pub const PARKED: &str = "world/parked";
/// The EV's target slot, highlighted.
pub const TARGET_EV: &str = "world/target/ev";
/// The OV's target slot, highlighted (empty without an OV).
pub const TARGET_OV: &str = "world/target/ov";
/// The EV's outline and heading.
pub const EV: &str = "world/ev";
/// The OV's outline and heading.
pub const OV: &str = "world/ov";
/// The EV's trail since the episode start, coloured by speed.
pub const EV_TRAIL: &str = "world/ev_trail";
/// Lidar hits in the world frame.
pub const LIDAR_HITS: &str = "world/lidar/hits";
/// Lidar rays (only with `rays`).
pub const LIDAR_RAYS: &str = "world/lidar/rays";
/// The EV expert's planned path (forward and reverse pieces).
pub const EV_PLAN: &str = "world/plan/ev";
/// The OV expert's planned path.
pub const OV_PLAN: &str = "world/plan/ov";
/// The outcome of the episode, as a label at the target slot (logged at its end).
pub const OUTCOME: &str = "world/outcome";
/// Episode starts and ends as text.
pub const EPISODES_LOG: &str = "log/episodes";

/// Time series (scalars), one entity each.
pub mod plots {
    /// EV speed, m/s.
    pub const EV_SPEED: &str = "plots/ev/speed_mps";
    /// EV steering angle, rad.
    pub const EV_STEER: &str = "plots/ev/steer_rad";
    /// EV longitudinal acceleration, m/s².
    pub const EV_ACCEL: &str = "plots/ev/accel_mps2";
    /// EV gear (+1 forward, -1 reverse).
    pub const EV_GEAR: &str = "plots/ev/gear";
    /// Distance to the target (SE(2), from the step status).
    pub const DISTANCE: &str = "plots/ev/distance_to_target";
    /// OV speed, m/s.
    pub const OV_SPEED: &str = "plots/ov/speed_mps";
    /// The EV's executed command, normalised (a1, a2, a3).
    pub const CMD_ACCEL: &str = "plots/cmd/accel";
    /// See [`CMD_ACCEL`].
    pub const CMD_STEER: &str = "plots/cmd/steer";
    /// See [`CMD_ACCEL`].
    pub const CMD_GEAR: &str = "plots/cmd/gear";
    /// Reward terms (paper eqs. 8-12) and their sum.
    pub const REWARD_GOAL: &str = "plots/reward/goal";
    /// See [`REWARD_GOAL`].
    pub const REWARD_PROGRESS: &str = "plots/reward/progress";
    /// See [`REWARD_GOAL`].
    pub const REWARD_COLLISION: &str = "plots/reward/collision";
    /// See [`REWARD_GOAL`].
    pub const REWARD_UNSAFE: &str = "plots/reward/unsafe";
    /// See [`REWARD_GOAL`].
    pub const REWARD_TOTAL: &str = "plots/reward/total";
}

/// The entity paths one lock-step episode with an OV produces (without rays).
pub const PER_EPISODE: &[&str] = &[
    SLOTS,
    SLOT_NUMBERS,
    WALLS,
    PARKED,
    TARGET_EV,
    TARGET_OV,
    EV,
    OV,
    EV_TRAIL,
    LIDAR_HITS,
    EV_PLAN,
    OV_PLAN,
    OUTCOME,
    EPISODES_LOG,
    plots::EV_SPEED,
    plots::EV_STEER,
    plots::EV_ACCEL,
    plots::EV_GEAR,
    plots::DISTANCE,
    plots::OV_SPEED,
    plots::CMD_ACCEL,
    plots::CMD_STEER,
    plots::CMD_GEAR,
    plots::REWARD_GOAL,
    plots::REWARD_PROGRESS,
    plots::REWARD_COLLISION,
    plots::REWARD_UNSAFE,
    plots::REWARD_TOTAL,
];
