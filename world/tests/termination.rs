//! Must-show "termination": success after exactly 1 s of standstill in the slot, target
//! failure when standing still off the tolerances but within 3 m, timeout at the limit;
//! the OV parks by the same rule and is then frozen; reward terms per tick.

// A test crate: clippy.toml allows unwrap in #[test] fns only, not in the helpers here.
#![allow(clippy::unwrap_used)]

mod common;

use common::{env_with, exact_scenario, slot_center};
use seg_world::{Action, EnvConfig, Outcome, Pose2, Scenario, TaskType};

const BRAKE: Action = Action::new(-1.0, 0.0, 1.0);

/// A jittered scenario (seed 5) with the EV's centre moved to `ev_center`.
fn in_slot(cfg: &EnvConfig, task_type: TaskType, slot: u8, ev_center: Pose2) -> Scenario {
    let mut sc = Scenario::generate(cfg, 5, task_type, slot).unwrap();
    sc.ev_start = cfg.vehicle.rear_axle_from_center(&ev_center);
    sc
}

/// Steps with the brakes on until the end; returns (ticks, outcome, last status).
fn run_still(cfg: &EnvConfig, sc: &Scenario) -> (u64, seg_world::StepStatus, seg_world::EpisodeResult) {
    let mut env = env_with(cfg, sc);
    loop {
        let s = env.step(BRAKE, None);
        if s.done.is_some() {
            return (env.tick(), s, env.episode_result().unwrap().clone());
        }
        assert!(!s.ev_parked);
        assert!(env.tick() < 10_000);
    }
}

#[test]
fn at_rest_in_the_slot_succeeds_after_exactly_one_second() {
    let cfg = EnvConfig::default();
    for slot in [15u8, 16, 11, 12, 1, 32] {
        let c = slot_center(&cfg, slot);
        let (ticks, s, r) = run_still(&cfg, &in_slot(&cfg, TaskType::I, slot, c));
        assert_eq!(ticks, 10, "S{slot}");
        assert_eq!(s.time_s, 1.0);
        assert_eq!(s.done, Some(Outcome::Success));
        assert!(s.ev_parked && s.near_target);
        assert_eq!(s.reward.goal, cfg.reward.c_goal);
        assert_eq!(s.reward.progress, 1.0);
        assert_eq!(s.reward.collision, 0.0);
        assert_eq!((r.outcome, r.duration_s, r.strict_success), (Outcome::Success, 1.0, true));
        assert!(r.position_error_m < 1e-12 && r.yaw_error_deg < 1e-9, "{r:?}");
    }
}

#[test]
fn off_centre_within_three_metres_is_a_target_failure() {
    let cfg = EnvConfig::default();
    let c = slot_center(&cfg, 15);
    // 2 m back toward the aisle (slot frame x = -2).
    let ev = c.advanced(-2.0);
    let (ticks, s, r) = run_still(&cfg, &in_slot(&cfg, TaskType::Ii, 15, ev));
    assert_eq!((ticks, s.done), (10, Some(Outcome::TargetFailure)));
    assert!(s.ev_parked);
    assert_eq!(s.reward.goal, 0.0);
    assert!((r.position_error_m - 2.0).abs() < 1e-12);
    assert!((r.longitudinal_error_m + 2.0).abs() < 1e-12 && r.lateral_error_m.abs() < 1e-12, "{r:?}");
    assert!(!r.strict_success);
    // Yaw off by 18 deg in the slot centre: position fine, heading not.
    let turned = Pose2::new(c.x_m, c.y_m, c.yaw_rad + 18f64.to_radians());
    let (_, s, r) = run_still(&cfg, &in_slot(&cfg, TaskType::I, 15, turned));
    assert_eq!(s.done, Some(Outcome::TargetFailure));
    assert!((r.yaw_error_deg - 18.0).abs() < 1e-9, "{r:?}");
    // Inside the paper's tolerances but not the strict ones: success, not strict.
    let (_, s, r) = run_still(&cfg, &in_slot(&cfg, TaskType::I, 15, c.advanced(-1.1)));
    assert_eq!(s.done, Some(Outcome::Success));
    assert!(!r.strict_success && (r.longitudinal_error_m + 1.1).abs() < 1e-12);
    let shifted = Pose2::new(c.x_m + 0.5, c.y_m, c.yaw_rad + 9f64.to_radians());
    let (_, s, r) = run_still(&cfg, &in_slot(&cfg, TaskType::I, 15, shifted));
    assert_eq!(s.done, Some(Outcome::Success));
    assert!(r.strict_success, "{r:?}");
    // Nose-out in the slot centre: a yaw error of 180 deg.
    let (_, s, r) =
        run_still(&cfg, &in_slot(&cfg, TaskType::I, 15, Pose2::new(c.x_m, c.y_m, c.yaw_rad + std::f64::consts::PI)));
    assert_eq!(s.done, Some(Outcome::TargetFailure));
    assert!((r.yaw_error_deg - 180.0).abs() < 1e-9);
}

#[test]
fn standing_still_far_from_the_target_times_out_at_the_limit() {
    let cfg = EnvConfig::default();
    for (task_type, limit_ticks) in [(TaskType::I, 450u64), (TaskType::Ii, 450), (TaskType::Iii, 600)] {
        let sc = Scenario::generate(&cfg, 8, task_type, 15).unwrap();
        let (ticks, s, r) = run_still(&cfg, &sc);
        assert_eq!(ticks, limit_ticks, "type {task_type}");
        assert_eq!(s.done, Some(Outcome::Timeout));
        assert!(!s.ev_parked && !s.near_target);
        assert!((r.duration_s - sc.time_limit_s).abs() < 1e-9);
    }
    // 3.2 m from the slot centre (outside the 3 m radius) and still: no parking either.
    let c = slot_center(&cfg, 15);
    let (_, s, _) = run_still(&cfg, &in_slot(&cfg, TaskType::I, 15, c.advanced(-3.2)));
    assert_eq!(s.done, Some(Outcome::Timeout));
}

#[test]
fn moving_resets_the_standstill_clock() {
    let cfg = EnvConfig::default();
    let c = slot_center(&cfg, 15);
    let mut env = env_with(&cfg, &in_slot(&cfg, TaskType::I, 15, c.advanced(-0.3)));
    for _ in 0..5 {
        assert!(env.step(BRAKE, None).done.is_none());
    }
    // One tick at 0.5 throttle: 0.1 m/s > 0.05 m/s.
    let s = env.step(Action::new(0.5, 0.0, 1.0), None);
    assert!(s.done.is_none() && (env.ev().speed_mps - 0.1).abs() < 1e-12);
    let mut ticks = 0;
    while !env.done() {
        env.step(BRAKE, None);
        ticks += 1;
    }
    // The braking tick ends at rest (0.1 m/s stops in 0.05 s), then 9 more.
    assert_eq!(ticks, 10);
    assert_eq!(env.tick(), 16);
    assert_eq!(env.outcome(), Some(Outcome::Success));
}

#[test]
fn the_ov_parks_by_the_same_rule_and_then_ignores_its_actions() {
    let cfg = EnvConfig::default();
    let ov_c = slot_center(&cfg, 17);
    let ev = Pose2::new(-5.0, 0.0, 0.0);
    let sc = exact_scenario(&cfg, TaskType::Iii, 15, ev, Some((17, ov_c)));
    let mut env = env_with(&cfg, &sc);
    for k in 1..=9 {
        let s = env.step(BRAKE, None);
        assert!(!s.ov_parked && !env.ov_parked(), "tick {k}");
    }
    let s = env.step(BRAKE, Some(BRAKE));
    assert!(s.ov_parked && env.ov_parked() && s.done.is_none());
    let frozen = *env.ov().unwrap();
    for _ in 0..20 {
        let s = env.step(BRAKE, Some(Action::new(1.0, 1.0, 1.0)));
        assert!(s.ov_parked && s.collision.is_none());
    }
    assert_eq!(*env.ov().unwrap(), frozen);
    assert_eq!(env.ov().unwrap().speed_mps, 0.0);
    assert_eq!(env.ov_target(), Some(ov_c));
    // An OV standing still in the aisle (more than 3 m from S17) never parks.
    let sc = exact_scenario(&cfg, TaskType::Ii, 15, ev, Some((17, Pose2::new(60.0, 0.0, std::f64::consts::PI))));
    let mut env = env_with(&cfg, &sc);
    for _ in 0..30 {
        assert!(!env.step(BRAKE, None).ov_parked);
    }
}

#[test]
fn progress_reward_and_distances_per_tick() {
    let cfg = EnvConfig::default();
    let sc = Scenario::generate(&cfg, 3, TaskType::I, 16).unwrap();
    let mut env = env_with(&cfg, &sc);
    let d0 = env.initial_distance_m();
    let target = env.ev_target();
    assert_eq!(target, slot_center(&cfg, 16));
    let c0 = env.ev_center();
    assert!((d0 - (c0.distance(&target) + cfg.reward.yaw_weight_m_per_rad * c0.yaw_error(&target))).abs() < 1e-12);
    assert!((env.status().reward.progress - (-cfg.reward.lambda).exp()).abs() < 1e-12);
    for _ in 0..30 {
        let s = env.step(Action::new(0.5, 0.0, 1.0), None);
        let c = env.ev_center();
        assert_eq!(s.distance_to_target_m, c.distance(&target));
        let expected = (-cfg.reward.lambda * s.se2_distance_m / d0).exp();
        assert!((s.reward.progress - expected).abs() < 1e-15);
        assert!(s.reward.progress > 0.0 && s.reward.progress <= 1.0);
    }
    // Driving east toward S16 brings the reward up.
    assert!(env.status().reward.progress > (-cfg.reward.lambda).exp());
}
