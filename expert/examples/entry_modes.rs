//! How the noise-free expert enters its target slots, and how that changes with the
//! planner's settings (diagnosis of the S16 manoeuvre, docs/findings/2026-12-22-learning-gap.md):
//!
//! `cargo run -p seg-expert --example entry_modes -- <slots, e.g. 15,16> <episodes per (type, slot)> [key=value ...]`
//!
//! Each `key=value` sets a `PlannerConfig` field of the EV's expert (`gear_switch_cost_m=40`,
//! `safety_margin_m=0.1`, ...; the OV keeps the defaults). Prints, per (type, slot): the
//! outcomes, and how many of the first plans have 0, 1, 2, ... gear changes, with their
//! gear runs (m) for the first one.

use seg_expert::{ExpertConfig, ExpertPair};
use seg_world::{Env, EnvConfig, Outcome, Scenario, TaskType};
use std::collections::BTreeMap;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let slots: Vec<u8> =
        args.first().map_or("15,16", String::as_str).split(',').map(|s| s.parse().expect("slot")).collect();
    let n: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let mut cfg = ExpertConfig { epsilon: 0.0, ..ExpertConfig::default() };
    // The overrides as a TOML table; unnamed fields keep their defaults.
    let table = args.iter().skip(2).map(String::as_str).collect::<Vec<_>>().join("\n");
    cfg.planner = toml::from_str(&table).expect("planner settings (key=value, TOML values)");
    let env_cfg = EnvConfig::default();
    for task in [TaskType::I, TaskType::Ii, TaskType::Iii] {
        for &slot in &slots {
            let mut outcomes: BTreeMap<String, u32> = BTreeMap::new();
            let mut cusps: BTreeMap<usize, u32> = BTreeMap::new();
            let mut example: BTreeMap<usize, String> = BTreeMap::new();
            for k in 0..n {
                let seed = 10_000 + k;
                let scenario = Scenario::generate(&env_cfg, seed, task, slot).expect("scenario");
                let mut env = Env::with_scenario(env_cfg.clone(), &scenario).expect("env");
                let mut pair = ExpertPair::new(&env, &cfg, seed).expect("experts");
                let mut first: Option<Vec<String>> = None;
                while env.episode_result().is_none() {
                    let (ev, ov) = pair.act(&env);
                    if first.is_none()
                        && let Some(p) = pair.ev.path()
                    {
                        first = Some(
                            p.segments()
                                .iter()
                                .map(|s| format!("{:?} {:.1}", s[0].gear, s.last().map_or(0.0, |l| l.s_m) - s[0].s_m))
                                .collect(),
                        );
                    }
                    env.step(ev.executed, ov.map(|o| o.executed));
                }
                let r = env.episode_result().expect("result");
                let what = match r.outcome {
                    Outcome::Collision => format!("collision {:?}", r.collision.as_ref().map(|c| c.with)),
                    o => format!("{o:?}"),
                };
                *outcomes.entry(what).or_default() += 1;
                let segs = first.unwrap_or_default();
                let c = segs.len().saturating_sub(1);
                *cusps.entry(c).or_default() += 1;
                example.entry(c).or_insert_with(|| segs.join(", "));
            }
            println!("type {task:?} S{slot}: {outcomes:?}");
            for (c, count) in &cusps {
                println!("    {c} gear changes: {count} (e.g. {})", example[c]);
            }
        }
    }
}
