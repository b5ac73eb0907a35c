//! Must-show "collisions": a car driven into each kind of obstacle (wall, parked car, the
//! other vehicle), at full and at low speed, is detected at the first contact: the
//! reported sub-step is the first one whose footprint overlaps, checked against the
//! analytic contact time of a straight run from rest. A car exactly in an empty slot is
//! not in collision.

// A test crate: clippy.toml allows unwrap in #[test] fns only, not in the helpers here.
#![allow(clippy::unwrap_used)]

mod common;

use common::{env_with, exact_scenario, slot_center, speed_after, straight_contact_distance, time_to_cover};
use seg_world::{Action, Agent, EnvConfig, Obb, ObstacleKind, Outcome, Pose2, Scenario, TaskType};
use std::f64::consts::{FRAC_PI_2, PI};

/// Full throttle: reaches the 2.5 m/s limit after 1.5625 m.
const FULL: f64 = 1.0;
/// A crawl: 0.2 m/s^2, about 0.35 m/s after 0.3 m.
const SLOW: f64 = 0.1;

#[derive(Debug)]
struct Case {
    name: &'static str,
    scenario: Scenario,
    /// Which car drives (the other holds) and with what throttle; both for head-on.
    ev_accel: f64,
    ov_accel: Option<f64>,
    agent: Agent,
    with: ObstacleKind,
    /// The obstacle box, for the analytic contact distance.
    obstacle: Obb,
    /// Whether the obstacle (the other car) closes in at the same rate.
    head_on: bool,
}

fn check(cfg: &EnvConfig, case: &Case) {
    let mut env = env_with(cfg, &case.scenario);
    let v = &cfg.vehicle;
    let mover = match case.agent {
        Agent::Ego => env.ev_footprint(),
        Agent::Ov => env.ov_footprint().unwrap(),
    };
    let gap = straight_contact_distance(&mover, &case.obstacle);
    assert!(gap > 0.0, "{}: starts in contact", case.name);
    let frac = match case.agent {
        Agent::Ego => case.ev_accel,
        Agent::Ov => case.ov_accel.unwrap(),
    };
    // Head-on with equal throttle: each car covers half the gap.
    let own = if case.head_on { 0.5 * gap } else { gap };
    let t_contact = time_to_cover(own, frac, v.max_accel_mps2, v.max_speed_mps);
    let v_contact = speed_after(own, frac, v.max_accel_mps2, v.max_speed_mps);

    let ev_a = Action::new(case.ev_accel, 0.0, 1.0);
    let ov_a = case.ov_accel.map(|a| Action::new(a, 0.0, 1.0));
    let mut status = env.status().clone();
    while !env.done() {
        status = env.step(ev_a, ov_a);
        assert!(env.tick() < 1000, "{}: no collision", case.name);
    }
    assert_eq!(status.done, Some(Outcome::Collision), "{}: {status:?}", case.name);
    let c = status.collision.unwrap();
    assert_eq!((c.agent, c.with), (case.agent, case.with), "{}", case.name);
    let h = cfg.dt_s / f64::from(cfg.substeps);
    // f32 narrow phase: allow 1e-4 m of slack, expressed in time.
    let tol = 1e-4 / v_contact;
    assert!(
        c.time_s >= t_contact - tol && c.time_s <= t_contact + h + tol,
        "{}: detected at {} s, analytic first contact at {} s (sub-step {h} s)",
        case.name,
        c.time_s,
        t_contact
    );
    // The cars stopped where they touched: the footprints overlap, with at most one
    // sub-step of travel (2.5 cm at full speed) of penetration.
    let (ev, ov) = (env.ev_footprint(), env.ov_footprint());
    let moved = match case.agent {
        Agent::Ego => ev,
        Agent::Ov => ov.unwrap(),
    };
    let obstacle_now = if case.head_on || matches!(case.with, ObstacleKind::Vehicle(_)) {
        match case.agent {
            Agent::Ego => ov.unwrap(),
            Agent::Ov => ev,
        }
    } else {
        case.obstacle
    };
    assert!(moved.intersects(&obstacle_now), "{}: no overlap at the reported sub-step", case.name);
    let speed = match case.agent {
        Agent::Ego => env.ev().speed_mps,
        Agent::Ov => env.ov().unwrap().speed_mps,
    };
    assert!(
        (speed - v_contact).abs() < 2.0 * frac * v.max_accel_mps2 * h + 1e-9,
        "{}: speed {speed} vs {v_contact}",
        case.name
    );
    if frac == FULL {
        assert!((speed - v.max_speed_mps).abs() < 1e-12, "{}: not at full speed ({speed})", case.name);
    }
    let result = env.episode_result().unwrap();
    assert_eq!(result.outcome, Outcome::Collision);
    assert_eq!(result.collision, Some(c));
    let expected_penalty = if case.agent == Agent::Ego { -cfg.reward.c_collision } else { 0.0 };
    assert_eq!(status.reward.collision, expected_penalty, "{}", case.name);
}

fn center_with_gap_ahead(face_x: f64, gap: f64, half_length: f64) -> f64 {
    face_x - gap - half_length
}

#[test]
fn walls_parked_cars_and_the_other_vehicle_at_full_and_low_speed() {
    let cfg = EnvConfig::default();
    let v = &cfg.vehicle;
    let hl = 0.5 * v.length_m;
    let lot = seg_world::Lot::new(cfg.lot.clone()).unwrap();
    let c = &cfg.lot;
    let aisle = 0.5 * c.aisle_width_m;
    let west_wall_face = -c.aisle_extension_west_m;
    let east_wall_face = c.row_length_m() + c.aisle_extension_east_m;
    let back_wall_face = aisle + c.slot_depth_m;
    let wall_with_face =
        |pt: [f64; 2]| -> Obb { *lot.walls().iter().find(|w| w.contains_point(pt)).expect("a wall at the face point") };
    let s14 = slot_center(&cfg, 14);
    let s15 = slot_center(&cfg, 15);
    let far_ev = Pose2::new(-5.0, 0.0, 0.0);
    let mut cases = Vec::new();

    for (frac, gap) in [(FULL, 4.0), (SLOW, 0.3)] {
        // 1. West end wall, EV heading west.
        let ev = Pose2::new(-center_with_gap_ahead(-west_wall_face, gap, hl), 0.4, PI);
        cases.push(Case {
            name: if frac == FULL { "end wall, full" } else { "end wall, slow" },
            scenario: exact_scenario(&cfg, TaskType::I, 15, ev, None),
            ev_accel: frac,
            ov_accel: None,
            agent: Agent::Ego,
            with: ObstacleKind::Wall,
            obstacle: wall_with_face([west_wall_face - 0.01, 0.0]),
            head_on: false,
        });
        // 2. North curb of the west aisle extension, EV heading north.
        let g = if frac == FULL { 2.25 } else { gap };
        let ev = Pose2::new(-5.0, center_with_gap_ahead(aisle, g, hl), FRAC_PI_2);
        cases.push(Case {
            name: if frac == FULL { "curb, full" } else { "curb, slow" },
            scenario: exact_scenario(&cfg, TaskType::I, 15, ev, None),
            ev_accel: frac,
            ov_accel: None,
            agent: Agent::Ego,
            with: ObstacleKind::Wall,
            obstacle: wall_with_face([-5.0, aisle + 0.01]),
            head_on: false,
        });
        // 3. Back wall of the empty slot S15, EV heading north into it.
        let g = if frac == FULL { 2.65 } else { gap };
        let ev = Pose2::new(s15.x_m, center_with_gap_ahead(back_wall_face, g, hl), FRAC_PI_2);
        cases.push(Case {
            name: if frac == FULL { "back wall, full" } else { "back wall, slow" },
            scenario: exact_scenario(&cfg, TaskType::I, 15, ev, None),
            ev_accel: frac,
            ov_accel: None,
            agent: Agent::Ego,
            with: ObstacleKind::Wall,
            obstacle: wall_with_face([s15.x_m, back_wall_face + 0.01]),
            head_on: false,
        });
        // 4. The car parked (exactly) in S14, face to face.
        let g = if frac == FULL { 3.05 } else { gap };
        let parked = v.footprint_at_center(&s14);
        let face = parked.aabb().0[1];
        let ev = Pose2::new(s14.x_m, center_with_gap_ahead(face, g, hl), FRAC_PI_2);
        cases.push(Case {
            name: if frac == FULL { "parked car, full" } else { "parked car, slow" },
            scenario: exact_scenario(&cfg, TaskType::I, 15, ev, None),
            ev_accel: frac,
            ov_accel: None,
            agent: Agent::Ego,
            with: ObstacleKind::ParkedCar { slot: 14 },
            obstacle: parked,
            head_on: false,
        });
        // 5. A parked car turned by 3 deg, hit off-centre: first contact on its sloping
        // rear edge, not at its bounding box (an AABB test would fire early).
        let turned = Pose2::new(s14.x_m + 0.1, s14.y_m, FRAC_PI_2 + 3f64.to_radians());
        let obstacle = v.footprint_at_center(&turned);
        let face = obstacle.aabb().0[1];
        let ev = Pose2::new(s14.x_m + 1.0, center_with_gap_ahead(face, g, hl), FRAC_PI_2);
        let mut sc = exact_scenario(&cfg, TaskType::I, 15, ev, None);
        sc.parked.iter_mut().find(|p| p.0 == 14).unwrap().1 = turned;
        let ev_box = v.footprint_at_center(&ev);
        let aabb_gap = face - ev_box.aabb().1[1];
        assert!(
            straight_contact_distance(&ev_box, &obstacle) > aabb_gap + 0.03,
            "the case must separate OBB from AABB"
        );
        cases.push(Case {
            name: if frac == FULL { "turned parked car, full" } else { "turned parked car, slow" },
            scenario: sc,
            ev_accel: frac,
            ov_accel: None,
            agent: Agent::Ego,
            with: ObstacleKind::ParkedCar { slot: 14 },
            obstacle,
            head_on: false,
        });
        // 6. The OV: head-on in the aisle at full speed (both drive), or the EV crawling
        // into a waiting OV.
        let (ev, ov, ov_accel, head_on, g) = if frac == FULL {
            (Pose2::new(20.0, -0.2, 0.0), Pose2::new(20.0 + 2.0 * hl + 5.3, -0.2, PI), Some(FULL), true, 5.3)
        } else {
            (Pose2::new(20.0, 0.5, 0.0), Pose2::new(20.0 + 2.0 * hl + gap, 0.0, PI), None, false, gap)
        };
        let sc = exact_scenario(&cfg, TaskType::Ii, 15, ev, Some((17, ov)));
        let ov_box = v.footprint_at_center(&ov);
        assert!((straight_contact_distance(&v.footprint_at_center(&ev), &ov_box) - g).abs() < 1e-9);
        cases.push(Case {
            name: if frac == FULL { "other vehicle head-on, full" } else { "other vehicle waiting, slow" },
            scenario: sc,
            ev_accel: frac,
            ov_accel,
            agent: Agent::Ego,
            with: ObstacleKind::Vehicle(Agent::Ov),
            obstacle: ov_box,
            head_on,
        });
        // 7. The OV into the east end wall (the EV waits far away).
        let ov = Pose2::new(center_with_gap_ahead(east_wall_face, gap, hl), -0.3, 0.0);
        cases.push(Case {
            name: if frac == FULL { "OV into wall, full" } else { "OV into wall, slow" },
            scenario: exact_scenario(&cfg, TaskType::Iii, 15, far_ev, Some((17, ov))),
            ev_accel: -1.0,
            ov_accel: Some(frac),
            agent: Agent::Ov,
            with: ObstacleKind::Wall,
            obstacle: wall_with_face([east_wall_face + 0.01, 0.0]),
            head_on: false,
        });
    }
    assert_eq!(cases.len(), 14);
    for case in &cases {
        check(&cfg, case);
    }
}

#[test]
fn no_collision_before_contact_and_after_a_stop_short_of_the_wall() {
    // Brake hard 0.5 m before the west wall from full speed: the car stops short
    // (stopping distance 1.5625 m) and the episode goes on.
    let cfg = EnvConfig::default();
    let hl = 0.5 * cfg.vehicle.length_m;
    let wall = -cfg.lot.aisle_extension_west_m;
    // Gap 4 m: full throttle for 1.5 s covers 1.5625 + 2.5 * 0.25 = 2.1875 m, braking
    // then needs 1.5625 m: stops 0.25 m before the wall.
    let ev = Pose2::new(wall + 4.0 + hl, 0.0, PI);
    let mut env = env_with(&cfg, &exact_scenario(&cfg, TaskType::I, 15, ev, None));
    for k in 0..60 {
        let a = if k < 15 { Action::new(1.0, 0.0, 1.0) } else { Action::new(-1.0, 0.0, 1.0) };
        let s = env.step(a, None);
        assert!(s.collision.is_none(), "tick {k}: {s:?}");
    }
    assert_eq!(env.ev().speed_mps, 0.0);
    let front = env.ev_footprint().aabb().0[0];
    assert!((front - (wall + 0.25)).abs() < 1e-9, "front at {front}");
}

#[test]
fn a_car_exactly_in_any_empty_slot_is_not_in_collision() {
    let cfg = EnvConfig::default();
    let v = &cfg.vehicle;
    for seed in [0u64, 1, 2] {
        for slot in 1..=32u8 {
            // Neighbours jittered as generated; the EV exactly in its own slot.
            let mut sc = Scenario::generate(&cfg, seed, TaskType::I, slot).unwrap();
            let center = slot_center(&cfg, slot);
            sc.ev_start = v.rear_axle_from_center(&center);
            let mut env = env_with(&cfg, &sc);
            assert!(env.world().first_collision(&env.ev_footprint()).is_none());
            let s = env.step(Action::new(-1.0, 0.0, 1.0), None);
            assert!(s.collision.is_none(), "S{slot} seed {seed}: {s:?}");
            // And nose-out (reversed in) too.
            sc.ev_start = v.rear_axle_from_center(&Pose2::new(center.x_m, center.y_m, center.yaw_rad + PI));
            assert!(sc.validate(&cfg).is_ok(), "S{slot} nose-out");
        }
    }
}

#[test]
fn starting_in_collision_is_rejected() {
    let cfg = EnvConfig::default();
    let s14 = slot_center(&cfg, 14);
    let sc = exact_scenario(&cfg, TaskType::I, 15, s14, None);
    let err = seg_world::Env::with_scenario(cfg.clone(), &sc).unwrap_err();
    assert!(err.to_string().contains("collision"), "{err}");
    let ev = Pose2::new(20.0, 0.0, 0.0);
    let sc = exact_scenario(&cfg, TaskType::Ii, 15, ev, Some((17, Pose2::new(22.0, 0.5, PI))));
    let err = sc.validate(&cfg).unwrap_err();
    assert!(err.to_string().contains("EV and the OV"), "{err}");
    // reset() leaves the environment as it was on error.
    let mut env = seg_world::Env::new(cfg.clone()).unwrap();
    let before = env.scenario().clone();
    assert!(env.reset(&sc).is_err());
    assert_eq!(env.scenario(), &before);
}

/// The first contact by brute force: every obstacle of the world, no grid, no sweep bound.
fn brute_contact(
    env: &seg_world::Env,
    ev: &seg_world::VehicleState,
    ov: Option<&seg_world::VehicleState>,
) -> Option<(Agent, ObstacleKind)> {
    let p = &env.config().vehicle;
    let first = |fp: &Obb| env.world().obstacles().iter().find(|o| o.obb.intersects(fp)).map(|o| o.kind);
    let evf = p.footprint(&ev.pose);
    if let Some(k) = first(&evf) {
        return Some((Agent::Ego, k));
    }
    if let Some(ov) = ov {
        let ovf = p.footprint(&ov.pose);
        if evf.intersects(&ovf) {
            return Some((Agent::Ego, ObstacleKind::Vehicle(Agent::Ov)));
        }
        if let Some(k) = first(&ovf) {
            return Some((Agent::Ov, k));
        }
    }
    None
}

#[test]
fn culled_collision_checks_equal_brute_force_on_random_drives() {
    use rand::{Rng, SeedableRng};
    let cfg = EnvConfig::default();
    let p = cfg.vehicle.clone();
    let h = cfg.dt_s / f64::from(cfg.substeps);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut collisions, mut ticks) = (0, 0);
    for seed in 0..60u64 {
        let task_type = TaskType::ALL[(seed % 3) as usize];
        let sc = Scenario::generate(&cfg, seed, task_type, 1 + (seed % 32) as u8).unwrap();
        let mut env = env_with(&cfg, &sc);
        let (mut ev, mut ov) = (*env.ev(), env.ov().copied());
        let act = |r: &mut rand_chacha::ChaCha8Rng| {
            Action::new(r.random_range(-0.3..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0))
        };
        let (mut a_ev, mut a_ov) = (act(&mut rng), act(&mut rng));
        while !env.done() {
            // Hold each action for a while so the cars get somewhere.
            if rng.random::<f64>() < 0.1 {
                a_ev = act(&mut rng);
            }
            if rng.random::<f64>() < 0.1 {
                a_ov = act(&mut rng);
            }
            let s = env.step(a_ev, Some(a_ov));
            ticks += 1;
            // Reference: the same integration, brute-force contacts at every sub-step.
            let mut expect = None;
            for k in 1..=cfg.substeps {
                seg_world::vehicle::substep(&p, &mut ev, a_ev, h);
                if let Some(o) = ov.as_mut() {
                    seg_world::vehicle::substep(&p, o, a_ov, h);
                }
                if let Some(c) = brute_contact(&env, &ev, ov.as_ref()) {
                    expect = Some((c, k));
                    break;
                }
            }
            assert_eq!(s.collision.map(|c| ((c.agent, c.with), c.substep)), expect, "seed {seed} tick {}", s.tick);
            assert_eq!((env.ev().pose, env.ev().speed_mps), (ev.pose, ev.speed_mps), "seed {seed}");
            assert_eq!(env.ov().map(|o| o.pose), ov.map(|o| o.pose), "seed {seed}");
            collisions += usize::from(expect.is_some());
            if env.ov_parked() {
                break;
            }
            ev = *env.ev();
            ov = env.ov().copied();
        }
    }
    assert!(collisions > 40, "the drives should end in collisions: {collisions} in {ticks} ticks");
}
