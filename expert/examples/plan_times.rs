//! Planner time and expansions of every plan the experts make in closed loop (first plans
//! and replans, EV and OV), over a sweep of world scenarios:
//! `cargo run --release -p seg-expert --example plan_times -- [SEEDS] [EPSILON] [SLOTS]`
//! (defaults: 2 seeds per cell, epsilon 0, all 32 slots; SLOTS like `15,16`).
//! Scenario seeds are `1000 + k`, the EV's noise seed the scenario seed: the same
//! distribution as `seg-sim rollout`, not the same episodes.

use seg_expert::{ExpertConfig, ExpertDriver, ExpertPair};
use seg_world::{Env, EnvConfig, Scenario, TaskType};

fn plans_made(d: &ExpertDriver) -> u32 {
    d.replans() + u32::from(d.path().is_some())
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(2);
    let eps: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let slots: Vec<u8> = args
        .get(2)
        .map_or_else(|| (1..=32).collect(), |s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect());
    let env_cfg = EnvConfig::default();
    let cfg = ExpertConfig { epsilon: eps, ..ExpertConfig::default() };
    let (mut ms, mut exps) = (Vec::new(), Vec::new());
    let mut episodes = 0;
    for task in TaskType::ALL {
        for &slot in &slots {
            for k in 0..seeds {
                let seed = 1000 + k;
                let scenario = Scenario::generate(&env_cfg, seed, task, slot).expect("scenario");
                let mut env = Env::with_scenario(env_cfg.clone(), &scenario).expect("env");
                let mut pair = ExpertPair::new(&env, &cfg, seed).expect("experts");
                let (mut ev_n, mut ov_n) = (0, 0);
                while !env.done() {
                    let (ev, ov) = pair.act(&env);
                    for (d, n) in std::iter::once((&pair.ev, &mut ev_n)).chain(pair.ov.as_ref().map(|d| (d, &mut ov_n)))
                    {
                        let now = plans_made(d);
                        if now != *n {
                            *n = now;
                            let st = d.planner().last_stats();
                            ms.push(st.elapsed.as_secs_f64() * 1e3);
                            exps.push(st.expansions as f64);
                        }
                    }
                    env.step(ev.executed, ov.map(|o| o.executed));
                }
                episodes += 1;
            }
        }
    }
    ms.sort_by(f64::total_cmp);
    exps.sort_by(f64::total_cmp);
    println!(
        "{episodes} episodes (types i/ii/iii, {} slots, {seeds} seeds, epsilon {eps}), {} plans: time ms median {:.2} p95 {:.2} max {:.2}; expansions median {} p95 {} max {}",
        slots.len(),
        ms.len(),
        percentile(&ms, 0.5),
        percentile(&ms, 0.95),
        ms.last().copied().unwrap_or(f64::NAN),
        percentile(&exps, 0.5),
        percentile(&exps, 0.95),
        exps.last().copied().unwrap_or(f64::NAN)
    );
}
