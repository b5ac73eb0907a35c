//! Must-show "scenarios": every slot x task type x several seeds gives a valid,
//! collision-free initial state with the regions and targets of the paper; same seed ->
//! bit-identical episode, different seeds differ.

// A test crate: clippy.toml allows unwrap in #[test] fns only, not in the helpers here.
#![allow(clippy::unwrap_used)]

mod common;

use common::Fnv;
use seg_world::{Action, Env, EnvConfig, Lot, Obb, Outcome, Pose2, Scenario, TaskType, wrap_angle};
use std::f64::consts::PI;

#[test]
fn all_slots_types_and_seeds_generate_valid_collision_free_states() {
    let cfg = EnvConfig::default();
    let lot = Lot::new(cfg.lot.clone()).unwrap();
    let v = &cfg.vehicle;
    let (evr, ovr) = (lot.ev_start_region(), lot.ov_start_region());
    let sc_cfg = &cfg.scenario;
    let mut env = Env::new(cfg.clone()).unwrap();
    let mut count = 0;
    for seed in [0u64, 1, 2, 3, 17, 4242, u64::MAX] {
        for task_type in TaskType::ALL {
            for ev_slot in 1..=32u8 {
                let sc = Scenario::generate(&cfg, seed, task_type, ev_slot).unwrap();
                let tag = format!("seed {seed} type {task_type} S{ev_slot}");
                assert_eq!((sc.seed, sc.task_type, sc.ev_slot), (seed, task_type, ev_slot));
                assert_eq!(sc.time_limit_s, if task_type == TaskType::Iii { 60.0 } else { 45.0 });
                // EV: centre in the west region, facing east.
                let evc = v.center_from_rear_axle(&sc.ev_start);
                assert!(evr.contains([evc.x_m, evc.y_m]), "{tag}: EV at {evc:?}");
                assert_eq!(sc.ev_start.yaw_rad, 0.0, "{tag}");
                // OV: only for ii and iii, centre in the east region facing west, target
                // S17 or S18 but never the EV's.
                assert_eq!(sc.ov_start.is_some(), task_type.has_ov(), "{tag}");
                assert_eq!(sc.ov_slot.is_some(), task_type.has_ov(), "{tag}");
                if let (Some(os), Some(ov_slot)) = (sc.ov_start, sc.ov_slot) {
                    let ovc = v.center_from_rear_axle(&os);
                    assert!(ovr.contains([ovc.x_m, ovc.y_m]), "{tag}: OV at {ovc:?}");
                    assert_eq!(os.yaw_rad, PI, "{tag}");
                    assert!(
                        sc_cfg.ov_slot_candidates.contains(&ov_slot) && ov_slot != ev_slot,
                        "{tag}: OV -> S{ov_slot}"
                    );
                }
                // Every other slot holds one jittered car.
                let empty = 1 + usize::from(task_type.has_ov());
                assert_eq!(sc.parked.len(), 32 - empty, "{tag}");
                let mut prev = 0;
                for &(slot, pose) in &sc.parked {
                    assert!(slot > prev, "{tag}: parked not in slot order");
                    prev = slot;
                    assert!(slot != ev_slot && Some(slot) != sc.ov_slot, "{tag}: car in a target");
                    let centre = lot.slot(slot).unwrap().center;
                    let rel = centre.relative(&pose);
                    assert!(rel.y_m.abs() <= sc_cfg.parked_lateral_jitter_m, "{tag}: S{slot} lateral {}", rel.y_m);
                    assert!(
                        rel.x_m.abs() <= sc_cfg.parked_longitudinal_jitter_m,
                        "{tag}: S{slot} longitudinal {}",
                        rel.x_m
                    );
                    let yaw_off = wrap_angle(rel.yaw_rad).abs().min(PI - wrap_angle(rel.yaw_rad).abs());
                    assert!(
                        yaw_off <= sc_cfg.parked_yaw_jitter_deg.to_radians() + 1e-12,
                        "{tag}: S{slot} yaw {}",
                        rel.yaw_rad
                    );
                }
                // Independent collision check of every pair of boxes, and the walls.
                let mut boxes: Vec<Obb> = sc.parked.iter().map(|(_, p)| v.footprint_at_center(p)).collect();
                boxes.push(v.footprint(&sc.ev_start));
                if let Some(os) = sc.ov_start {
                    boxes.push(v.footprint(&os));
                }
                let cars = sc.parked.len();
                for i in 0..boxes.len() {
                    for j in i + 1..boxes.len() {
                        assert!(!boxes[i].intersects(&boxes[j]), "{tag}: boxes {i} and {j} overlap");
                    }
                    if i >= cars {
                        assert!(
                            lot.walls().iter().all(|w| !w.intersects(&boxes[i])),
                            "{tag}: a driven car touches a wall"
                        );
                    }
                }
                // The environment accepts it, and its first tick is collision-free.
                env.reset(&sc).unwrap();
                let s = env.step(Action::new(-1.0, 0.0, 1.0), Some(Action::new(-1.0, 0.0, 1.0)));
                assert!(s.collision.is_none() && s.done.is_none(), "{tag}: {s:?}");
                count += 1;
            }
        }
    }
    assert_eq!(count, 7 * 3 * 32);
}

#[test]
fn bad_slots_and_impossible_ov_targets_are_errors() {
    let cfg = EnvConfig::default();
    for s in [0u8, 33, 255] {
        let e = Scenario::generate(&cfg, 1, TaskType::I, s).unwrap_err();
        assert!(e.to_string().contains(&format!("S{s}")), "{e}");
    }
    // EV on an OV candidate: the OV takes the other one.
    for seed in 0..20 {
        assert_eq!(Scenario::generate(&cfg, seed, TaskType::Ii, 17).unwrap().ov_slot, Some(18));
        assert_eq!(Scenario::generate(&cfg, seed, TaskType::Iii, 18).unwrap().ov_slot, Some(17));
    }
    let mut one = cfg.clone();
    one.scenario.ov_slot_candidates = vec![17];
    assert!(Scenario::generate(&one, 0, TaskType::Ii, 17).is_err());
    assert!(Scenario::generate(&one, 0, TaskType::I, 17).is_ok(), "type i needs no OV target");
    let mut bad = cfg.clone();
    bad.scenario.ov_slot_candidates = vec![40];
    assert!(Env::new(bad).unwrap_err().to_string().contains("ov_slot_candidates"));
    let mut wide = cfg.clone();
    wide.scenario.parked_lateral_jitter_m = 0.6;
    assert!(Env::new(wide).unwrap_err().to_string().contains("leave its slot"));
}

#[test]
fn distributions_cover_the_regions_and_both_choices() {
    let cfg = EnvConfig::default();
    let lot = Lot::new(cfg.lot.clone()).unwrap();
    let v = &cfg.vehicle;
    let (evr, ovr) = (lot.ev_start_region(), lot.ov_start_region());
    let (mut emin, mut emax) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let (mut omin, mut omax) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let (mut ov17, mut nose_out, mut cars) = (0, 0, 0);
    let mut sampled = [0usize; 33];
    let n = 400;
    for seed in 0..n {
        let sc = Scenario::generate(&cfg, seed, TaskType::Ii, 15).unwrap();
        let e = v.center_from_rear_axle(&sc.ev_start);
        let o = v.center_from_rear_axle(&sc.ov_start.unwrap());
        for (k, (pe, po)) in [(e.x_m, o.x_m), (e.y_m, o.y_m)].into_iter().enumerate() {
            emin[k] = emin[k].min(pe);
            emax[k] = emax[k].max(pe);
            omin[k] = omin[k].min(po);
            omax[k] = omax[k].max(po);
        }
        ov17 += usize::from(sc.ov_slot == Some(17));
        for (slot, p) in &sc.parked {
            cars += 1;
            let nose_in = lot.slot(*slot).unwrap().center.yaw_error(p) < 0.5 * PI;
            nose_out += usize::from(!nose_in);
        }
        let s = Scenario::sample(&cfg, seed, TaskType::I).unwrap();
        sampled[usize::from(s.ev_slot)] += 1;
        assert_eq!(s, Scenario::generate(&cfg, seed, TaskType::I, s.ev_slot).unwrap());
    }
    for k in 0..2 {
        let span = [evr.max[0] - evr.min[0], evr.max[1] - evr.min[1]][k];
        assert!(
            emin[k] - evr.min[k] < 0.03 * span && evr.max[k] - emax[k] < 0.03 * span,
            "EV dim {k}: {emin:?}..{emax:?}"
        );
        assert!(
            omin[k] - ovr.min[k] < 0.03 * span && ovr.max[k] - omax[k] < 0.03 * span,
            "OV dim {k}: {omin:?}..{omax:?}"
        );
    }
    let frac17 = ov17 as f64 / n as f64;
    assert!((0.4..0.6).contains(&frac17), "OV S17 share {frac17}");
    let frac_out = nose_out as f64 / cars as f64;
    assert!((0.45..0.55).contains(&frac_out), "nose-out share {frac_out}");
    assert!(sampled[15] > 150 && sampled[16] > 150 && sampled[15] + sampled[16] == n as usize, "{sampled:?}");
}

#[test]
fn same_seed_shares_the_ev_start_and_parked_cars_across_types_and_slots() {
    let cfg = EnvConfig::default();
    let a = Scenario::generate(&cfg, 99, TaskType::I, 15).unwrap();
    let b = Scenario::generate(&cfg, 99, TaskType::Iii, 11).unwrap();
    assert_eq!(a.ev_start, b.ev_start);
    let common: Vec<_> = a.parked.iter().filter(|p| p.0 != 11 && p.0 != b.ov_slot.unwrap()).collect();
    let other: Vec<_> = b.parked.iter().filter(|p| p.0 != 15).collect();
    assert_eq!(common, other);
}

/// Runs a fixed, varied action sequence and hashes every state bit-exactly.
fn episode_hash(cfg: &EnvConfig, sc: &Scenario) -> (u64, u64, Option<Outcome>) {
    let mut env = Env::with_scenario(cfg.clone(), sc).unwrap();
    let mut h = Fnv::new();
    for k in 0..400u32 {
        let t = f64::from(k) * 0.1;
        let ev = Action::new(
            0.6 * (0.3 * t).sin() + 0.2,
            0.9 * (0.7 * t).sin(),
            if (k / 60).is_multiple_of(2) { 1.0 } else { -1.0 },
        );
        let ov = Action::new(0.4 * (0.5 * t).cos(), -0.8 * (0.4 * t).sin(), 1.0);
        let s = env.step(ev, Some(ov));
        for st in std::iter::once(env.ev()).chain(env.ov()) {
            for x in [st.pose.x_m, st.pose.y_m, st.pose.yaw_rad, st.speed_mps, st.steer_rad, st.accel_mps2] {
                h.f(x);
            }
        }
        h.word(s.tick);
        h.f(s.time_s);
        h.f(s.reward.sum());
        h.f(s.se2_distance_m);
        h.word(u64::from(s.ov_parked) | u64::from(s.near_target) << 1 | u64::from(s.collision.is_some()) << 2);
        if s.done.is_some() {
            break;
        }
    }
    (h.0, env.tick(), env.outcome())
}

#[test]
fn same_seed_gives_a_bit_identical_episode_different_seeds_differ() {
    let cfg = EnvConfig::default();
    for task_type in TaskType::ALL {
        let sc = Scenario::generate(&cfg, 12345, task_type, 15).unwrap();
        let again = Scenario::generate(&cfg, 12345, task_type, 15).unwrap();
        assert_eq!(sc, again);
        let (h1, ticks, outcome) = episode_hash(&cfg, &sc);
        let (h2, ..) = episode_hash(&cfg, &again);
        assert_eq!(h1, h2, "type {task_type}");
        assert!(ticks > 20, "type {task_type}: episode too short to mean much ({ticks} ticks, {outcome:?})");
        // A scenario that went through JSON (as in an episode-start message) replays too.
        let json = serde_json::to_string(&sc).unwrap();
        let back: Scenario = serde_json::from_str(&json).unwrap();
        assert_eq!(back, sc);
        assert_eq!(episode_hash(&cfg, &back).0, h1);
        let other = Scenario::generate(&cfg, 12346, task_type, 15).unwrap();
        assert_ne!(other, sc);
        assert_ne!(episode_hash(&cfg, &other).0, h1, "type {task_type}");
    }
}

#[test]
fn task_type_names() {
    for (t, s) in [(TaskType::I, "i"), (TaskType::Ii, "ii"), (TaskType::Iii, "iii")] {
        assert_eq!(t.to_string(), s);
        assert_eq!(s.parse::<TaskType>().unwrap(), t);
        assert_eq!(s.to_uppercase().parse::<TaskType>().unwrap(), t);
        assert_eq!(serde_json::to_string(&t).unwrap(), format!("\"{s}\""));
        assert_eq!(serde_json::from_str::<TaskType>(&format!("\"{s}\"")).unwrap(), t);
    }
    assert!("iv".parse::<TaskType>().is_err());
    assert!(!TaskType::I.has_ov() && TaskType::Ii.has_ov() && TaskType::Iii.has_ov());
    assert!(!TaskType::Ii.ov_has_priority() && TaskType::Iii.ov_has_priority());
    let _ = Pose2::default();
}
