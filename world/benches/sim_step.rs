//! `cargo bench -p seg-world`: times `Env::step` with the EV and the OV both moving,
//! the EV alone, and `Scenario::generate` + `Env::reset`. Prints steps/s and ns/step,
//! the median of several runs (one core; the workspace's harness, `seg_common::bench`).

use seg_common::bench::{self, Summary};
use seg_world::{Action, Env, EnvConfig, Lot, Scenario, TaskType};
use std::hint::black_box;
use std::time::{Duration, Instant};

const RUNS: usize = 7;
const STEPS_PER_RUN: u64 = 100_000;

/// A scripted drive that keeps a car moving: half throttle with the gear flipped every
/// 2 s (speed saw-tooths between 0 and 2 m/s, always forward) and a slow steering sine,
/// so it weaves along the aisle past the parked cars; EV and OV meet after ~30 s.
fn drive_aisle(tick: u64, phase: f64) -> Action {
    let t = tick as f64 * 0.1 + phase;
    let gear = if (tick / 20).is_multiple_of(2) { 1.0 } else { -1.0 };
    Action::new(0.5, 0.15 * (0.5 * t).sin(), gear)
}

/// In-and-out at the mouth of the empty S15, close to the parked S16 car:
/// 1 s throttle, 1 s brake, 1 s reverse, 1 s brake (the close-quarters case, where
/// every sub-step meets real narrow-phase tests).
fn shuffle(tick: u64) -> Action {
    match (tick / 10) % 4 {
        0 => Action::new(0.3, 0.0, 1.0),
        2 => Action::new(0.3, 0.0, -1.0),
        _ => Action::new(-1.0, 0.0, 1.0),
    }
}

/// Which drive a benchmark uses.
#[derive(Clone, Copy)]
enum Drive {
    /// Generated scenarios of a task type, both cars weaving along the aisle.
    Aisle(TaskType),
    /// One hand-made scenario, the EV shuffling in a slot mouth.
    SlotMouth,
}

fn scenario(cfg: &EnvConfig, drive: Drive, seed: u64) -> Scenario {
    match drive {
        Drive::Aisle(t) => Scenario::generate(cfg, seed, t, 15).expect("scenario"),
        Drive::SlotMouth => {
            let mut sc = Scenario::generate(cfg, seed, TaskType::I, 15).expect("scenario");
            let s15 = Lot::new(cfg.lot.clone()).expect("lot").slot(15).expect("S15").center;
            // Off-centre and turned a little: 0.2-0.3 m from the S16 car, which is
            // then a candidate at every sub-step.
            let c = seg_world::Pose2::new(s15.x_m + 0.4, s15.y_m - 2.5, s15.yaw_rad + 0.08);
            sc.ev_start = cfg.vehicle.rear_axle_from_center(&c);
            sc
        }
    }
}

/// Steps `STEPS_PER_RUN` ticks (resetting to the next seed whenever an episode ends) and
/// returns the time spent inside `step` and the number of episodes.
fn run(env: &mut Env, drive: Drive, seed0: u64) -> (Duration, u64) {
    let cfg = env.config().clone();
    let mut seed = seed0;
    let mut episodes = 1;
    let mut total = Duration::ZERO;
    let mut done = 0;
    env.reset(&scenario(&cfg, drive, seed)).expect("reset");
    while done < STEPS_PER_RUN {
        let start = Instant::now();
        let mut n = 0;
        while n < STEPS_PER_RUN - done {
            let k = env.tick();
            let s = match drive {
                Drive::Aisle(_) => env.step(drive_aisle(k, 0.0), Some(drive_aisle(k, 1.3))),
                Drive::SlotMouth => env.step(shuffle(k), None),
            };
            black_box(&s);
            n += 1;
            if s.done.is_some() {
                break;
            }
        }
        total += start.elapsed();
        done += n;
        if env.done() {
            seed += 1;
            episodes += 1;
            env.reset(&scenario(&cfg, drive, seed)).expect("reset");
        }
    }
    (total, episodes)
}

fn bench_steps(label: &str, drive: Drive) {
    let mut env = Env::new(EnvConfig::default()).expect("env");
    run(&mut env, drive, 1000); // warm-up
    let mut ns = Vec::new();
    let mut eps = 0;
    for r in 0..RUNS {
        let (t, e) = run(&mut env, drive, 1 + r as u64 * 10_000);
        ns.push(t.as_nanos() as f64 / STEPS_PER_RUN as f64);
        eps += e;
    }
    let s = Summary::of(&ns);
    let (m, lo, hi) = (s.median, s.min, s.max);
    println!(
        "{label:<52} {:>9.0} steps/s {m:>6.0} ns/step  (median of {RUNS} x {STEPS_PER_RUN}; range {lo:.0}..{hi:.0} ns; {} ticks/episode)",
        1e9 / m,
        (RUNS as u64 * STEPS_PER_RUN) / eps
    );
}

fn bench_reset() {
    let cfg = EnvConfig::default();
    let mut env = Env::new(cfg.clone()).expect("env");
    let n = 5_000u64;
    let mut ns = Vec::new();
    for r in 0..RUNS {
        let start = Instant::now();
        for s in 0..n {
            let sc = Scenario::generate(&cfg, s + r as u64 * n, TaskType::Iii, 15).expect("scenario");
            env.reset(black_box(&sc)).expect("reset");
        }
        ns.push(start.elapsed().as_nanos() as f64 / n as f64);
    }
    let m = Summary::of(&ns).median;
    println!("{:<52} {:>9.0} resets/s {m:>5.0} ns/reset", "Scenario::generate + Env::reset (type iii)", 1e9 / m);
}

fn main() {
    // `cargo test --benches` runs bench binaries with `--bench` absent: keep that quick.
    if !bench::bench_mode("sim_step", "cargo bench -p seg-world") {
        return;
    }
    let cfg = EnvConfig::default();
    println!("seg-world sim_step: dt {} s, {} sub-steps, collisions checked every sub-step", cfg.dt_s, cfg.substeps);
    bench_steps("Env::step, type iii, EV + OV moving in the aisle", Drive::Aisle(TaskType::Iii));
    bench_steps("Env::step, type i, EV moving in the aisle", Drive::Aisle(TaskType::I));
    bench_steps("Env::step, EV shuffling in a slot mouth", Drive::SlotMouth);
    bench_reset();
}
