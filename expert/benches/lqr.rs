//! Tracking benchmark: time of one LQR control step. Prints
//! - the backward Riccati pass alone (4 states, 2 inputs, default horizon),
//! - `Tracker::step` (projection, horizon rollout, Riccati, action) in closed loop on a
//!   hand-made path with a cusp,
//! - `ExpertDriver::act` while tracking (the above plus the replan checks, the blocked-path
//!   check against another car and the noise draw), in closed loop after the first plan,
//!
//! each as median / p95 / max over all control steps, in microseconds.
//!
//! Run: `cargo bench -p seg-expert --bench lqr`.

use seg_common::bench::{self, Summary};
use seg_expert::driver::{DriverInput, DriverStatus, ExpertConfig, ExpertDriver, OtherVehicle, Priority};
use seg_expert::lqr::{HorizonPoint, LqrWeights, TrackingModel, solve_finite_horizon};
use seg_expert::{PathBuilder, TrackPhase, Tracker, TrackerConfig};
use seg_world::grid::ActionGrid;
use seg_world::vehicle::substep;
use seg_world::{Action, Gear, Lot, LotConfig, Pose2, VehicleParams, VehicleState, World};
use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

fn summary(name: &str, us: &[f64]) {
    let s = Summary::of(us);
    println!("{name:<44} n = {:>6}   median {:>7.2} us   p95 {:>7.2} us   max {:>8.2} us", s.n, s.median, s.p95, s.max);
}

fn step_car(params: &VehicleParams, st: &mut VehicleState, a: Action) {
    for _ in 0..10 {
        substep(params, st, a, 0.01);
    }
}

fn bench_riccati(cfg: &TrackerConfig, params: &VehicleParams) {
    let model = TrackingModel { wheelbase_m: params.wheelbase_m, dt_s: cfg.dt_s, weights: LqrWeights::default() };
    let refs: Vec<HorizonPoint> = (0..=cfg.horizon_steps)
        .map(|k| {
            let kappa = if k < 8 { 0.0 } else { 0.2 };
            HorizonPoint { speed_mps: 1.5, curvature_1pm: kappa, steer_rad: (params.wheelbase_m * kappa).atan() }
        })
        .collect();
    let mut times = Vec::new();
    for _ in 0..20_000 {
        let t = Instant::now();
        let stages: Vec<_> = refs.windows(2).map(|w| model.stage(&w[0], &w[1])).collect();
        let sol = solve_finite_horizon(black_box(&stages), &model.terminal());
        black_box(&sol);
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    summary(&format!("Riccati pass (N = {}, 4x2)", cfg.horizon_steps), &times);
}

fn bench_tracker(cfg: &TrackerConfig, params: &VehicleParams) {
    let rmin = params.min_turning_radius_m();
    let path = PathBuilder::new(Pose2::default())
        .straight(10.0, Gear::Forward)
        .arc(1.2 * rmin, std::f64::consts::FRAC_PI_2, Gear::Forward)
        .arc(-1.2 * rmin, std::f64::consts::FRAC_PI_2, Gear::Reverse)
        .straight(3.0, Gear::Reverse)
        .build();
    let grid = ActionGrid::default();
    let mut times = Vec::new();
    for _ in 0..20 {
        let Ok(mut tr) = Tracker::new(path.clone(), cfg, params, 0.0) else {
            println!("tracker: invalid path");
            return;
        };
        let mut st = VehicleState::at_rest(Pose2::default());
        for _ in 0..600 {
            let t = Instant::now();
            let out = tr.step(black_box(&st));
            times.push(t.elapsed().as_secs_f64() * 1e6);
            let Ok(out) = out else { break };
            if out.phase == TrackPhase::Done {
                break;
            }
            step_car(params, &mut st, grid.project(out.proposal).1);
        }
    }
    summary("Tracker::step (closed loop, cusp path)", &times);
}

fn bench_driver(params: &VehicleParams) {
    let Ok(lot) = Lot::new(LotConfig::default()) else {
        println!("driver: default lot invalid");
        return;
    };
    let world = Arc::new(World::new(lot, &[]));
    let Ok(slot) = world.lot().slot(6) else { return };
    let goal = params.rear_axle_from_center(&slot.center);
    let cfg = ExpertConfig { epsilon: 0.0, ..ExpertConfig::default() };
    // A waiting car at the east end: the blocked-path check runs every tick.
    let ovr = world.lot().ov_start_region();
    let oc = ovr.lerp(0.5, 0.5);
    let other_state = VehicleState::at_rest(params.rear_axle_from_center(&Pose2::new(oc[0], oc[1], ovr.yaw_rad)));
    let other = OtherVehicle { state: other_state, footprint: params.footprint(&other_state.pose), parked: false };
    let mut times = Vec::new();
    for _ in 0..10 {
        let Ok(mut d) = ExpertDriver::new(cfg.clone(), params, world.clone(), goal, Priority::Go, 0) else {
            println!("driver: invalid configuration");
            return;
        };
        let region = world.lot().ev_start_region();
        let c = region.lerp(0.1, 0.5);
        let mut st = VehicleState::at_rest(params.rear_axle_from_center(&Pose2::new(c[0], c[1], region.yaw_rad)));
        for tick in 0..600 {
            let input = DriverInput { tick, time_s: f64::from(tick) * 0.1, own: st, other: Some(other) };
            let t = Instant::now();
            let out = d.act(black_box(&input));
            let us = t.elapsed().as_secs_f64() * 1e6;
            // Only ticks that tracked (not the planning tick).
            if out.status == DriverStatus::Tracking && tick > 0 {
                times.push(us);
            }
            if out.status == DriverStatus::Done {
                break;
            }
            step_car(params, &mut st, out.executed);
        }
    }
    summary("ExpertDriver::act while tracking", &times);
}

fn main() {
    if !bench::bench_mode("lqr", "cargo bench -p seg-expert --bench lqr") {
        return;
    }
    let params = VehicleParams::default();
    let cfg = TrackerConfig::default();
    println!("LQR control step (horizon {} steps, dt {} s):", cfg.horizon_steps, cfg.dt_s);
    bench_riccati(&cfg, &params);
    bench_tracker(&cfg, &params);
    bench_driver(&params);
}
