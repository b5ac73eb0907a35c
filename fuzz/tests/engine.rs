//! Tests of the engine itself: a failing target is found and reported with its input
//! saved (panic, oracle, allocation over the limit, hang), runs are reproducible, and
//! the command line does what its help says. The allocation and hang checks end the
//! process, so those run the `seg-fuzz` binary.

use seg_fuzz::runner::{FailureKind, RunOptions, run_input, run_targets};
use seg_fuzz::{Env, Outcome, targets};
use std::path::Path;
use std::process::{Command, Output};

fn seg_fuzz(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_seg-fuzz")).args(args).output().expect("run seg-fuzz")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The files saved under `dir/target`.
fn saved(dir: &Path, target: &str) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir.join(target)) {
        for e in entries.flatten() {
            out.push(std::fs::read(e.path()).expect("read saved input"));
        }
    }
    out
}

fn options(dir: &Path, inputs: u64) -> RunOptions {
    RunOptions { inputs, seed: 3, crash_dir: dir.to_path_buf(), verbose: false, ..RunOptions::default() }
}

#[test]
fn a_panic_on_a_byte_pattern_is_found_and_its_input_saved() {
    let dir = tempfile::tempdir().expect("temp dir");
    let target = targets::find("selftest-panic");
    let reports = run_targets(&target, &Env::default(), &options(dir.path(), 20_000)).expect("run");
    let f = &reports[0].failures;
    assert_eq!(f.len(), 1, "{f:?}");
    assert_eq!(f[0].kind, FailureKind::Panic);
    assert!(f[0].message.contains("selftest: found the byte pattern") && f[0].message.contains("selftest.rs"));
    let inputs = saved(dir.path(), "selftest-panic");
    assert!(!inputs.is_empty() && inputs.len() as u64 <= f[0].count.min(3));
    for input in inputs {
        let r = run_input(target[0], &input, &mut Outcome::default());
        assert!(matches!(r, Err((FailureKind::Panic, _))), "a saved input panics again");
    }
}

#[test]
fn an_oracle_violation_is_reported() {
    let dir = tempfile::tempdir().expect("temp dir");
    let target = targets::find("selftest-oracle");
    let reports = run_targets(&target, &Env::default(), &options(dir.path(), 5_000)).expect("run");
    let f = &reports[0].failures;
    assert!(!f.is_empty() && f.iter().all(|f| f.kind == FailureKind::Oracle), "{f:?}");
    assert!(saved(dir.path(), "selftest-oracle").iter().all(|i| i.len() < 4));
}

#[test]
fn the_binary_exits_1_on_a_failure_and_repro_replays_the_saved_input() {
    let dir = tempfile::tempdir().expect("temp dir");
    let crashes = dir.path().to_str().expect("utf-8 path");
    let o = seg_fuzz(&["run", "selftest-panic", "--inputs", "20000", "--crash-dir", crashes]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("FAILED selftest-panic (Panic"), "{}", text(&o));
    let file = std::fs::read_dir(dir.path().join("selftest-panic")).expect("saved").flatten().next().expect("one");
    let o = seg_fuzz(&["repro", "selftest-panic", file.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("FAILED (Panic): selftest: found the byte pattern"), "{}", text(&o));
}

#[test]
fn an_allocation_over_the_limit_ends_the_run_with_the_input_saved() {
    // The target asks for 2 GiB of capacity: refused before the system allocator sees it.
    let dir = tempfile::tempdir().expect("temp dir");
    let o = seg_fuzz(&["run", "selftest-alloc", "--inputs", "10", "--crash-dir", dir.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("allocation over the limit: a request for 2.0 GiB"), "{t}");
    assert!(t.contains("selftest::alloc_big"), "the report names the allocating code: {t}");
    assert_eq!(saved(dir.path(), "selftest-alloc").len(), 1);
}

#[test]
fn the_allocation_limit_counts_what_an_input_holds_at_once() {
    // Three 400 MiB capacities, each under the limit, 1.2 GiB together.
    let dir = tempfile::tempdir().expect("temp dir");
    let o =
        seg_fuzz(&["run", "selftest-alloc-sum", "--inputs", "10", "--crash-dir", dir.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o));
    assert!(text(&o).contains("a request for 400.0 MiB with 800.0 MiB already live"), "{}", text(&o));
    // A higher limit lets it through.
    let o = seg_fuzz(&[
        "run",
        "selftest-alloc-sum",
        "--inputs",
        "10",
        "--max-alloc-mb",
        "2048",
        "--crash-dir",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
}

#[test]
fn a_hang_ends_the_run_with_the_input_saved() {
    let dir = tempfile::tempdir().expect("temp dir");
    let o = seg_fuzz(&[
        "run",
        "selftest-hang",
        "--inputs",
        "100000",
        "--timeout-ms",
        "200",
        "--crash-dir",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("hang: one input ran longer than 200 ms"), "{}", text(&o));
    let inputs = saved(dir.path(), "selftest-hang");
    assert_eq!(inputs.len(), 1);
    assert!(inputs[0].contains(&b'H'), "the saved input is the sleeping one");
}

#[test]
fn runs_are_reproducible() {
    let dir = tempfile::tempdir().expect("temp dir");
    let target = targets::find("cdr-laser-scan");
    let run = |seed| {
        let opts = RunOptions { seed, ..options(dir.path(), 3_000) };
        let r = run_targets(&target, &Env::default(), &opts).expect("run").remove(0);
        (r.inputs, r.corpus, r.outcomes)
    };
    assert_eq!(run(5), run(5));
}

#[test]
fn list_names_every_target_and_hides_the_selftests() {
    let o = seg_fuzz(&["list"]);
    assert!(o.status.success());
    let t = text(&o);
    for target in targets::all() {
        assert_eq!(t.contains(target.name), !target.hidden, "{}", target.name);
    }
    assert!(text(&seg_fuzz(&["list", "--all"])).contains("selftest-hang"));
    let o = seg_fuzz(&["run", "no-such-target"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}
