//! The committed checkpoints (`models/`, models/README.md): they load with this build's
//! code, keep the executor they were certified with, and their certified tables hold
//! 240 episodes per task type and split. Both parked every type i episode of S15 in
//! certification (120 of 120), so the first of them must park here too: a change to
//! the checkpoint format, the normaliser, the observation or the executor that broke
//! them would show as a failure of this test.

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use seg_policy::PolicyDriver;
use seg_policy::eval::{EvalOptions, Split, evaluate};
use seg_sim::report::Table;
use seg_world::{Executor, TaskType};
use std::path::{Path, PathBuf};

fn model(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models").join(rel)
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
