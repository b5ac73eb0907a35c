//! Driver tests: the waiting rule, replanning, failures and noise, with the real planner
//! in an empty lot (or fakes around it) and the real vehicle model.

use super::*;
use seg_world::vehicle::substep;
use seg_world::{Lot, LotConfig};
use std::cell::RefCell;
use std::rc::Rc;

fn empty_world() -> Arc<World> {
    Arc::new(World::new(Lot::new(LotConfig::default()).expect("lot"), &[]))
}

/// A rear-axle start pose in the lot's EV start region (west end, facing east).
fn ev_start(world: &World, u: f64, v: f64) -> Pose2 {
    let r = world.lot().ev_start_region();
    let c = r.lerp(u, v);
    VehicleParams::default().rear_axle_from_center(&Pose2::new(c[0], c[1], r.yaw_rad))
}

fn slot_goal(world: &World, slot: u8) -> Pose2 {
    let params = VehicleParams::default();
    params.rear_axle_from_center(&world.lot().slot(slot).expect("slot").center)
}

/// The real planner, recording the obstacles of every call.
#[derive(Debug)]
struct Recording {
    inner: Planner,
    calls: Rc<RefCell<Vec<Vec<Obb>>>>,
}

impl PathPlanner for Recording {
    type Error = PlanError;
    fn plan(&mut self, world: &World, extra: &[Obb], start: Pose2, goal: Pose2) -> Result<Path, PlanError> {
        self.calls.borrow_mut().push(extra.to_vec());
        self.inner.plan(world, extra, start, goal)
    }
}

/// A planner that always fails.
#[derive(Debug)]
struct Failing(Rc<RefCell<u32>>);

impl PathPlanner for Failing {
    type Error = PlanError;
    fn plan(&mut self, _: &World, _: &[Obb], start: Pose2, goal: Pose2) -> Result<Path, PlanError> {
        *self.0.borrow_mut() += 1;
        Err(PlanError::Unreachable { start, goal })
    }
}

fn recording() -> (Recording, Rc<RefCell<Vec<Vec<Obb>>>>) {
    let calls = Rc::new(RefCell::new(Vec::new()));
    let inner = Planner::new(PlannerConfig::default(), &VehicleParams::default()).expect("planner");
    (Recording { inner, calls: calls.clone() }, calls)
}

fn noise_free() -> ExpertConfig {
    ExpertConfig { epsilon: 0.0, ..ExpertConfig::default() }
}

fn step(params: &VehicleParams, st: &mut VehicleState, a: Action) {
    for _ in 0..10 {
        substep(params, st, a, 0.01);
    }
}

fn input(tick: u32, own: VehicleState, other: Option<OtherVehicle>) -> DriverInput {
    DriverInput { tick, time_s: f64::from(tick) * 0.1, own, other }
}

/// A `WaitForOther` driver with `cfg` and a recording planner, heading for slot 3 of an
/// empty lot; the car at rest at its start; the other car at rest 20 m east, facing west.
struct Waiting {
    params: VehicleParams,
    d: ExpertDriver<Recording>,
    calls: Rc<RefCell<Vec<Vec<Obb>>>>,
    own: VehicleState,
    other: VehicleState,
}

fn waiting(cfg: ExpertConfig) -> Waiting {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 3);
    let (planner, calls) = recording();
    let d = ExpertDriver::with_planner(planner, cfg, &params, world.clone(), goal, Priority::WaitForOther, 1)
        .expect("driver");
    let own = VehicleState::at_rest(ev_start(&world, 0.0, 0.5));
    let other = VehicleState::at_rest(Pose2::new(20.0, 0.0, std::f64::consts::PI));
    Waiting { params, d, calls, own, other }
}

#[test]
fn waits_with_zero_speed_until_the_other_has_parked() {
    let Waiting { params, mut d, calls, mut own, mut other } = waiting(noise_free());
    let start = own;
    // The other car drives around (not parked) for 8 s.
    for tick in 0..80 {
        step(&params, &mut other, Action::new(0.3, 0.0, 1.0));
        let o = OtherVehicle { state: other, footprint: params.footprint(&other.pose), parked: false };
        let out = d.act(&input(tick, own, Some(o)));
        assert_eq!(out.status, DriverStatus::Waiting);
        assert_eq!(out.executed.accel, -1.0);
        assert!(!out.noise);
        step(&params, &mut own, out.executed);
        assert_eq!(own.speed_mps, 0.0);
    }
    assert_eq!(own.pose, start.pose);
    assert!(calls.borrow().is_empty(), "no planning while waiting");
    // Parked: plans once, with the parked car (inflated) as an obstacle, and drives.
    let o = OtherVehicle { state: other, footprint: params.footprint(&other.pose), parked: true };
    let mut moved = false;
    for tick in 80..120 {
        let out = d.act(&input(tick, own, Some(o)));
        step(&params, &mut own, out.executed);
        moved |= own.speed_mps > 0.1;
        assert_ne!(out.status, DriverStatus::Failed, "{:?}", d.last_error());
    }
    assert!(moved);
    let calls = calls.borrow();
    assert_eq!(calls.len(), 1);
    let want = o.footprint.inflated(d.config().other_inflation_m);
    assert_eq!(calls[0], vec![want]);
    assert!(d.path().is_some());
}

#[test]
fn waiting_driver_drives_until_the_other_moves_then_yields_and_plans_afresh() {
    let Waiting { params, mut d, calls, mut own, mut other } = waiting(noise_free());
    let seen = |s: &VehicleState, parked| OtherVehicle { state: *s, footprint: params.footprint(&s.pose), parked };
    // The other car stands still: the driver plans at once and sets off.
    for tick in 0..5 {
        let out = d.act(&input(tick, own, Some(seen(&other, false))));
        assert_eq!(out.status, DriverStatus::Tracking, "tick {tick}");
        step(&params, &mut own, out.executed);
    }
    assert!(own.speed_mps > 0.05, "it moved off: {own:?}");
    assert_eq!(calls.borrow().len(), 1);
    // The other car moves: the driver yields, brakes to a standstill and holds.
    for tick in 5..60 {
        step(&params, &mut other, Action::new(0.3, 0.0, 1.0));
        let out = d.act(&input(tick, own, Some(seen(&other, false))));
        assert_eq!(out.status, DriverStatus::Waiting, "tick {tick}");
        assert_eq!(out.executed.accel, -1.0);
        step(&params, &mut own, out.executed);
    }
    assert_eq!(own.speed_mps, 0.0);
    assert!(d.path().is_none(), "the stale path is dropped");
    // Even standing still again, the other car keeps its right of way until it parks.
    let out = d.act(&input(60, own, Some(seen(&VehicleState::at_rest(other.pose), false))));
    assert_eq!(out.status, DriverStatus::Waiting);
    // Parked: it plans anew, around the parked car, and drives.
    let parked = seen(&VehicleState::at_rest(other.pose), true);
    let mut moved = false;
    for tick in 61..100 {
        let out = d.act(&input(tick, own, Some(parked)));
        step(&params, &mut own, out.executed);
        moved |= own.speed_mps > 0.1;
    }
    assert!(moved);
    let calls = calls.borrow();
    assert_eq!(calls.len(), 2);
    assert_eq!(calls[1], vec![parked.footprint.inflated(d.config().other_inflation_m)]);
}

#[test]
fn without_yield_on_motion_a_waiting_driver_holds_from_the_first_tick() {
    let Waiting { params, mut d, calls, own, other } =
        waiting(ExpertConfig { yield_on_motion_mps: None, ..noise_free() });
    for tick in 0..20 {
        let o = OtherVehicle { state: other, footprint: params.footprint(&other.pose), parked: false };
        let out = d.act(&input(tick, own, Some(o)));
        assert_eq!(out.status, DriverStatus::Waiting);
    }
    assert!(calls.borrow().is_empty());
    let bad = ExpertConfig { yield_on_motion_mps: Some(0.0), ..noise_free() };
    assert!(matches!(bad.validate(), Err(ExpertError::Config(m)) if m.contains("yield_on_motion_mps")));
}

#[test]
fn go_driver_parks_in_an_empty_lot_and_holds() {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 5);
    let mut d = ExpertDriver::new(noise_free(), &params, world.clone(), goal, Priority::Go, 3).expect("driver");
    let mut own = VehicleState::at_rest(ev_start(&world, 0.1, 0.7));
    let mut done_at = None;
    for tick in 0..450 {
        let out = d.act(&input(tick, own, None));
        assert_ne!(out.status, DriverStatus::Failed, "{:?}", d.last_error());
        step(&params, &mut own, out.executed);
        assert!(world.first_collision(&params.footprint(&own.pose)).is_none(), "collision at tick {tick}");
        if out.status == DriverStatus::Done && done_at.is_none() {
            done_at = Some(tick);
        }
    }
    let done_at = done_at.expect("reached the goal");
    eprintln!(
        "empty lot S5: done after {:.1} s, position error {:.3} m, yaw error {:.2} deg, replans {}",
        f64::from(done_at) * 0.1,
        own.pose.distance(&goal),
        own.pose.yaw_error(&goal).to_degrees(),
        d.replans()
    );
    assert!(own.pose.distance(&goal) < 0.2 && own.pose.yaw_error(&goal) < 3f64.to_radians());
    assert_eq!(own.speed_mps, 0.0);
}

#[test]
fn planning_failures_end_in_failed_without_panicking() {
    let world = empty_world();
    let params = VehicleParams::default();
    let count = Rc::new(RefCell::new(0));
    let cfg = ExpertConfig { max_plan_attempts: 3, plan_retry_interval_ticks: 4, ..noise_free() };
    let mut d = ExpertDriver::with_planner(
        Failing(count.clone()),
        cfg,
        &params,
        world.clone(),
        Pose2::new(5.0, 0.0, 0.0),
        Priority::Go,
        0,
    )
    .expect("driver");
    let own = VehicleState::at_rest(ev_start(&world, 0.1, 0.5));
    let mut statuses = Vec::new();
    for tick in 0..40 {
        let out = d.act(&input(tick, own, None));
        assert_eq!(out.executed.accel, -1.0);
        statuses.push(out.status);
    }
    assert_eq!(*count.borrow(), 3, "bounded retries");
    assert_eq!(statuses.last(), Some(&DriverStatus::Failed));
    assert!(statuses[..8].iter().all(|&s| s == DriverStatus::Planning), "{statuses:?}");
    assert!(d.last_error().is_some_and(|e| e.contains("unreachable")), "{:?}", d.last_error());
}

#[test]
fn noisy_actions_are_reproducible_per_seed_and_recovered_from() {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 2);
    let run = |seed: u64| {
        let cfg = ExpertConfig { epsilon: 0.2, ..ExpertConfig::default() };
        let mut d = ExpertDriver::new(cfg, &params, world.clone(), goal, Priority::Go, seed).expect("driver");
        let mut own = VehicleState::at_rest(ev_start(&world, 0.1, 0.5));
        let mut outs = Vec::new();
        for tick in 0..450 {
            let out = d.act(&input(tick, own, None));
            step(&params, &mut own, out.executed);
            outs.push(out);
        }
        (outs, own, d.replans())
    };
    let (a, end_a, replans) = run(11);
    let (b, _, _) = run(11);
    let (c, _, _) = run(12);
    assert_eq!(a, b, "same seed, same episode");
    assert_ne!(a, c);
    let noisy = a.iter().filter(|o| o.noise).count();
    assert!((60..=120).contains(&noisy), "about 20% of 450 ticks: {noisy}");
    for o in a.iter().filter(|o| !o.noise) {
        assert_eq!((o.executed_index, o.executed), (o.expert_index, o.expert_action));
    }
    let last = a.last().expect("ticks");
    eprintln!(
        "noisy (eps 0.2) S2: status {:?}, position error {:.3} m, yaw {:.2} deg, replans {replans}, noisy ticks {noisy}",
        last.status,
        end_a.pose.distance(&goal),
        end_a.pose.yaw_error(&goal).to_degrees()
    );
    assert_eq!(last.status, DriverStatus::Done);
    assert!(end_a.pose.distance(&goal) < 0.5, "{:?}", end_a.pose);
}

#[test]
fn hold_noise_holds_actions_and_the_expert_still_parks() {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 2);
    let run = |hold: Option<HoldNoise>| {
        let cfg = ExpertConfig { epsilon: 0.2, hold_noise: hold, ..ExpertConfig::default() };
        let mut d = ExpertDriver::new(cfg, &params, world.clone(), goal, Priority::Go, 11).expect("driver");
        let mut own = VehicleState::at_rest(ev_start(&world, 0.1, 0.5));
        let mut outs = Vec::new();
        for tick in 0..600 {
            let out = d.act(&input(tick, own, None));
            step(&params, &mut own, out.executed);
            outs.push(out);
        }
        (outs, own)
    };
    let hold = HoldNoise { rate: 0.05, ticks: 8 };
    let (plain, _) = run(None);
    let (a, end) = run(Some(hold));
    assert_eq!(a, run(Some(hold)).0, "same seed, same bursts");
    assert_ne!(a, plain);
    // Held runs: a tick executing the previous tick's action against the expert's.
    let held = a.windows(2).filter(|w| w[1].executed_index == w[0].executed_index && w[1].noise).count();
    let held_plain = plain.windows(2).filter(|w| w[1].executed_index == w[0].executed_index && w[1].noise).count();
    assert!(held > 3 * held_plain.max(5), "held ticks {held} against {held_plain} without bursts");
    let last = a.last().expect("ticks");
    assert_eq!(last.status, DriverStatus::Done, "the expert recovers from the bursts");
    assert!(end.pose.distance(&goal) < 0.5, "{:?}", end.pose);
    assert!(
        ExpertDriver::new(
            ExpertConfig { hold_noise: Some(HoldNoise { rate: 0.1, ticks: 0 }), ..ExpertConfig::default() },
            &params,
            world.clone(),
            goal,
            Priority::Go,
            1
        )
        .is_err(),
        "a burst of 0 ticks is refused"
    );
}

#[test]
fn a_blocked_path_stops_the_car_and_replans_around_the_obstacle() {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 12);
    let (planner, calls) = recording();
    let mut d = ExpertDriver::with_planner(planner, noise_free(), &params, world.clone(), goal, Priority::Go, 0)
        .expect("driver");
    let mut own = VehicleState::at_rest(ev_start(&world, 0.1, 0.5));
    // Nothing in the way for the first 3 s.
    for tick in 0..30 {
        let out = d.act(&input(tick, own, None));
        step(&params, &mut own, out.executed);
    }
    assert_eq!(d.status(), DriverStatus::Tracking);
    // A car appears on the path, its rear axle 9 m ahead (its tail ~5 m before our nose).
    let path = d.path().expect("path").clone();
    let near = d.tracker().expect("tracker").nearest_point();
    let s_near = path.points[near].s_m;
    let ahead = path.points.iter().find(|p| p.s_m > s_near + 9.0).expect("path ahead").pose;
    let blocker = VehicleState::at_rest(ahead);
    assert!(!params.footprint(&own.pose).intersects(&params.footprint(&blocker.pose)));
    let other = OtherVehicle { state: blocker, footprint: params.footprint(&blocker.pose), parked: false };
    let mut saw_planning = false;
    for tick in 30..450 {
        let out = d.act(&input(tick, own, Some(other)));
        saw_planning |= out.status == DriverStatus::Planning;
        step(&params, &mut own, out.executed);
        assert!(!params.footprint(&own.pose).intersects(&other.footprint), "drove into the other car at tick {tick}");
        assert_ne!(out.status, DriverStatus::Failed, "{:?}", d.last_error());
    }
    assert!(saw_planning);
    assert!(d.replans() >= 1);
    let calls = calls.borrow();
    assert!(calls.len() >= 2 && calls[1].len() == 1, "replanned with the other car: {calls:?}");
    assert_eq!(d.status(), DriverStatus::Done, "{:?}", d.last_error());
}

#[test]
fn a_large_tracking_error_triggers_a_replan() {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 8);
    let mut d = ExpertDriver::new(noise_free(), &params, world.clone(), goal, Priority::Go, 0).expect("driver");
    let mut own = VehicleState::at_rest(ev_start(&world, 0.1, 0.5));
    for tick in 0..20 {
        let out = d.act(&input(tick, own, None));
        step(&params, &mut own, out.executed);
    }
    assert_eq!(d.replans(), 0);
    // Knocked 0.8 m sideways.
    own.pose.y_m += 0.8;
    let out = d.act(&input(20, own, None));
    assert_eq!(out.status, DriverStatus::Planning);
    assert_eq!(out.executed.accel, -1.0);
    for tick in 21..500 {
        let out = d.act(&input(tick, own, None));
        step(&params, &mut own, out.executed);
    }
    assert_eq!(d.replans(), 1);
    assert_eq!(d.status(), DriverStatus::Done);
    assert!(own.pose.distance(&goal) < 0.2);
}

#[test]
fn config_defaults_round_trip_and_unknown_keys_are_rejected() {
    let cfg = ExpertConfig::default();
    cfg.validate().expect("defaults are valid");
    let text = toml::to_string(&cfg).expect("serialise");
    let back: ExpertConfig = toml::from_str(&text).expect("parse");
    assert_eq!(back, cfg);
    let partial: ExpertConfig = toml::from_str("epsilon = 0.0\n[tracker]\nhorizon_steps = 12\n").expect("partial");
    assert_eq!(partial.tracker.horizon_steps, 12);
    assert_eq!(partial.epsilon, 0.0);
    let err = toml::from_str::<ExpertConfig>("epsilom = 0.1\n").expect_err("typo");
    assert!(err.to_string().contains("epsilom"), "{err}");
    let bad = ExpertConfig { epsilon: 1.2, ..ExpertConfig::default() };
    assert!(bad.validate().is_err());
}

/// The expert drives the first 3 s toward slot 3 of an empty lot, then another driver
/// holds full left lock and some throttle for 1.5 s while the expert only labels. The
/// outputs of those 1.5 s and the driver's replans.
fn labelled_off_its_path(cfg: ExpertConfig) -> (Vec<ExpertOutput>, u32) {
    let world = empty_world();
    let params = VehicleParams::default();
    let goal = slot_goal(&world, 3);
    let (planner, _) = recording();
    let mut d =
        ExpertDriver::with_planner(planner, cfg, &params, world.clone(), goal, Priority::Go, 1).expect("driver");
    let mut own = VehicleState::at_rest(ev_start(&world, 0.0, 0.5));
    for tick in 0..30 {
        let out = d.act(&input(tick, own, None));
        step(&params, &mut own, out.executed);
    }
    assert!(own.speed_mps > 0.5, "the expert set off: {own:?}");
    let mut labels = Vec::new();
    for tick in 30..45 {
        labels.push(d.act(&input(tick, own, None)));
        step(&params, &mut own, Action::new(0.3, 1.0, 1.0));
        assert!(own.speed_mps.abs() > d.config().tracker.stop_speed_mps, "the other driver keeps moving");
    }
    (labels, d.replans())
}

#[test]
fn a_labeller_replans_from_the_moving_car_another_driver_drives() {
    // The driving expert's rule: stop, then plan. The car never stops, so from the
    // deviation on every label is "full brake" and no replan comes.
    let (labels, replans) = labelled_off_its_path(noise_free());
    let planning: Vec<_> = labels.iter().filter(|o| o.status == DriverStatus::Planning).collect();
    assert!(!planning.is_empty(), "the car strayed far enough to need a new plan");
    assert!(planning.iter().all(|o| o.expert_action.accel == -1.0), "brakes while it waits to stand");
    assert_eq!(replans, 0);
    // Replanning from the moving car (at the driving expert's thresholds): a new path at
    // once, every label a tracking one.
    let moving =
        ExpertConfig { replan_lateral_error_m: 0.5, replan_heading_error_deg: 20.0, ..ExpertConfig::labeller() };
    let (labels, replans) = labelled_off_its_path(moving);
    assert!(replans >= 1, "no replan");
    assert!(labels.iter().all(|o| o.status == DriverStatus::Tracking), "{:?}", labels.iter().map(|o| o.status));
    assert!(labels.iter().any(|o| o.expert_action.accel > -1.0), "every label brakes");
    // The labeller keeps its plan this close to it (0.8 m, 38 degrees off at the end):
    // no replan, its labels the tracker's way back to the path.
    let (labels, replans) = labelled_off_its_path(ExpertConfig::labeller());
    assert_eq!(replans, 0);
    assert!(labels.iter().all(|o| o.status == DriverStatus::Tracking && o.tracking.is_some()));
}

#[test]
fn overrides_replace_nested_fields_and_bad_ones_are_named() {
    let table = |text: &str| -> toml::Table { toml::from_str(text).expect("toml") };
    let base = ExpertConfig { epsilon: 0.2, ..ExpertConfig::default() };
    let cfg = base
        .with_overrides(&table("[tracker.profile]\ndecel_mps2 = 0.8\n[planner]\nsafety_margin_m = 0.2"))
        .expect("overrides");
    assert_eq!(cfg.tracker.profile.decel_mps2, 0.8);
    assert_eq!(cfg.planner.safety_margin_m, 0.2);
    assert_eq!(cfg.epsilon, 0.2, "fields not named keep their values");
    assert_eq!(cfg.tracker.profile.cruise_forward_mps, base.tracker.profile.cruise_forward_mps);
    assert_eq!(base.with_overrides(&toml::Table::new()).expect("none"), base);
    let unknown = base.with_overrides(&table("[tracker.profile]\ndecel = 0.8")).expect_err("unknown key");
    assert!(unknown.to_string().contains("decel"), "{unknown}");
    let bad = base.with_overrides(&table("[tracker.profile]\ndecel_mps2 = -1.0")).expect_err("bad value");
    assert!(bad.to_string().contains("decel_mps2"), "{bad}");
    let planner = base.with_overrides(&table("[planner]\nsafety_margin_m = -0.1")).expect_err("bad planner value");
    assert!(planner.to_string().contains("safety_margin_m"), "{planner}");
}
