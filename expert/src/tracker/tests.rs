//! Closed-loop tests of the tracker on hand-made paths, with the real vehicle model
//! (10 sub-steps per 0.1 s tick) and the grid-projected action a* executed.

use super::*;
use crate::path_builder::PathBuilder;
use seg_world::grid::ActionGrid;
use seg_world::vehicle::substep;
use seg_world::{Gear, Pose2};
use std::f64::consts::PI;

/// Figures of one closed-loop run.
#[derive(Debug)]
struct Run {
    max_lateral_m: f64,
    max_heading_rad: f64,
    /// Max lateral error while driving (not in the stop / steer-in-place phases).
    final_pos_err_m: f64,
    final_yaw_err_rad: f64,
    ticks: usize,
    done: bool,
    /// Longest run of standstill ticks (|v| < 0.05 m/s) before the goal, after the start.
    max_still_ticks: usize,
}

fn run(path: &Path, start: VehicleState, project: bool, max_ticks: usize) -> Run {
    let params = VehicleParams::default();
    let cfg = TrackerConfig::default();
    let grid = ActionGrid::default();
    let mut tr = Tracker::new(path.clone(), &cfg, &params, 0.0).expect("tracker");
    let mut st = start;
    let (mut max_lat, mut max_head) = (0.0f64, 0.0f64);
    let mut ticks = 0;
    let mut done_ticks = 0;
    let (mut still, mut max_still, mut started) = (0usize, 0usize, false);
    while ticks < max_ticks {
        let out = tr.step(&st).expect("step");
        if out.phase != TrackPhase::Done && started {
            max_still = max_still.max(still);
        }
        max_lat = max_lat.max(out.errors.lateral_m.abs());
        max_head = max_head.max(out.errors.heading_rad.abs());
        let a = if project { grid.project(out.proposal).1 } else { out.proposal };
        for _ in 0..10 {
            substep(&params, &mut st, a, 0.01);
        }
        started |= st.speed_mps.abs() >= 0.05;
        still = if st.speed_mps.abs() < 0.05 { still + 1 } else { 0 };
        ticks += 1;
        if out.phase == TrackPhase::Done {
            done_ticks += 1;
            if done_ticks >= 10 {
                break;
            }
        }
    }
    let goal = path.points.last().expect("points").pose;
    Run {
        max_lateral_m: max_lat,
        max_heading_rad: max_head,
        final_pos_err_m: st.pose.distance(&goal),
        final_yaw_err_rad: st.pose.yaw_error(&goal),
        ticks,
        done: tr.is_done() && st.speed_mps.abs() < 1e-9,
        max_still_ticks: max_still,
    }
}

fn report(name: &str, r: &Run) {
    eprintln!(
        "{name}: max lateral {:.3} m, max heading {:.2} deg, final position {:.3} m, yaw {:.2} deg, {:.1} s, longest stop {} ticks",
        r.max_lateral_m,
        r.max_heading_rad.to_degrees(),
        r.final_pos_err_m,
        r.final_yaw_err_rad.to_degrees(),
        r.ticks as f64 * 0.1,
        r.max_still_ticks
    );
}

#[test]
fn tracks_a_straight_and_stops_at_the_goal() {
    let path = PathBuilder::new(Pose2::default()).straight(25.0, Gear::Forward).build();
    for project in [false, true] {
        let r = run(&path, VehicleState::at_rest(Pose2::default()), project, 400);
        report(if project { "straight (grid)" } else { "straight (continuous)" }, &r);
        assert!(r.done, "{r:?}");
        assert!(r.max_lateral_m < 0.02, "{r:?}");
        assert!(r.final_pos_err_m < 0.1, "{r:?}");
        // Mostly at cruise speed: 25 m at 2.2 m/s plus the ramps is about 13 s.
        assert!(r.ticks < 170, "{r:?}");
    }
}

#[test]
fn converges_from_a_lateral_and_heading_offset() {
    let path = PathBuilder::new(Pose2::default()).straight(30.0, Gear::Forward).build();
    let start = VehicleState::at_rest(Pose2::new(0.0, 0.4, -0.1));
    let params = VehicleParams::default();
    let grid = ActionGrid::default();
    let mut tr = Tracker::new(path, &TrackerConfig::default(), &params, 0.0).expect("tracker");
    let mut st = start;
    let mut last_lat = f64::INFINITY;
    for _ in 0..200 {
        let out = tr.step(&st).expect("step");
        if st.pose.x_m > 12.0 {
            last_lat = last_lat.min(out.errors.lateral_m.abs()).max(out.errors.lateral_m.abs());
            assert!(out.errors.lateral_m.abs() < 0.05, "{:?} at x {}", out.errors, st.pose.x_m);
        }
        let a = grid.project(out.proposal).1;
        for _ in 0..10 {
            substep(&params, &mut st, a, 0.01);
        }
    }
    assert!(last_lat < 0.05);
}

#[test]
fn tracks_arcs_with_bounded_error() {
    let params = VehicleParams::default();
    let rmin = params.min_turning_radius_m();
    let cases = [
        (
            "arc R=6 m",
            PathBuilder::new(Pose2::default())
                .straight(5.0, Gear::Forward)
                .arc(6.0, PI / 2.0, Gear::Forward)
                .straight(5.0, Gear::Forward)
                .build(),
        ),
        (
            "S-curve at 1.1 R_min",
            PathBuilder::new(Pose2::default())
                .straight(3.0, Gear::Forward)
                .arc(1.1 * rmin, PI / 2.0, Gear::Forward)
                .arc(-1.1 * rmin, PI / 2.0, Gear::Forward)
                .straight(3.0, Gear::Forward)
                .build(),
        ),
        ("full circle R=8 m", PathBuilder::new(Pose2::default()).arc(8.0, 2.0 * PI, Gear::Forward).build()),
    ];
    for (name, path) in cases {
        let r = run(&path, VehicleState::at_rest(Pose2::default()), true, 600);
        report(name, &r);
        assert!(r.done, "{name}: {r:?}");
        assert!(r.max_lateral_m < 0.15, "{name}: {r:?}");
        assert!(r.final_pos_err_m < 0.15, "{name}: {r:?}");
        assert!(r.final_yaw_err_rad < 3f64.to_radians(), "{name}: {r:?}");
    }
}

#[test]
fn tracks_cusps_and_reverse_into_a_slot() {
    let params = VehicleParams::default();
    let rmin = params.min_turning_radius_m();
    let cases = [
        (
            "forward, cusp, reverse arc into a slot",
            PathBuilder::new(Pose2::default())
                .straight(8.0, Gear::Forward)
                .arc(-1.2 * rmin, PI / 2.0, Gear::Reverse)
                .straight(3.0, Gear::Reverse)
                .build(),
        ),
        (
            "three-point turn at 1.25 R_min",
            PathBuilder::new(Pose2::default())
                .arc(1.25 * rmin, PI / 3.0, Gear::Forward)
                .arc(-1.25 * rmin, PI / 3.0, Gear::Reverse)
                .arc(1.25 * rmin, PI / 3.0, Gear::Forward)
                .straight(2.0, Gear::Forward)
                .build(),
        ),
        (
            "reverse only",
            PathBuilder::new(Pose2::default()).straight(4.0, Gear::Reverse).arc(6.0, PI / 2.0, Gear::Reverse).build(),
        ),
    ];
    for (name, path) in cases {
        let r = run(&path, VehicleState::at_rest(Pose2::default()), true, 900);
        report(name, &r);
        assert!(r.done, "{name}: {r:?}");
        assert!(r.max_lateral_m < 0.15, "{name}: {r:?}");
        assert!(r.final_pos_err_m < 0.15, "{name}: {r:?}");
        assert!(r.final_yaw_err_rad < 3f64.to_radians(), "{name}: {r:?}");
        // A cusp is a short stop: the simulator calls 10 still ticks near the slot "parked".
        // The wheels turn standing for at most `presteer_still_ticks` (3) ticks, plus the
        // tick that found the car still.
        assert!(r.max_still_ticks <= 4, "{name}: {r:?}");
    }
}

#[test]
fn goal_hold_is_full_brake_and_stays_put() {
    let path = PathBuilder::new(Pose2::default()).straight(3.0, Gear::Forward).build();
    let params = VehicleParams::default();
    let mut tr = Tracker::new(path, &TrackerConfig::default(), &params, 0.0).expect("tracker");
    let mut st = VehicleState::at_rest(Pose2::default());
    let grid = ActionGrid::default();
    for _ in 0..150 {
        let out = tr.step(&st).expect("step");
        let a = grid.project(out.proposal).1;
        for _ in 0..10 {
            substep(&params, &mut st, a, 0.01);
        }
    }
    assert!(tr.is_done());
    let held = st;
    for _ in 0..20 {
        let out = tr.step(&st).expect("step");
        assert_eq!(out.phase, TrackPhase::Done);
        assert_eq!(out.proposal.accel, -1.0);
        for _ in 0..10 {
            substep(&params, &mut st, grid.project(out.proposal).1, 0.01);
        }
    }
    assert_eq!(st.pose, held.pose);
}

#[test]
fn nearest_point_never_jumps_to_a_later_segment() {
    // Forward 3 m, back 3 m over the same line: the reverse segment's points lie on top of
    // the forward one's, but the tracker stays in segment 0 until it has stopped at the cusp.
    let path = PathBuilder::new(Pose2::default()).straight(3.0, Gear::Forward).straight(3.0, Gear::Reverse).build();
    let params = VehicleParams::default();
    let mut tr = Tracker::new(path.clone(), &TrackerConfig::default(), &params, 0.0).expect("tracker");
    let st = VehicleState { speed_mps: 1.0, ..VehicleState::at_rest(Pose2::new(1.0, 0.0, 0.0)) };
    let out = tr.step(&st).expect("step");
    assert_eq!(out.segment, 0);
    assert!((out.errors.remaining_m - 2.0).abs() < 1e-9, "{:?}", out.errors);
    let mut last = tr.nearest_point();
    for x in [1.2, 0.8, 1.5, 2.9] {
        let st = VehicleState { speed_mps: 1.0, ..VehicleState::at_rest(Pose2::new(x, 0.0, 0.0)) };
        tr.step(&st).expect("step");
        assert!(tr.nearest_point() >= last && tr.nearest_point() < path.segments()[0].len());
        last = tr.nearest_point();
    }
}
