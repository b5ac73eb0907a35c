//! Lidar benchmarks that print figures (`cargo bench -p seg-lidar`).
//!
//! One 360-beam scan in the default lot (cars in every slot but S15 and S17, the two
//! targets) with the OV, for each ray-casting candidate, and the whole observation build
//! (scan + push, raw and motion-compensated), and one scan's warp. Two pose sets: "start" (EV across its start region facing east, OV
//! 40 m east of it facing west: the scene at the start of an episode) and "mixed" (EV and
//! OV at random poses along the aisle and the row fronts). Each figure is the median
//! over 15 runs of the time per scan, single-threaded. Arguments filter by name:
//! `cargo bench -p seg-lidar -- sector`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seg_common::bench::{self, Summary};
use seg_lidar::fixtures::default_world;
use seg_lidar::warp::Warp;
use seg_lidar::{
    Lidar, LidarConfig, Observation, ObservationBuilder, ObservationConfig, ParryBvhScene, box_center,
    scan_parry_brute_force,
};
use seg_world::{Obb, Pose2, VehicleParams, VehicleState, World};
use std::f64::consts::PI;
use std::hint::black_box;
use std::time::{Duration, Instant};

const RUNS: usize = 15;
const RUN_TIME: Duration = Duration::from_millis(100);

/// Median microseconds per call of `f(i)` (i cycles through the poses).
fn bench(mut f: impl FnMut(usize)) -> (f64, f64) {
    // Calibrate the iterations per run to ~RUN_TIME, warming up on the way.
    let mut iters = 16usize;
    loop {
        let t = Instant::now();
        for i in 0..iters {
            f(i);
        }
        if t.elapsed() >= RUN_TIME / 4 {
            let per = t.elapsed().as_secs_f64() / iters as f64;
            iters = ((RUN_TIME.as_secs_f64() / per) as usize).max(1);
            break;
        }
        iters *= 2;
    }
    let us: Vec<f64> = (0..RUNS)
        .map(|_| {
            let t = Instant::now();
            for i in 0..iters {
                f(i);
            }
            t.elapsed().as_secs_f64() * 1e6 / iters as f64
        })
        .collect();
    let s = Summary::of(&us);
    (s.median, s.min)
}

/// Runs and prints the benchmark `name` unless a filter argument excludes it.
fn run(name: &str, f: impl FnMut(usize)) {
    if !bench::selected(&bench::filters(), name) {
        return;
    }
    let (median_us, min_us) = bench(f);
    println!("{name:<44} {median_us:>9.2} us  (min {min_us:>8.2})  {:>10.0} /s", 1e6 / median_us);
}

struct Case {
    ego: Pose2,
    ov: Obb,
}

fn start_cases(world: &World, p: &VehicleParams) -> Vec<Case> {
    let r = world.lot().ev_start_region();
    let mut v = Vec::new();
    for iu in 0..8u8 {
        for iv in 0..4u8 {
            let [x, y] = r.lerp(f64::from(iu) / 7.0, f64::from(iv) / 3.0);
            let ov_y = [-1.0, 0.0, 1.0][usize::from((iu + iv) % 3)];
            v.push(Case {
                ego: Pose2::new(x, y, 0.0),
                ov: Obb::new(Pose2::new(x + 40.0, ov_y, PI), 0.5 * p.length_m, 0.5 * p.width_m),
            });
        }
    }
    v
}

fn mixed_cases(world: &World, p: &VehicleParams) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (min, max) = world.lot().bounds();
    let pose = |rng: &mut ChaCha8Rng| {
        Pose2::new(rng.random_range(min[0] + 3.0..max[0] - 3.0), rng.random_range(-2.5..2.5), rng.random_range(-PI..PI))
    };
    (0..64)
        .map(|_| Case { ego: pose(&mut rng), ov: Obb::new(pose(&mut rng), 0.5 * p.length_m, 0.5 * p.width_m) })
        .collect()
}

fn main() {
    if !bench::bench_mode("lidar", "cargo bench -p seg-lidar") {
        return;
    }
    let params = VehicleParams::default();
    let world = match default_world(&[15, 17]) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("cannot build the default world: {e}");
            std::process::exit(1);
        }
    };
    let lidar = match Lidar::new(LidarConfig::default()) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("bad lidar config: {e}");
            std::process::exit(1);
        }
    };
    println!(
        "seg-lidar bench: {} beams, range {} m, {} static boxes + 1 OV, median of {RUNS} runs",
        lidar.beams(),
        lidar.config().range_max_m,
        world.obstacles().len()
    );

    let t = Instant::now();
    let bvh = ParryBvhScene::new(&world);
    println!("parry Bvh build (once per world): {:.1} us", t.elapsed().as_secs_f64() * 1e6);

    for (set, cases) in [("start", start_cases(&world, &params)), ("mixed", mixed_cases(&world, &params))] {
        let n = cases.len();
        let mut scan = lidar.empty_scan();
        run(&format!("[{set}] sector (default), scan_into"), |i| {
            let c = &cases[i % n];
            lidar.scan_into(black_box(&world), &c.ego, std::slice::from_ref(&c.ov), &mut scan);
            black_box(&scan);
        });
        run(&format!("[{set}] sector (default), scan (allocating)"), |i| {
            let c = &cases[i % n];
            black_box(lidar.scan(black_box(&world), &c.ego, std::slice::from_ref(&c.ov)));
        });
        run(&format!("[{set}] parry Bvh over static boxes"), |i| {
            let c = &cases[i % n];
            black_box(bvh.scan(&lidar, &c.ego, std::slice::from_ref(&c.ov)));
        });
        run(&format!("[{set}] parry Cuboid brute force"), |i| {
            let c = &cases[i % n];
            black_box(scan_parry_brute_force(&lidar, black_box(&world), &c.ego, std::slice::from_ref(&c.ov)));
        });

        // The whole observation build: scan + push, buffers reused as a sim loop would;
        // raw, then with the K - 1 older scans redrawn from the current pose.
        let target = world.lot().slot(15).map(|s| s.center).unwrap_or_default();
        let mut obs = Observation::default();
        let mut flat = Vec::new();
        let states: Vec<VehicleState> = cases
            .iter()
            .map(|c| VehicleState { speed_mps: 1.0, ..VehicleState::at_rest(params.rear_axle_from_center(&c.ego)) })
            .collect();
        for (label, motion_compensate) in [("", false), (", compensated", true)] {
            let cfg = ObservationConfig { motion_compensate, ..ObservationConfig::default() };
            let mut builder = match ObservationBuilder::new(&cfg, lidar.config()) {
                Ok(b) => b,
                Err(e) => {
                    eprintln!("bad observation config: {e}");
                    std::process::exit(1);
                }
            };
            let mut push = |i: usize, obs: &mut Observation| {
                let c = &cases[i % n];
                let s = &states[i % n];
                lidar.scan_into(&world, &box_center(s, &params), std::slice::from_ref(&c.ov), &mut scan);
                if builder.push_into(&scan, s, &params, &target, obs).is_err() {
                    std::process::exit(1);
                }
            };
            run(&format!("[{set}] observation: scan + push{label}"), |i| {
                push(i, &mut obs);
                black_box(&obs);
            });
            if !motion_compensate {
                run(&format!("[{set}] observation: scan + push + flat"), |i| {
                    push(i, &mut obs);
                    obs.flat_into(&mut flat);
                    black_box(&flat);
                });
            }
        }
        // One warp of a scan taken 0.5 m behind, a kept `Warp` against a new one per call.
        let scans: Vec<(Pose2, Vec<f32>, Pose2, Vec<f32>)> = cases
            .iter()
            .map(|c| {
                let from = Pose2::new(
                    c.ego.x_m - 0.5 * c.ego.yaw_rad.cos(),
                    c.ego.y_m - 0.5 * c.ego.yaw_rad.sin(),
                    c.ego.yaw_rad,
                );
                let old = lidar.scan(&world, &from, std::slice::from_ref(&c.ov)).ranges_m;
                let now = lidar.scan(&world, &c.ego, std::slice::from_ref(&c.ov)).ranges_m;
                (from, old, c.ego, now)
            })
            .collect();
        let mut warp = Warp::new(lidar.beams());
        let mut out = vec![0.0f32; lidar.beams()];
        run(&format!("[{set}] warp (Warp kept)"), |i| {
            let (from, old, to, now) = &scans[i % n];
            warp.warp_into(old, from, to, now, 0.0, 80.0, &mut out);
            black_box(&out);
        });
        run(&format!("[{set}] warp (a new Warp each call)"), |i| {
            let (from, old, to, now) = &scans[i % n];
            Warp::new(old.len()).warp_into(old, from, to, now, 0.0, 80.0, &mut out);
            black_box(&out);
        });
    }
}
