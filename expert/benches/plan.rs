//! Planning benchmark: Hybrid A* into every slot S1..S32 from a grid of EV start poses,
//! in a lot with a (jittered) parked car in every other slot; then the waiting-OV and the
//! OV's own cases, and micro figures of the Reeds-Shepp heuristic and the footprint check.
//! Prints planning time (median, p95, max), expansions and failures.
//!
//! Run: `cargo bench -p seg-expert --bench plan`. Options (after `--`):
//! `--quick` (6 instead of 15 start poses per slot), `--verbose` (per-slot figures),
//! `--slots 16,17` (only these slots, only the EV run), `--set 'key = value'` (planner
//! setting in TOML, repeatable), `--repeat N` (the fastest of N runs of each plan of the
//! slot runs: filters out time stolen by other processes), `--cold` (clear the planner's
//! caches before every plan of the slot runs: each pays for its collision checker and
//! grid heuristics, as the first plan in a new world does).

use seg_common::bench::{self, Summary};
use seg_expert::collision::{CollisionChecker, FootprintShape};
use seg_expert::fixtures::{SplitMix, default_lot, ev_starts, ov_starts, parked_world, scenario_problems, slot_goal};
use seg_expert::heuristic::GridHeuristic;
use seg_expert::reeds_shepp::{self, CostModel};
use seg_expert::{Planner, PlannerConfig, SearchDirection};
use seg_world::{Gear, Obb, Pose2, TaskType, VehicleParams};
use std::time::Instant;

/// One target slot with its start poses, extra obstacles and extra empty slots.
struct Case {
    slot: u8,
    starts: Vec<Pose2>,
    extra: Vec<Obb>,
    also_empty: Vec<u8>,
}

#[derive(Default)]
struct Figures {
    times_ms: Vec<f64>,
    expansions: Vec<f64>,
    /// Plans found by the forward tree (the rest: by the backward one).
    forward_wins: usize,
    failures: Vec<String>,
}

struct Options {
    verbose: bool,
    repeat: usize,
    /// Clear the planner's caches before every plan (each pays for its collision checker
    /// and grid heuristics).
    cold: bool,
}

fn summary(name: &str, f: &Figures) {
    let (t, e) = (Summary::of(&f.times_ms), Summary::of(&f.expansions));
    println!(
        "{name:<36} plans {:>4} | time ms: median {:>6.2}  p95 {:>6.2}  max {:>7.2} | expansions: median {:>5.0}  p95 {:>5.0}  max {:>5.0} | forward tree {} | failures {}",
        t.n,
        t.median,
        t.p95,
        t.max,
        e.median,
        e.p95,
        e.max,
        f.forward_wins,
        f.failures.len(),
    );
    for m in f.failures.iter().take(10) {
        println!("    failure: {m}");
    }
}

fn run(planner: &mut Planner, cases: &[Case], params: &VehicleParams, opts: &Options) -> Figures {
    let lot = default_lot();
    let mut f = Figures::default();
    for case in cases {
        let mut empty = vec![case.slot];
        empty.extend(&case.also_empty);
        let world = parked_world(&lot, params, &empty, Some(u64::from(case.slot)));
        let Some(goal) = slot_goal(&lot, params, case.slot) else { continue };
        let (mut slot_ms, mut slot_exp) = (Vec::new(), Vec::new());
        for s in &case.starts {
            // With --repeat N the figure is the fastest of N identical (deterministic) plans,
            // which filters out time stolen by other processes on a busy machine.
            let mut best: Option<(f64, usize, bool)> = None;
            for _ in 0..opts.repeat.max(1) {
                if opts.cold {
                    planner.clear_caches();
                }
                let t = Instant::now();
                let r = planner.plan(&world, &case.extra, *s, goal);
                let ms = t.elapsed().as_secs_f64() * 1e3;
                let stats = planner.last_stats();
                match r {
                    Ok(_) => {
                        let fwd = stats.found_by == Some(SearchDirection::Forward);
                        if best.is_none_or(|b| ms < b.0) {
                            best = Some((ms, stats.expansions, fwd));
                        }
                    }
                    Err(e) => {
                        f.failures.push(format!("S{} from {s:?}: {e}", case.slot));
                        break;
                    }
                }
            }
            if let Some((ms, expansions, fwd)) = best {
                f.times_ms.push(ms);
                f.expansions.push(expansions as f64);
                f.forward_wins += usize::from(fwd);
                slot_ms.push(ms);
                slot_exp.push(expansions);
            }
        }
        if opts.verbose {
            let ms: Vec<i64> = slot_ms.iter().map(|m| m.round() as i64).collect();
            println!("  S{:<2} ms {ms:?}  expansions {slot_exp:?}", case.slot);
        }
    }
    f
}

/// The default configuration with `key = value` TOML overrides.
fn config(overrides: &[String]) -> Result<PlannerConfig, String> {
    let mut value = toml::Value::try_from(PlannerConfig::default()).map_err(|e| e.to_string())?;
    let Some(table) = value.as_table_mut() else { return Err("config is not a table".into()) };
    for o in overrides {
        let over: toml::Table = toml::from_str(o).map_err(|e| format!("--set {o:?}: {e}"))?;
        table.extend(over);
    }
    value.try_into().map_err(|e: toml::de::Error| e.to_string())
}

fn main() {
    if !bench::bench_mode("plan", "cargo bench -p seg-expert --bench plan") {
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let values_of = |flag: &str| -> Vec<String> {
        args.iter().enumerate().filter(|(_, a)| *a == flag).filter_map(|(i, _)| args.get(i + 1).cloned()).collect()
    };
    let quick = args.iter().any(|a| a == "--quick");
    let opts = Options {
        verbose: args.iter().any(|a| a == "--verbose"),
        repeat: values_of("--repeat").first().and_then(|r| r.parse().ok()).unwrap_or(1),
        cold: args.iter().any(|a| a == "--cold"),
    };
    let params = VehicleParams::default();
    let lot = default_lot();
    let planner = config(&values_of("--set")).and_then(|c| Planner::new(c, &params).map_err(|e| e.to_string()));
    let mut planner = match planner {
        Ok(p) => p,
        Err(e) => {
            eprintln!("planner: {e}");
            std::process::exit(2);
        }
    };
    let (nu, nv) = if quick { (3, 2) } else { (5, 3) };
    println!(
        "seg-expert planning benchmark: {} CPU threads, turning radius {:.2} m, {:?}",
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        planner.turning_radius_m(),
        planner.config()
    );

    let ev = ev_starts(&lot, &params, nu, nv);
    let only: Option<Vec<u8>> =
        values_of("--slots").first().map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect());
    let slots = only.clone().unwrap_or_else(|| (1..=32).collect());
    let all: Vec<Case> = slots
        .iter()
        .map(|&slot| Case { slot, starts: ev.clone(), extra: Vec::new(), also_empty: Vec::new() })
        .collect();
    let name = format!("EV -> {} slots x {} starts", slots.len(), ev.len());
    summary(&name, &run(&mut planner, &all, &params, &opts));
    if only.is_some() {
        return;
    }

    // The OV waiting at the east end of the aisle (type ii/iii), facing west; its target
    // S17 is empty.
    let r = lot.ov_start_region();
    let ov_box = |x: f64, y: f64| params.footprint(&params.rear_axle_from_center(&Pose2::new(x, y, r.yaw_rad)));
    let waiting: Vec<Case> = [15u8, 16]
        .iter()
        .flat_map(|&slot| {
            let ev = ev.clone();
            [ov_box(r.min[0], r.min[1]), ov_box(r.min[0], r.max[1]), ov_box(0.5 * (r.min[0] + r.max[0]), 0.0)]
                .into_iter()
                .map(move |b| Case { slot, starts: ev.clone(), extra: vec![b], also_empty: vec![17] })
        })
        .collect();
    summary("EV -> S15/S16, OV waiting (3 poses)", &run(&mut planner, &waiting, &params, &opts));

    let ov = ov_starts(&lot, &params, nu, nv);
    let ov_cases: Vec<Case> = [17u8, 18]
        .iter()
        .map(|&slot| Case { slot, starts: ov.clone(), extra: Vec::new(), also_empty: vec![15, 16] })
        .collect();
    summary("OV -> S17/S18", &run(&mut planner, &ov_cases, &params, &opts));

    // The world crate's scenarios: every plan of types i, ii and iii, 32 slots x 4 seeds.
    let env_cfg = seg_world::EnvConfig::default();
    let mut f = Figures::default();
    for seed in 0..4u64 {
        for slot in 1..=32u8 {
            for task in [TaskType::I, TaskType::Ii, TaskType::Iii] {
                let problems = match scenario_problems(&env_cfg, seed, task, slot) {
                    Ok(p) => p,
                    Err(e) => {
                        f.failures.push(format!("scenario {seed}/{task:?}/S{slot}: {e}"));
                        continue;
                    }
                };
                for p in problems {
                    let t = Instant::now();
                    let r = planner.plan(&p.world, &p.extra, p.start, p.goal);
                    let ms = t.elapsed().as_secs_f64() * 1e3;
                    match r {
                        Ok(_) => {
                            f.times_ms.push(ms);
                            f.expansions.push(planner.last_stats().expansions as f64);
                            f.forward_wins +=
                                usize::from(planner.last_stats().found_by == Some(SearchDirection::Forward));
                        }
                        Err(e) => f.failures.push(format!("{}: {e}", p.what)),
                    }
                }
            }
        }
    }
    summary("world scenarios i/ii/iii x 32 x 4", &f);

    // Replans from anywhere: random collision-free poses in the aisle (any heading) and
    // partly inside the target slot (a noisy approach), to random slots.
    let mut f = Figures::default();
    let mut rng = SplitMix(7);
    let (bmin, bmax) = lot.bounds();
    let half_aisle = 0.5 * lot.config.aisle_width_m;
    let mut tried = 0;
    while tried < 400 {
        let slot = 1 + (rng.next_u64() % 32) as u8;
        let world = parked_world(&lot, &params, &[slot], Some(rng.next_u64()));
        let Some(goal) = slot_goal(&lot, &params, slot) else { continue };
        let start = if tried % 4 == 3 {
            // Backed out of the goal along the slot axis by 1-4 m, a little off.
            let back = rng.uniform(1.0, 4.0);
            let g = goal.advanced(-back);
            Pose2::new(g.x_m + rng.uniform(-0.3, 0.3), g.y_m, g.yaw_rad + rng.uniform(-0.2, 0.2))
        } else {
            Pose2::new(
                rng.uniform(bmin[0] + 3.0, bmax[0] - 3.0),
                rng.uniform(-half_aisle + 1.0, half_aisle - 1.0),
                rng.uniform(-std::f64::consts::PI, std::f64::consts::PI),
            )
        };
        let shape = FootprintShape::new(&params, 0.0);
        if CollisionChecker::new(&world, &[]).collides(&shape.at_pose(&start)) {
            continue;
        }
        tried += 1;
        let t = Instant::now();
        let r = planner.plan(&world, &[], start, goal);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        match r {
            Ok(_) => {
                f.times_ms.push(ms);
                f.expansions.push(planner.last_stats().expansions as f64);
                f.forward_wins += usize::from(planner.last_stats().found_by == Some(SearchDirection::Forward));
                if opts.verbose && planner.last_stats().expansions > 1000 {
                    println!("  slow: S{slot} from {start:?}: {:?}", planner.last_stats());
                }
            }
            Err(e) => f.failures.push(format!("S{slot} from {start:?}: {e}")),
        }
    }
    summary("replans from random poses (400)", &f);

    // Micro figures.
    let goal = slot_goal(&lot, &params, 15).unwrap_or_default();
    let model = CostModel { forward_factor: 1.0, reverse_factor: 1.5, gear_switch_cost_m: 4.0, turn_cost_per_m: 0.0 };
    let n = 200_000u32;
    let pose =
        |i: u32| Pose2::new(30.0 + f64::from(i % 97) * 0.1, -2.0 + f64::from(i % 41) * 0.1, f64::from(i % 72) * 0.087);
    let t = Instant::now();
    let mut acc = 0.0;
    for i in 0..n {
        acc += reeds_shepp::cheapest_cost(&pose(i), &goal, planner.turning_radius_m(), &model, Some(Gear::Forward));
    }
    let rs_ns = t.elapsed().as_secs_f64() * 1e9 / f64::from(n);
    let world = parked_world(&lot, &params, &[15], Some(15));
    let checker = CollisionChecker::new(&world, &[]);
    let shape = FootprintShape::new(&params, 0.15);
    let aisle_pose = |i: u32| {
        Pose2::new(-10.0 + f64::from(i % 600) * 0.1, -3.0 + f64::from(i % 61) * 0.1, f64::from(i % 72) * 0.087)
    };
    let time_per = |f: &mut dyn FnMut(Pose2) -> bool| {
        let t = Instant::now();
        let hits = (0..n).filter(|&i| f(aisle_pose(i))).count();
        (t.elapsed().as_secs_f64() * 1e9 / f64::from(n), hits)
    };
    let (fast_ns, fast_hits) = time_per(&mut |p| {
        let (s, c) = p.yaw_rad.sin_cos();
        checker.footprint_collides(&shape, p.x_m, p.y_m, c, s)
    });
    let (sat_ns, sat_hits) = time_per(&mut |p| checker.collides(&shape.at_pose(&p)));
    let (parry_ns, parry_hits) = time_per(&mut |p| world.collides(&params.footprint(&p).inflated(0.15)));
    let reps = 50u32;
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(CollisionChecker::new(&world, &[]));
    }
    let checker_ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(reps);
    let t = Instant::now();
    let free_radius = 0.5 * params.width_m.min(2.0 * params.rear_overhang_m) - checker.clearance().slack_m();
    for _ in 0..reps {
        std::hint::black_box(GridHeuristic::new(checker.clearance(), free_radius, [goal.x_m, goal.y_m]));
    }
    let grid_ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(reps);
    println!(
        "micro: per obstacle set: collision checker with clearance map {checker_ms:.2} ms; per target: grid Dijkstra {grid_ms:.2} ms"
    );
    println!(
        "micro: Reeds-Shepp heuristic (cheapest cost over 48 words) {rs_ns:.0} ns (checksum {acc:.0}); footprint check: \
         planner {fast_ns:.0} ns, exact SAT {sat_ns:.0} ns, World::collides (parry2d) {parry_ns:.0} ns \
         (hits {fast_hits}/{sat_hits}/{parry_hits} of {n})"
    );
}
