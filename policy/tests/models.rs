//! The committed checkpoints (`models/`, models/README.md): they load with this build's
//! code, keep the executor they were certified with, and their certified tables hold
//! 240 episodes per task type and split. Both parked every type i episode of S15 in
//! certification (120 of 120), so the first of them must park here too: a change to
//! the checkpoint format, the normaliser, the observation or the executor that broke
//! them would show as a failure of this test. The shadow expert diagnostic is tested
//! on the same checkpoint.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use seg_eval::report::Table;
use seg_policy::PolicyDriver;
use seg_policy::eval::{EvalOptions, Split, evaluate};
use seg_world::{Executor, TaskType};
use std::path::{Path, PathBuf};

fn model(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models").join(rel)
}

/// The first type i episode at S15, which both committed checkpoints park.
fn one_s15_type_i() -> EvalOptions {
    EvalOptions {
        types: vec![TaskType::I],
        split: Split::Id,
        slots: Some(vec![15]),
        episodes_per_cell: 1,
        ..EvalOptions::default()
    }
}

#[test]
fn committed_checkpoints_load_and_park_a_certified_episode() {
    for rel in ["best", "paper/cql"] {
        let dir = model(rel);
        let driver = PolicyDriver::load(&dir).unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
        assert_eq!(driver.executor(), Executor::ErrorDiffusion, "{rel}");
        for stem in ["id", "ood"] {
            let p = dir.join(format!("eval/eval-{stem}.json"));
            let t: Table = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            assert_eq!(t.rows.len(), 3, "{}", p.display());
            assert!(t.rows.iter().all(|r| r.metrics.episodes == 240), "{}", p.display());
        }
        let opts =
            EvalOptions { types: vec![TaskType::I], split: Split::Id, episodes_per_cell: 1, ..EvalOptions::default() };
        let run = evaluate(&dir, &opts, &|_, _| {}).unwrap();
        let s15 = run.episodes.iter().find(|e| e.slot == 15).unwrap();
        assert_eq!(
            s15.result.outcome.as_str(),
            "success",
            "{rel}: type i S15 episode 0 ended {:?}",
            s15.result.outcome
        );
    }
}

/// `--shadow`: one row per tick beside the policy's own action, and the summary has the
/// episode's cell; the policy's action column is the one the episode executed from.
#[test]
fn shadow_expert_rows_follow_every_tick_of_the_policy() {
    let dir = model("best");
    let opts = EvalOptions {
        types: vec![TaskType::I, TaskType::Iii],
        split: Split::Id,
        episodes_per_cell: 1,
        shadow: true,
        ..EvalOptions::default()
    };
    let run = evaluate(&dir, &opts, &|_, _| {}).unwrap();
    let e = run.episodes.iter().find(|e| e.slot == 15 && e.task_type == TaskType::I).unwrap();
    assert_eq!(e.shadow.len(), e.ticks as usize, "one shadow row per tick");
    // What the shadow saw: no OV in type i (-1), an OV at a real distance in type iii,
    // and the shadow's status, tracking somewhere.
    assert_eq!(e.shadow_context.len(), e.shadow.len());
    assert!(e.shadow_context.iter().all(|c| c[0] == -1.0), "an OV distance in type i");
    assert!(e.shadow_context.iter().all(|c| c[3] == -1.0 && c[4] == -1.0), "an OV speed in type i");
    assert!(e.shadow_context.iter().any(|c| c[2] > 0.5), "the EV never moved");
    let iii = run.episodes.iter().find(|e| e.slot == 15 && e.task_type == TaskType::Iii).unwrap();
    assert_eq!(iii.shadow_context.len(), iii.ticks as usize);
    assert!(iii.shadow_context.iter().all(|c| c[0] > 0.5 && c[0] < 200.0), "OV distances out of the lot");
    assert!(iii.shadow_context.iter().all(|c| (0.0..=4.0).contains(&c[1])));
    let tracking = f32::from(seg_msgs::ExpertAction::STATUS_TRACKING);
    assert!(iii.shadow_context.iter().any(|c| c[1] == tracking), "the shadow never tracked");
    let gaps: Vec<f32> = iii.shadow_context.iter().map(|c| c[0]).collect();
    assert!(gaps.windows(2).any(|w| (w[0] - w[1]).abs() > 1e-3), "the OV distance never changed");
    // The OV drives (type iii: it goes first) and parks, then stands.
    assert!(iii.shadow_context.iter().any(|c| c[3].abs() > 0.5), "the OV never moved");
    assert!(iii.shadow_context.iter().all(|c| c[4] == 0.0 || c[4] == 1.0));
    let parked = iii.shadow_context.iter().position(|c| c[4] == 1.0);
    if let Some(p) = parked {
        assert!(iii.shadow_context[p..].iter().all(|c| c[4] == 1.0 && c[3].abs() < 1e-6), "a parked OV moved");
    }
    assert_eq!(e.shadow.len(), e.ev_actions.len());
    // The expert's proposal is a real one (it steers somewhere in the episode) and
    // differs from the policy's action (two different drivers).
    assert!(e.shadow.iter().any(|r| r[4].abs() > 0.05), "the shadow expert never steered");
    assert!(e.shadow.iter().any(|r| (r[0] - r[3]).abs() > 1e-3));
    let md = seg_policy::eval::shadow_summary(&run.episodes).unwrap();
    assert!(md.contains("| i | S15 | success | 1 |"), "{md}");
    assert!(md.contains("| iii | S15 |"), "{md}");
    // Without --shadow, no rows and no summary.
    let plain = evaluate(&dir, &EvalOptions { shadow: false, ..opts }, &|_, _| {}).unwrap();
    assert!(plain.episodes.iter().all(|e| e.shadow.is_empty() && e.shadow_context.is_empty()));
    assert!(seg_policy::eval::shadow_summary(&plain.episodes).is_none());
}

/// `--shield`: the shield's braking is counted per episode and shows in the executed
/// actions; a margin no car can keep (3 m, wider than the aisle's clearance) brakes on
/// most ticks, so the episode no longer parks; without the shield nothing is counted.
#[test]
fn the_shield_brakes_where_it_says_and_not_without_it() {
    let dir = model("best");
    let opts = one_s15_type_i();
    let plain = evaluate(&dir, &opts, &|_, _| {}).unwrap();
    assert!(plain.episodes.iter().all(|e| e.shield_braked == 0));
    // A usual margin: the episode that parks without it still parks.
    let usual = EvalOptions { shield: Some(seg_policy::ShieldConfig::default()), ..opts.clone() };
    let run = evaluate(&dir, &usual, &|_, _| {}).unwrap();
    assert_eq!(run.episodes[0].result.outcome.as_str(), "success");
    let wide = EvalOptions {
        shield: Some(seg_policy::ShieldConfig { margin_m: 3.0, ..seg_policy::ShieldConfig::default() }),
        ..opts
    };
    let run = evaluate(&dir, &wide, &|_, _| {}).unwrap();
    let e = &run.episodes[0];
    assert!(e.shield_braked > e.ticks / 2, "braked on {} of {} ticks", e.shield_braked, e.ticks);
    let full_brakes = e.ev_actions.iter().filter(|a| a[0] == -1.0).count();
    assert!(full_brakes >= e.shield_braked as usize, "{full_brakes} full brakes, {} shield ticks", e.shield_braked);
    assert_ne!(e.result.outcome.as_str(), "success");
}

/// `--q-select`: the paper protocol's CQL keeps its critics; with a margin no value gap
/// reaches, the episode is the plain one, action for action; with any gap accepted, the
/// critics' choices are counted and change the executed actions. An ensemble has no
/// critics and is refused, naming why.
#[test]
fn critic_guided_choice_keeps_the_policy_below_its_margin_and_needs_critics() {
    let dir = model("paper/cql");
    let opts = one_s15_type_i();
    let plain = evaluate(&dir, &opts, &|_, _| {}).unwrap();
    let never = EvalOptions { q_select: Some(seg_policy::QSelectConfig { radius: 1, margin: 1e9 }), ..opts.clone() };
    let held = evaluate(&dir, &never, &|_, _| {}).unwrap();
    assert_eq!(held.episodes[0].q_overrides, 0);
    assert_eq!(held.episodes[0].ev_actions, plain.episodes[0].ev_actions, "below the margin: the policy's actions");
    let always = EvalOptions { q_select: Some(seg_policy::QSelectConfig { radius: 1, margin: -1e9 }), ..opts };
    let run = evaluate(&dir, &always, &|_, _| {}).unwrap();
    let e = &run.episodes[0];
    assert!(e.q_overrides > 0, "the critics never chose another action");
    assert_ne!(e.ev_actions, plain.episodes[0].ev_actions);
    assert!(plain.episodes.iter().all(|e| e.q_overrides == 0));
    let mut ensemble = PolicyDriver::load(&model("best")).unwrap();
    let err = format!("{:#}", ensemble.set_q_select(Some(seg_policy::QSelectConfig::default())).unwrap_err());
    assert!(err.contains("keeps no critics"), "{err}");
}
