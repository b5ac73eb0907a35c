//! The test suite's fuzz run: every target, 10^4 mutated inputs (seed 0), no panic, no
//! oracle violation, no hang, no allocation over 1 GiB (the counting allocator is this
//! test binary's global allocator; a hang or an allocation over the limit ends the test
//! binary with the input saved and named on stderr).

use seg_fuzz::alloc::CountingAlloc;
use seg_fuzz::runner::{RunOptions, run_targets, summary_table};
use seg_fuzz::{Env, targets};
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Mutated inputs per target.
const INPUTS: u64 = 10_000;

fn smoke(name: &str) {
    let dir = tempfile::tempdir().expect("temp dir");
    let target = targets::find(name);
    assert_eq!(target.len(), 1, "no target {name}");
    let opts = RunOptions {
        inputs: INPUTS,
        seed: 0,
        crash_dir: dir.path().join("crashes"),
        // The test suite runs many test binaries at once on a small machine: a generous
        // bound, still far below what a real hang takes.
        timeout: Duration::from_secs(10),
        verbose: true,
        ..RunOptions::default()
    };
    let reports = run_targets(&target, &Env::default(), &opts).expect("seeds");
    eprint!("{}", summary_table(&reports));
    let r = &reports[0];
    assert!(r.inputs > INPUTS, "{name}: {} inputs", r.inputs);
    assert!(r.failures.is_empty(), "{name}: {} failing inputs, see above", r.failed_inputs());
}

macro_rules! smoke {
    ($($test:ident => $name:literal),+ $(,)?) => {
        $(
            #[test]
            fn $test() {
                smoke($name);
            }
        )+

        #[test]
        fn every_target_has_a_smoke_test() {
            let covered = [$($name),+];
            for t in targets::all().iter().filter(|t| !t.hidden) {
                assert!(covered.contains(&t.name), "target {} has no smoke test in fuzz/tests/smoke.rs", t.name);
            }
        }
    };
}

smoke! {
    cdr_time => "cdr-time",
    cdr_header => "cdr-header",
    cdr_clock => "cdr-clock",
    cdr_pose2d => "cdr-pose2d",
    cdr_point => "cdr-point",
    cdr_quaternion => "cdr-quaternion",
    cdr_pose => "cdr-pose",
    cdr_laser_scan => "cdr-laser-scan",
    cdr_vehicle_state => "cdr-vehicle-state",
    cdr_control_command => "cdr-control-command",
    cdr_path_point => "cdr-path-point",
    cdr_expert_action => "cdr-expert-action",
    cdr_scenario => "cdr-scenario",
    cdr_episode_metrics => "cdr-episode-metrics",
    cdr_episode_event => "cdr-episode-event",
    cdr_step_status => "cdr-step-status",
    bag_reader => "bag-reader",
    bag_recover => "bag-recover",
    dataset_build => "dataset-build",
    launch => "launch",
    set => "set",
    checkpoint => "checkpoint",
}
