//! Messages shared by the viewer's integration tests (`mod common;`).

// Each test crate uses its own subset.
#![allow(dead_code, clippy::unwrap_used)]

use seg_msgs::{EpisodeEvent, EpisodeMetrics, Header, LaserScan, Pose2D, Time, VehicleState};
use seg_world::{EnvConfig, Scenario, TaskType};

pub fn header(tick: i64) -> Header {
    Header::new(Time::from_nanos(tick * 100_000_000), "map")
}

pub fn start_event(task_type: TaskType, slot: u8) -> EpisodeEvent {
    let sc = Scenario::generate(&EnvConfig::default(), 3, task_type, slot).unwrap();
    EpisodeEvent {
        header: header(0),
        episode: 0,
        kind: EpisodeEvent::KIND_START,
        scenario: seg_convert::scenario_to_msg(&sc),
        outcome: 0,
        metrics: EpisodeMetrics::default(),
        ticks: 0,
    }
}

pub fn state(tick: u32, x: f64, agent: u8) -> VehicleState {
    VehicleState {
        header: header(i64::from(tick)),
        episode: 0,
        tick,
        agent,
        pose: Pose2D { x, y: 0.0, theta: 0.0 },
        speed_mps: 1.0,
        accel_mps2: 0.0,
        steer_rad: 0.1,
        gear: 1,
    }
}

pub fn scan(tick: u32) -> LaserScan {
    LaserScan {
        header: Header::new(Time::from_nanos(i64::from(tick) * 100_000_000), "ego"),
        angle_min: 0.0,
        angle_max: 359.0_f32.to_radians(),
        angle_increment: 1.0_f32.to_radians(),
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.0,
        range_max: 50.0,
        // Half the beams hit something at 5 m, half see nothing.
        ranges: (0..360).map(|i| if i % 2 == 0 { 5.0 } else { 50.0 }).collect(),
        intensities: Vec::new(),
    }
}

pub fn enc<T: seg_msgs::Message>(m: &T) -> Vec<u8> {
    seg_msgs::encode(m).unwrap()
}
