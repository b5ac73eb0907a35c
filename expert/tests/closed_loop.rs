//! Closed-loop episodes of the expert in the simulator (`seg_world::Env`): both cars
//! driven by `ExpertDriver`s, the executed (grid) actions stepped by the real vehicle
//! model with swept collision checks.
//!
//! `cargo test -p seg-expert --test closed_loop` runs a small set of slots and all three
//! task types noise-free; the full sweep (all 32 slots x 3 types, `SEG_SWEEP_SEEDS` seeds
//! each, default 1; `SEG_SWEEP_SLOTS=15,16` and `SEG_SWEEP_EPSILON=0.2` to change the set)
//! is `-- --ignored --nocapture full_sweep`.

use seg_eval::episode::drive;
use seg_expert::driver::{ExpertConfig, HoldShortConfig};
use seg_expert::episode::{ExpertPair, sweep_zone};
use seg_world::{Env, EnvConfig, Obb, Outcome, Scenario, TaskType};

struct Episode {
    outcome: Outcome,
    time_s: f64,
    pos_err_m: f64,
    yaw_err_deg: f64,
    replans: u32,
    /// The lower-priority car moved before the other had parked.
    waiter_moved: bool,
}

fn episode(seed: u64, task: TaskType, slot: u8, epsilon: f64) -> Episode {
    let cfg = EnvConfig::default();
    let scenario = Scenario::generate(&cfg, seed, task, slot).expect("scenario");
    let mut env = Env::with_scenario(cfg, &scenario).expect("env");
    let expert = ExpertConfig { epsilon, ..ExpertConfig::default() };
    let mut replans = 0;
    let mut moved_while_waiting = false;
    // Type iii: the EV holds short of the zone the OV sweeps (`sweep_zone` of the OV's
    // slot and start region) until the OV has parked: its footprint never touches the
    // zone before, and the OV's never leaves it (the zone is what the hold assumes).
    // Type ii: the OV stands for the whole episode (it ends when the EV has parked).
    let zone = scenario.ov_slot.map(|slot| {
        let clearance = HoldShortConfig::default().clearance_m;
        sweep_zone(env.lot(), slot, &env.lot().ov_start_region(), clearance).expect("zone")
    });
    let inside = |zone: &Obb, b: &Obb| {
        b.corners().iter().all(|c| {
            (c[0] - zone.center.x_m).abs() <= zone.half_length_m && (c[1] - zone.center.y_m).abs() <= zone.half_width_m
        })
    };
    let mut pair = ExpertPair::new(&env, &expert, seed).expect("drivers");
    let res = drive(&mut env, &mut pair.ev, pair.ov.as_mut(), false, |env, t| {
        replans = t.ev_out.replans;
        if let (TaskType::Iii, Some(zone), Some(ov)) = (task, &zone, env.ov_footprint())
            && !env.ov_parked()
            && (env.ev_footprint().intersects(zone) || !inside(zone, &ov))
        {
            moved_while_waiting = true;
        }
        if task == TaskType::Ii && env.ov().is_some_and(|o| o.speed_mps != 0.0) {
            moved_while_waiting = true;
        }
    })
    .expect("episode")
    .result;
    Episode {
        outcome: res.outcome,
        time_s: res.duration_s,
        pos_err_m: res.position_error_m,
        yaw_err_deg: res.yaw_error_deg,
        replans,
        waiter_moved: moved_while_waiting,
    }
}

fn sweep(slots: &[u8], seeds: &[u64], epsilon: f64) -> Vec<String> {
    let mut failures = Vec::new();
    for task in TaskType::ALL {
        let (mut n, mut ok, mut coll, mut t_sum, mut pe, mut ye, mut max_t) = (0, 0, 0, 0.0, 0.0f64, 0.0f64, 0.0f64);
        for &slot in slots {
            for &seed in seeds {
                let e = episode(seed, task, slot, epsilon);
                n += 1;
                if e.outcome == Outcome::Success {
                    ok += 1;
                    t_sum += e.time_s;
                    pe = pe.max(e.pos_err_m);
                    ye = ye.max(e.yaw_err_deg);
                    max_t = max_t.max(e.time_s);
                } else {
                    failures.push(format!(
                        "type {} S{slot} seed {seed}: {} after {:.1} s (pos {:.2} m, yaw {:.1} deg, replans {})",
                        task.as_str(),
                        e.outcome,
                        e.time_s,
                        e.pos_err_m,
                        e.yaw_err_deg,
                        e.replans
                    ));
                }
                if e.outcome == Outcome::Collision {
                    coll += 1;
                }
                if epsilon == 0.0 && e.waiter_moved {
                    failures.push(format!(
                        "type {} S{slot} seed {seed}: the waiting car moved before the other had parked (ii), or a car \
                         crossed the OV's sweep zone before the OV had parked (iii)",
                        task.as_str()
                    ));
                }
            }
        }
        eprintln!(
            "type {:>3} eps {epsilon}: {ok}/{n} success, {coll} collisions, mean time {:.1} s (max {:.1}), max pos err {:.2} m, max yaw err {:.1} deg",
            task.as_str(),
            t_sum / f64::from(ok.max(1)),
            max_t,
            pe,
            ye
        );
    }
    failures
}

#[test]
fn noise_free_expert_parks_in_and_out_of_distribution_slots() {
    let failures = sweep(&[15, 16, 11, 1, 32], &[1], 0.0);
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
#[ignore = "long: all 32 slots x 3 task types"]
fn full_sweep() {
    let n: u64 = std::env::var("SEG_SWEEP_SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    let eps: f64 = std::env::var("SEG_SWEEP_EPSILON").ok().and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let slots: Vec<u8> = std::env::var("SEG_SWEEP_SLOTS")
        .ok()
        .map_or_else(|| (1..=32).collect(), |s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect());
    let seeds: Vec<u64> = (100..100 + n).collect();
    assert!(!slots.is_empty(), "SEG_SWEEP_SLOTS names no slot");
    let failures = sweep(&slots, &seeds, eps);
    for f in &failures {
        eprintln!("{f}");
    }
    if eps == 0.0 {
        assert!(failures.is_empty(), "{} failures", failures.len());
    }
}
