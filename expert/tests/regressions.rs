//! Regression tests, one per bug found in closed loop, named after the bug.
//!
//! **Cusp wheel flip heading loss** (noise-free collisions: type i S32 with the parked car
//! in S31, type ii S28 with the car in S3 before the steering-rate cap of b6d1abf masked
//! it). At a cusp between two arcs at the planning lock the wheels flip from one lock to
//! the other (~1 s at 1 rad/s). The tracker turned them while creeping at 0.12 m/s, so the
//! first ~0.12 m of the new segment were driven with the wrong wheel angle (~0.025 rad of
//! heading lost per cusp), and its stop law braked at the full 2 m/s^2 when it needed ~1.2,
//! stopping ~0.08 m short of the cusp: a pose that differs from the next segment's by the
//! shortfall times both curvatures (another ~0.03 rad). After two cusps the car started
//! the full-lock arc into the slot ~0.11 rad behind the path, with only the 0.13 rad of
//! steering above the planning lock to win it back: it saturated and swept into the
//! neighbour's car. Fixed in the tracker: the wheels turn standing (at most
//! `presteer_still_ticks` still ticks, far from the simulator's 10 that count as parked),
//! and the stop law brakes with the deceleration that stops at the segment's end.

use seg_eval::episode::drive;
use seg_expert::driver::ExpertConfig;
use seg_expert::episode::ExpertPair;
use seg_expert::{PathBuilder, Tracker, TrackerConfig};
use seg_world::grid::ActionGrid;
use seg_world::vehicle::substep;
use seg_world::{Env, EnvConfig, Gear, Outcome, Pose2, Scenario, TaskType, VehicleParams, VehicleState};

/// The path the planner made for the S32 episode (its arcs at the planning lock, 0.8 of
/// the car's): left 1.95 m, right 6.27 m, a cusp, 0.25 m in reverse at the left lock, a
/// cusp, right 1.5 m, then the milder arcs into the slot. Returns the largest heading
/// error after the first cusp, the largest lateral error and the final position error.
fn track_cusp_flips(params: &VehicleParams) -> (f64, f64, f64) {
    let r = params.wheelbase_m / (0.8 * params.max_steer_rad).tan();
    let path = PathBuilder::new(Pose2::default())
        .arc(r, 1.95 / r, Gear::Forward)
        .arc(-r, 6.27 / r, Gear::Forward)
        .arc(r, 0.25 / r, Gear::Reverse)
        .arc(-r, 1.5 / r, Gear::Forward)
        .arc(-1.0 / 0.0609, 1.5 * 0.0609, Gear::Forward)
        .arc(-1.0 / 0.1257, 1.1 * 0.1257, Gear::Forward)
        .build();
    let goal = path.points.last().expect("points").pose;
    let mut tracker = Tracker::new(path, &TrackerConfig::default(), params, 0.0).expect("tracker");
    let grid = ActionGrid::default();
    let mut st = VehicleState::at_rest(Pose2::default());
    let (mut max_head, mut max_lat) = (0.0f64, 0.0f64);
    for _ in 0..600 {
        let out = tracker.step(&st).expect("step");
        if out.segment >= 1 {
            max_head = max_head.max(out.errors.heading_rad.abs());
        }
        max_lat = max_lat.max(out.errors.lateral_m.abs());
        let a = grid.project(out.proposal).1;
        for _ in 0..10 {
            substep(params, &mut st, a, 0.01);
        }
        if tracker.is_done() && st.speed_mps == 0.0 {
            break;
        }
    }
    assert!(tracker.is_done(), "did not finish the path");
    (max_head, max_lat, st.pose.distance(&goal))
}

#[test]
fn cusp_wheel_flip_heading_loss_tracker() {
    let params = VehicleParams::default();
    let (head, lat, end) = track_cusp_flips(&params);
    eprintln!(
        "after the cusps: max heading error {:.2} deg, max lateral {lat:.3} m, end {end:.3} m",
        head.to_degrees()
    );
    // Before the fix: 5.8 deg (and 6.5 deg in the episode); after it 2.5 deg.
    assert!(head < 3.5f64.to_radians(), "heading error {:.2} deg after the cusps", head.to_degrees());
    assert!(lat < 0.1 && end < 0.1, "lateral {lat:.3} m, end {end:.3} m");
}

fn noise_free_episode(seed: u64, task: TaskType, slot: u8) -> (Outcome, f64) {
    let cfg = EnvConfig::default();
    let scenario = Scenario::generate(&cfg, seed, task, slot).expect("scenario");
    let mut env = Env::with_scenario(cfg, &scenario).expect("env");
    let expert = ExpertConfig { epsilon: 0.0, ..ExpertConfig::default() };
    let mut pair = ExpertPair::new(&env, &expert, seed).expect("drivers");
    let res = drive(&mut env, &mut pair.ev, pair.ov.as_mut(), false, |_, _| {}).expect("episode").result;
    (res.outcome, res.duration_s)
}

#[test]
fn cusp_wheel_flip_heading_loss_episodes() {
    // The scenario seeds `seg-sim rollout` derived (type i S32: --seed 12, episode 0 of the
    // cell; type ii S28: --seed 11, episode 2).
    for (seed, task, slot) in
        [(13_691_101_894_566_389_166, TaskType::I, 32), (11_489_841_901_336_564_829, TaskType::Ii, 28)]
    {
        let (outcome, t) = noise_free_episode(seed, task, slot);
        assert_eq!(outcome, Outcome::Success, "type {} S{slot} seed {seed}: {outcome} after {t:.1} s", task.as_str());
    }
}
