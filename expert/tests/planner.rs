//! Hybrid A* must-shows (issue 3): collision-free paths into every slot S1..S32 from the
//! EV start region (footprint checked densely, uninflated, with the world's own parry2d
//! test), ending at the goal; the waiting-OV and OV cases; clear errors, never a hang.

use seg_expert::collision::Blocker;
use seg_expert::fixtures::{check_path, default_lot, ev_starts, ov_starts, parked_world, scenario_problems, slot_goal};
use seg_expert::hybrid_astar::SearchDirection;
use seg_expert::{Path, PlanError, Planner, PlannerConfig};
use seg_world::{Gear, Lot, Obb, ObstacleKind, Pose2, VehicleParams, World};
use std::time::{Duration, Instant};

/// Everything a returned path must satisfy.
fn assert_valid(
    world: &World,
    extra: &[Obb],
    params: &VehicleParams,
    planner: &Planner,
    path: &Path,
    start: &Pose2,
    goal: &Pose2,
    what: &str,
) {
    let first = path.points.first().expect("non-empty path");
    let last = path.points.last().expect("non-empty path");
    assert!(
        first.pose.distance(start) < 1e-9 && first.pose.yaw_error(start) < 1e-9,
        "{what}: does not start at the start"
    );
    assert!(
        last.pose.distance(goal) < 0.05 && last.pose.yaw_error(goal) < 1f64.to_radians(),
        "{what}: ends at {:?}, goal {goal:?}",
        last.pose
    );
    // In fact exactly (the planner snaps the analytic end, which is within rounding).
    assert!(last.pose.distance(goal) < 1e-9 && last.pose.yaw_error(goal) < 1e-9, "{what}: not exactly at the goal");
    if let Err(v) = check_path(world, extra, params, path, 0.05) {
        panic!("{what}: collides after point {} at {:?}", v.index, v.pose);
    }
    let step = planner.config().path_step_m;
    let kappa_max = planner.planning_steer_rad().tan() / params.wheelbase_m;
    for w in path.points.windows(2) {
        assert!(w[1].s_m > w[0].s_m, "{what}: s_m not increasing");
        assert!(w[0].pose.distance(&w[1].pose) <= step + 1e-6, "{what}: points too far apart");
        assert!((w[1].s_m - w[0].s_m) <= step + 1e-6);
    }
    for p in &path.points {
        assert!(p.curvature_1pm.abs() <= kappa_max + 1e-9, "{what}: curvature {} over the limit", p.curvature_1pm);
    }
    // Gear segments are what the tracker sees; each has at least one point.
    assert!(path.segments().iter().all(|s| !s.is_empty()));
    // The motion in each step matches its gear: moving forward along the heading or back.
    for w in path.points.windows(2) {
        let (a, b) = (w[0].pose, w[1].pose);
        let (s, c) = (a.yaw_rad + 0.5 * seg_world::wrap_angle(b.yaw_rad - a.yaw_rad)).sin_cos();
        let along = (b.x_m - a.x_m) * c + (b.y_m - a.y_m) * s;
        if along.abs() > 1e-6 {
            assert_eq!(
                along > 0.0,
                w[1].gear == Gear::Forward,
                "{what}: step against its gear: {:?} -> {:?}",
                w[0],
                w[1]
            );
        }
    }
}

fn setup() -> (Lot, VehicleParams, Planner) {
    let params = VehicleParams::default();
    let planner = Planner::new(PlannerConfig::default(), &params).expect("planner");
    (default_lot(), params, planner)
}

#[test]
fn every_slot_from_the_ev_start_region() {
    let (lot, params, mut planner) = setup();
    // Corners and centre of the start region (centres of the car, facing east).
    let starts = ev_starts(&lot, &params, 3, 3);
    let picks = [0usize, 2, 4, 6, 8];
    let mut worst = (Duration::ZERO, 0u8);
    for slot in 1..=32u8 {
        let world = parked_world(&lot, &params, &[slot], Some(1000 + u64::from(slot)));
        let goal = slot_goal(&lot, &params, slot).expect("slot");
        for &k in &picks {
            let start = starts[k];
            let t = Instant::now();
            let path = planner.plan(&world, &[], start, goal).unwrap_or_else(|e| panic!("S{slot} from {start:?}: {e}"));
            if t.elapsed() > worst.0 {
                worst = (t.elapsed(), slot);
            }
            assert_valid(&world, &[], &params, &planner, &path, &start, &goal, &format!("S{slot} from #{k}"));
        }
    }
    eprintln!("slowest plan: S{} in {:?} (debug-ish test profile)", worst.1, worst.0);
}

#[test]
fn world_scenarios_of_every_task_type() {
    // The world crate's own scenarios (jittered, some cars parked nose-out, random starts),
    // every plan an expert makes in them: 32 seeds, every slot once, types i, ii and iii.
    let cfg = seg_world::EnvConfig::default();
    let mut planner = Planner::new(PlannerConfig::default(), &cfg.vehicle).expect("planner");
    for seed in 0..32u64 {
        let slot = 1 + (seed * 7 % 32) as u8;
        for task in [seg_world::TaskType::I, seg_world::TaskType::Ii, seg_world::TaskType::Iii] {
            for p in scenario_problems(&cfg, 100 + seed, task, slot).expect("scenario") {
                let path =
                    planner.plan(&p.world, &p.extra, p.start, p.goal).unwrap_or_else(|e| panic!("{}: {e}", p.what));
                assert_valid(&p.world, &p.extra, &cfg.vehicle, &planner, &path, &p.start, &p.goal, &p.what);
            }
        }
    }
}

#[test]
fn replans_from_arbitrary_poses() {
    // After noise or a blocked path the expert replans from wherever the car is: any
    // heading in the aisle (some need a multi-point turn), or half backed out of the slot.
    let (lot, params, mut planner) = setup();
    let mut rng = seg_expert::fixtures::SplitMix(11);
    let exact = seg_expert::collision::FootprintShape::new(&params, 0.0);
    let mut done = 0;
    while done < 16 {
        let slot = 1 + (rng.next_u64() % 32) as u8;
        let world = parked_world(&lot, &params, &[slot], Some(rng.next_u64()));
        let goal = slot_goal(&lot, &params, slot).expect("slot");
        let start = if done % 4 == 3 {
            let g = goal.advanced(-rng.uniform(1.0, 4.0));
            Pose2::new(g.x_m + rng.uniform(-0.3, 0.3), g.y_m, g.yaw_rad + rng.uniform(-0.2, 0.2))
        } else {
            Pose2::new(rng.uniform(-5.0, 60.0), rng.uniform(-2.5, 2.5), rng.uniform(-3.1, 3.1))
        };
        let checker = seg_expert::collision::CollisionChecker::new(&world, &[]);
        if checker.collides(&exact.at_pose(&start)) {
            continue;
        }
        done += 1;
        let path = planner.plan(&world, &[], start, goal).unwrap_or_else(|e| panic!("S{slot} from {start:?}: {e}"));
        assert_valid(&world, &[], &params, &planner, &path, &start, &goal, &format!("replan S{slot} from {start:?}"));
    }
}

#[test]
fn every_slot_with_the_forward_search_too() {
    let (lot, params, _) = setup();
    let cfg = PlannerConfig { direction: SearchDirection::Forward, ..PlannerConfig::default() };
    let mut planner = Planner::new(cfg, &params).expect("planner");
    let start = ev_starts(&lot, &params, 3, 3)[4];
    for slot in (1..=32u8).step_by(3) {
        let world = parked_world(&lot, &params, &[slot], Some(u64::from(slot)));
        let goal = slot_goal(&lot, &params, slot).expect("slot");
        let path = planner.plan(&world, &[], start, goal).unwrap_or_else(|e| panic!("S{slot}: {e}"));
        assert_valid(&world, &[], &params, &planner, &path, &start, &goal, &format!("forward S{slot}"));
    }
}

/// The OV waiting at the east end of the aisle (types ii/iii), facing west.
fn waiting_ov_boxes(lot: &Lot, params: &VehicleParams) -> Vec<Obb> {
    let r = lot.ov_start_region();
    [[r.min[0], r.min[1]], [r.min[0], r.max[1]], [0.5 * (r.min[0] + r.max[0]), 0.0]]
        .iter()
        .map(|c| params.footprint(&params.rear_axle_from_center(&Pose2::new(c[0], c[1], r.yaw_rad))))
        .collect()
}

#[test]
fn ev_to_s15_s16_past_a_waiting_ov() {
    let (lot, params, mut planner) = setup();
    let starts = ev_starts(&lot, &params, 2, 2);
    for ov in waiting_ov_boxes(&lot, &params) {
        for slot in [15u8, 16] {
            let world = parked_world(&lot, &params, &[slot, 17], Some(u64::from(slot)));
            let goal = slot_goal(&lot, &params, slot).expect("slot");
            for start in &starts {
                let path = planner.plan(&world, &[ov], *start, goal).unwrap_or_else(|e| panic!("S{slot}: {e}"));
                assert_valid(&world, &[ov], &params, &planner, &path, start, &goal, &format!("S{slot} with OV"));
            }
        }
    }
}

#[test]
fn ov_to_s17_s18_from_the_ov_start_region() {
    let (lot, params, mut planner) = setup();
    for slot in [17u8, 18] {
        // The EV's slot (15 or 16) is empty too; the EV itself may be parked in it.
        let world = parked_world(&lot, &params, &[slot, 15, 16], Some(u64::from(slot)));
        let goal = slot_goal(&lot, &params, slot).expect("slot");
        for start in ov_starts(&lot, &params, 3, 3) {
            let path = planner.plan(&world, &[], start, goal).unwrap_or_else(|e| panic!("S{slot}: {e}"));
            assert_valid(&world, &[], &params, &planner, &path, &start, &goal, &format!("OV to S{slot}"));
        }
        // With the EV already parked in S16 (type ii: the EV went first).
        let ev_parked = params.footprint(&slot_goal(&lot, &params, 16).expect("slot"));
        let start = ov_starts(&lot, &params, 1, 1)[0];
        let path = planner.plan(&world, &[ev_parked], start, goal).unwrap_or_else(|e| panic!("S{slot}: {e}"));
        assert_valid(
            &world,
            &[ev_parked],
            &params,
            &planner,
            &path,
            &start,
            &goal,
            &format!("OV to S{slot}, EV in S16"),
        );
    }
}

#[test]
fn goal_in_collision_is_a_clear_error() {
    let (lot, params, mut planner) = setup();
    // S15 is occupied by a parked car.
    let world = parked_world(&lot, &params, &[], None);
    let goal = slot_goal(&lot, &params, 15).expect("slot");
    let start = ev_starts(&lot, &params, 1, 1)[0];
    let err = planner.plan(&world, &[], start, goal).expect_err("occupied slot");
    assert_eq!(
        err,
        PlanError::GoalInCollision { pose: goal, blocker: Blocker::World(ObstacleKind::ParkedCar { slot: 15 }) }
    );
    assert!(err.to_string().contains("the car parked in S15"), "{err}");
}

#[test]
fn start_in_collision_and_bad_poses_are_clear_errors() {
    let (lot, params, mut planner) = setup();
    let world = parked_world(&lot, &params, &[15], None);
    let goal = slot_goal(&lot, &params, 15).expect("slot");
    let on_car = slot_goal(&lot, &params, 14).expect("slot");
    let err = planner.plan(&world, &[], on_car, goal).expect_err("start on a car");
    assert!(
        matches!(
            err,
            PlanError::StartInCollision { blocker: Blocker::World(ObstacleKind::ParkedCar { slot: 14 }), .. }
        ),
        "{err}"
    );
    let outside = Pose2::new(200.0, 0.0, 0.0);
    let err = planner.plan(&world, &[], outside, goal).expect_err("outside");
    assert!(matches!(err, PlanError::StartInCollision { blocker: Blocker::OutOfBounds, .. }), "{err}");
    let start = ev_starts(&lot, &params, 1, 1)[0];
    let ov = Obb::new(Pose2::new(start.x_m + 1.0, start.y_m, 0.0), 1.0, 1.0);
    let err = planner.plan(&world, &[ov], start, goal).expect_err("start on the extra box");
    assert!(matches!(err, PlanError::StartInCollision { blocker: Blocker::Extra(0), .. }), "{err}");
    let err = planner.plan(&world, &[], Pose2::new(f64::NAN, 0.0, 0.0), goal).expect_err("NaN");
    assert!(matches!(err, PlanError::NonFinitePose { which: "start", .. }), "{err}");
}

#[test]
fn boxed_in_slot_is_unreachable_at_once() {
    let (lot, params, mut planner) = setup();
    let world = parked_world(&lot, &params, &[15], None);
    let goal = slot_goal(&lot, &params, 15).expect("slot");
    let s = lot.slot(15).expect("slot");
    // A barrier across the slot's mouth, from neighbour to neighbour.
    let barrier = Obb::from_aabb([s.center.x_m - 2.0, 3.55], [s.center.x_m + 2.0, 3.65]);
    let start = ev_starts(&lot, &params, 1, 1)[0];
    let err = planner.plan(&world, &[barrier], start, goal).expect_err("boxed in");
    assert!(matches!(err, PlanError::Unreachable { .. }), "{err}");
    // At once: before any search.
    assert_eq!(planner.last_stats().expansions, 0);
    assert!(err.to_string().contains("unreachable"), "{err}");
}

/// The impossible problem: a block fills the aisle in front of S15 up to 2.4 m from the
/// slot fronts. The rear axle (and the car, driving straight) fits along the corridor, so
/// the 2D grid sees a way in, but no car with a 4.3 m turning radius can turn into the
/// slot from there.
fn impossible_s15(lot: &Lot, params: &VehicleParams) -> (World, Obb, Pose2, Pose2) {
    let world = parked_world(lot, params, &[15], None);
    let goal = slot_goal(lot, params, 15).expect("slot");
    let s = lot.slot(15).expect("slot");
    let block = Obb::from_aabb([s.center.x_m - 9.0, -3.5], [s.center.x_m + 9.0, 3.5 - 2.4]);
    let start = ev_starts(lot, params, 1, 1)[0];
    (world, block, start, goal)
}

#[test]
fn kinematically_impossible_goal_fails_at_the_expansion_budget() {
    let params = VehicleParams::default();
    let lot = default_lot();
    let (world, block, start, goal) = impossible_s15(&lot, &params);
    // The budget is a node count: the error comes after exactly max_expansions + 1.
    for (budget, direction) in [(3_000, SearchDirection::Auto), (200, SearchDirection::Forward)] {
        let cfg = PlannerConfig { max_expansions: budget, direction, ..PlannerConfig::default() };
        let mut planner = Planner::new(cfg, &params).expect("planner");
        let err = planner.plan(&world, &[block], start, goal).expect_err("impossible");
        assert!(matches!(err, PlanError::NotFound { expansions, .. } if expansions == budget + 1), "{err}");
        assert!(err.to_string().contains("no path found within the search budget"), "{err}");
    }
}

#[test]
fn the_wall_clock_safety_net_is_its_own_error() {
    let params = VehicleParams::default();
    let lot = default_lot();
    let (world, block, start, goal) = impossible_s15(&lot, &params);
    // The default net is far above any plan: 30 s against milliseconds.
    assert!(PlannerConfig::default().max_time_s >= 10.0);
    // A net of 1 us fires at the first check (every 32 expansions), long before the
    // 50 000-expansion budget of this unsolvable problem is spent.
    let cfg = PlannerConfig { max_time_s: 1e-6, ..PlannerConfig::default() };
    let mut planner = Planner::new(cfg, &params).expect("planner");
    let err = planner.plan(&world, &[block], start, goal).expect_err("impossible");
    let PlanError::TimedOut { expansions, limit_s, .. } = err else { panic!("expected TimedOut, got {err}") };
    assert!(expansions < 50_000 && expansions.is_multiple_of(32), "{expansions}");
    assert!((limit_s - 1e-6).abs() < 1e-18);
    assert!(err.to_string().contains("planner.max_time_s"), "{err}");
}

/// A replan that needs thousands of expansions: the first of the seeded random replans
/// (as in `replans_from_arbitrary_poses`) above 1 000.
fn a_long_replan(lot: &Lot, params: &VehicleParams) -> (World, Pose2, Pose2, usize) {
    let mut planner = Planner::new(PlannerConfig::default(), params).expect("planner");
    let mut rng = seg_expert::fixtures::SplitMix(5);
    let exact = seg_expert::collision::FootprintShape::new(params, 0.0);
    for _ in 0..400 {
        let slot = 1 + (rng.next_u64() % 32) as u8;
        let world = parked_world(lot, params, &[slot], Some(rng.next_u64()));
        let goal = slot_goal(lot, params, slot).expect("slot");
        let start = Pose2::new(rng.uniform(-5.0, 60.0), rng.uniform(-2.5, 2.5), rng.uniform(-3.1, 3.1));
        if seg_expert::collision::CollisionChecker::new(&world, &[]).collides(&exact.at_pose(&start)) {
            continue;
        }
        if planner.plan(&world, &[], start, goal).is_ok() && planner.last_stats().expansions > 1_000 {
            return (world, start, goal, planner.last_stats().expansions);
        }
    }
    panic!("no replan above 1 000 expansions in 400 tries");
}

#[test]
fn the_same_problem_gives_the_same_plan_whatever_the_load_or_the_time_limit() {
    let params = VehicleParams::default();
    let lot = default_lot();
    let (world, start, goal, expansions) = a_long_replan(&lot, &params);
    let plan = |cfg: PlannerConfig, warm_up: bool| {
        let mut planner = Planner::new(cfg, &params).expect("planner");
        if warm_up {
            // Other plans first: caches and reused buffers in another state.
            for slot in [3u8, 30] {
                let w = parked_world(&lot, &params, &[slot], None);
                let g = slot_goal(&lot, &params, slot).expect("slot");
                planner.plan(&w, &[], ev_starts(&lot, &params, 1, 1)[0], g).expect("warm-up plan");
            }
        }
        let path = planner.plan(&world, &[], start, goal).expect("plan");
        (path, planner.last_stats().expansions)
    };
    let reference = plan(PlannerConfig::default(), false);
    assert_eq!(reference.1, expansions);
    assert_eq!(reference, plan(PlannerConfig::default(), true), "a warm planner planned differently");
    assert_eq!(reference, plan(PlannerConfig { max_time_s: 1e6, ..PlannerConfig::default() }, false));
    // Under load: three plans at once beside two threads that only burn the CPU.
    let stop = std::sync::atomic::AtomicBool::new(false);
    let results = std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                let mut x = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1));
                }
            });
        }
        let handles: Vec<_> = (0..3).map(|k| s.spawn(move || plan(PlannerConfig::default(), k % 2 == 1))).collect();
        let out: Vec<_> = handles.into_iter().map(|h| h.join().expect("planning thread")).collect();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        out
    });
    for (k, r) in results.iter().enumerate() {
        assert_eq!(*r, reference, "plan #{k} under load differs");
    }
}

#[test]
fn a_start_inside_the_margin_still_plans() {
    let (lot, params, mut planner) = setup();
    let world = parked_world(&lot, &params, &[15], None);
    let goal = slot_goal(&lot, &params, 15).expect("slot");
    // The EV stopped 5 cm from the front of the car parked in S12, facing east.
    let s12 = lot.slot(12).expect("slot");
    let start = Pose2::new(s12.center.x_m, 3.9 - 0.05 - 0.95, 0.0);
    let path = planner.plan(&world, &[], start, goal).expect("plan");
    let m = planner.last_stats().margin_m;
    assert!(m < 0.06 && m > 0.03, "margin {m}");
    // The check spacing shrank with the margin (the inflated samples still cover the car).
    let step = planner.last_stats().check_step_m;
    assert!(step < 0.06 && step > 0.01, "check step {step}");
    assert_valid(&world, &[], &params, &planner, &path, &start, &goal, "near-car start");
}

#[test]
fn start_equal_to_goal_is_a_one_point_path() {
    let (lot, params, mut planner) = setup();
    let world = parked_world(&lot, &params, &[15], None);
    let goal = slot_goal(&lot, &params, 15).expect("slot");
    let path = planner.plan(&world, &[], goal, goal).expect("plan");
    assert_eq!(path.points.len(), 1);
    assert_eq!(path.length_m(), 0.0);
}
