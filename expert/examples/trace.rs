//! Prints one closed-loop expert episode tick by tick (diagnosis):
//! `cargo run -p seg-expert --example trace -- <type i|ii|iii> <slot> <scenario seed> [epsilon] [noise seed]`.
//! The noise seed defaults to the one `seg-sim rollout` derives from the scenario seed.

use seg_expert::{DriverStatus, ExpertConfig, ExpertPair};
use seg_world::{Env, EnvConfig, Scenario, TaskType};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let task = match args.first().map(String::as_str) {
        Some("ii") => TaskType::Ii,
        Some("iii") => TaskType::Iii,
        _ => TaskType::I,
    };
    let slot: u8 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(15);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let eps: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let noise_seed: u64 =
        args.get(4).and_then(|s| s.parse().ok()).unwrap_or_else(|| seg_world::seeds::ego_noise_seed(seed));
    let env_cfg = EnvConfig::default();
    let scenario = Scenario::generate(&env_cfg, seed, task, slot).expect("scenario");
    let mut env = Env::with_scenario(env_cfg, &scenario).expect("env");
    let cfg = ExpertConfig { epsilon: eps, ..ExpertConfig::default() };
    let mut pair = ExpertPair::new(&env, &cfg, noise_seed).expect("experts");
    println!("EV start {:?} target {:?}", env.ev().pose, pair.ev.target());
    let mut plans = 0;
    while !env.done() {
        let (ev_in, ov_in) = ExpertPair::inputs(&env);
        let ev = pair.ev.act(&ev_in);
        let ov = pair.ov.as_mut().zip(ov_in.as_ref()).map(|(d, i)| d.act(i));
        let n = pair.ev.replans() + u32::from(pair.ev.path().is_some());
        if n != plans
            && let Some(p) = pair.ev.path()
        {
            plans = n;
            let st = pair.ev.planner().last_stats();
            let segs: Vec<String> = p
                .segments()
                .iter()
                .map(|s| format!("{:?} {:.2} m", s[0].gear, s.last().map_or(0.0, |l| l.s_m) - s[0].s_m))
                .collect();
            println!(
                "  PLAN #{plans} t {:.1}: {} exp, {:?}, found by {:?}, margin {:.3}, polished {}, from {:?}: {}",
                ev_in.time_s,
                st.expansions,
                st.elapsed,
                st.found_by,
                st.margin_m,
                st.polished,
                ev_in.own.pose,
                segs.join(", ")
            );
            if std::env::var_os("DUMP_PATH").is_some() {
                dump_path(p, 5);
            }
        }
        let st = env.step(ev.executed, ov.map(|o| o.executed));
        let e = ev.tracking.unwrap_or_default();
        if ev.status != DriverStatus::Waiting || ev_in.tick.is_multiple_of(20) {
            println!(
                "t {:5.1} {:?} seg {:?} v {:+.2} steer {:+.3} pose ({:.2},{:.2},{:+.3}) lat {:+.3} head {:+.3} rem {:.2} a* ({:+.1},{:+.1},{:+.0}) prop ({:+.2},{:+.2}) noise {}",
                ev_in.time_s,
                ev.status,
                pair.ev.tracker().map(seg_expert::Tracker::segment),
                ev_in.own.speed_mps,
                ev_in.own.steer_rad,
                ev_in.own.pose.x_m,
                ev_in.own.pose.y_m,
                ev_in.own.pose.yaw_rad,
                e.lateral_m,
                e.heading_rad,
                e.remaining_m,
                ev.executed.accel,
                ev.executed.steer,
                ev.executed.gear,
                ev.proposal.accel,
                ev.proposal.steer,
                ev.noise
            );
        }
        if st.done.is_some() {
            println!("END {:?}", env.episode_result());
        }
    }
}

/// Prints a path's gear and steering curvature every `every` points (diagnosis).
#[allow(dead_code)]
fn dump_path(p: &seg_expert::Path, every: usize) {
    for (i, q) in p.points.iter().enumerate() {
        if i % every == 0 || p.points.get(i + 1).is_some_and(|n| n.gear != q.gear) || i + 1 == p.points.len() {
            println!(
                "    s {:6.2} {:?} k {:+.4} pose ({:.2},{:.2},{:+.3})",
                q.s_m, q.gear, q.curvature_1pm, q.pose.x_m, q.pose.y_m, q.pose.yaw_rad
            );
        }
    }
}
