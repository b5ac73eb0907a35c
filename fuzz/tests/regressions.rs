//! Every input the fuzzer found failing, kept in `fuzz/regressions/<target>/<name>`,
//! replayed on its target: no panic, no oracle violation, and (under the counting
//! allocator, with a 64 MiB limit: these inputs are a few KiB) no large allocation. The
//! fixes and their own tests live in the crates: see fuzz/README.md, "Crashes found".

use seg_fuzz::alloc::CountingAlloc;
use seg_fuzz::runner::{RunOptions, run_one};
use seg_fuzz::{Outcome, targets};
use std::path::PathBuf;
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn replay(target: &str, name: &str) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("regressions").join(target).join(name);
    let input = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let t = targets::find(target).into_iter().next().unwrap_or_else(|| panic!("no target {target}"));
    let dir = tempfile::tempdir().expect("temp dir");
    let opts = RunOptions {
        crash_dir: dir.path().to_path_buf(),
        timeout: Duration::from_secs(10),
        max_alloc: 64 << 20,
        ..RunOptions::default()
    };
    if let Err((kind, message)) = run_one(t, &input, &opts, Outcome::default()) {
        panic!("{}: {kind:?}: {message}", path.display());
    }
}

macro_rules! regressions {
    ($($test:ident => $target:literal / $name:literal),+ $(,)?) => {
        $(
            #[test]
            fn $test() {
                replay($target, $name);
            }
        )+

        #[test]
        fn every_saved_input_is_replayed() {
            let listed = [$(($target, $name)),+];
            let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("regressions");
            for t in std::fs::read_dir(&dir).expect("fuzz/regressions").flatten() {
                for f in std::fs::read_dir(t.path()).expect("target folder").flatten() {
                    let (target, name) = (t.file_name(), f.file_name());
                    let (target, name) = (target.to_string_lossy(), name.to_string_lossy());
                    assert!(
                        listed.contains(&(target.as_ref(), name.as_ref())),
                        "fuzz/regressions/{target}/{name} has no test in fuzz/tests/regressions.rs"
                    );
                }
            }
        }
    };
}

regressions! {
    regression_bag_reader_metadata_string_1_7_gib => "bag-reader" / "metadata-string-1.7gib",
    regression_bag_reader_chunk_record_past_compressed_size => "bag-reader" / "chunk-record-past-compressed-size",
    regression_bag_reader_statistics_count_overflow => "bag-reader" / "statistics-count-overflow",
    regression_bag_reader_statistics_end_before_start => "bag-reader" / "statistics-end-before-start",
    regression_bag_reader_summary_chunk_index_string_70_mib => "bag-reader" / "summary-chunk-index-string-70mib",
    regression_bag_recover_chunk_record_past_compressed_size => "bag-recover" / "chunk-record-past-compressed-size",
    regression_dataset_build_end_event_huge_tick_count => "dataset-build" / "end-event-huge-tick-count",
    regression_checkpoint_min_policy_weights_overflow => "checkpoint" / "min-policy-weights-overflow",
    regression_checkpoint_scan_std_beam_count => "checkpoint" / "scan-std-beam-count",
}
