//! The one harness of the workspace's benchmarks (`cargo bench -p CRATE`): each bench
//! binary (`harness = false`) times its cases with these helpers and prints figures; no
//! bench asserts a time (these machines are shared and noisy: compare ratios of one run).
//!
//! ```no_run
//! use seg_common::bench;
//! if !bench::bench_mode("sim_step", "cargo bench -p seg-world") {
//!     return; // `cargo test --benches` runs the binary without `--bench`: keep it quick
//! }
//! let (runs, _) = bench::repeat(7, || (0..1000).sum::<u64>());
//! println!("sum: median {:.0} ns, max {:.0} ns", runs.median * 1e9, runs.max * 1e9);
//! ```

use std::time::Instant;

/// Whether the binary runs as a benchmark (`--bench` among its arguments, which `cargo
/// bench` passes). Otherwise (`cargo test --benches`, `cargo test --all-targets`) it
/// prints where the figures come from and returns `false`: the caller returns at once.
pub fn bench_mode(name: &str, command: &str) -> bool {
    if std::env::args().any(|a| a == "--bench") {
        return true;
    }
    println!("{name}: run with `{command}` for figures");
    false
}

/// The arguments after the binary's own name that are not flags (`cargo bench -p X --
/// NAME` filters by them), e.g. to run some cases only.
pub fn filters() -> Vec<String> {
    std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect()
}

/// Whether case `name` is selected by `filters` (none: every case; else a case whose
/// name contains one of them).
pub fn selected(filters: &[String], name: &str) -> bool {
    filters.is_empty() || filters.iter().any(|f| name.contains(f.as_str()))
}

/// Order statistics of a sample of timings (any unit); every statistic is NaN for an
/// empty sample (`n = 0`), so a case that measured nothing prints as such.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Sample size.
    pub n: usize,
    /// The median (the upper one of an even sample).
    pub median: f64,
    /// The 95th percentile (nearest rank).
    pub p95: f64,
    pub min: f64,
    pub max: f64,
}

impl Summary {
    /// The statistics of `values` (NaN-free).
    pub fn of(values: &[f64]) -> Self {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |k: usize| v.get(k).copied().unwrap_or(f64::NAN);
        Self {
            n: v.len(),
            median: at(v.len() / 2),
            p95: percentile(&v, 0.95),
            min: at(0),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// The `q`-quantile (0..=1) of the sorted sample `sorted`, nearest rank (NaN when empty).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// Runs `f` `runs` times and returns the wall times in seconds and the last result
/// (keep it, or pass it to `std::hint::black_box`, so the work is not optimised out).
pub fn repeat<T>(runs: usize, mut f: impl FnMut() -> T) -> (Summary, T) {
    assert!(runs > 0, "repeat needs at least one run");
    let mut times = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let out = f();
        times.push(t.elapsed().as_secs_f64());
        last = Some(out);
    }
    (Summary::of(&times), last.expect("runs > 0"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_takes_the_order_statistics() {
        let s = Summary::of(&[5.0, 1.0, 4.0, 2.0, 3.0]);
        assert_eq!((s.n, s.median, s.min, s.max), (5, 3.0, 1.0, 5.0));
        assert_eq!(s.p95, 5.0);
        let even = Summary::of(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!(even.median, 3.0, "the upper median");
        let empty = Summary::of(&[]);
        assert_eq!(empty.n, 0);
        assert!([empty.median, empty.p95, empty.min, empty.max].iter().all(|x| x.is_nan()), "{empty:?}");
        let hundred: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&hundred, 0.95), 95.0);
        assert_eq!(percentile(&hundred, 0.0), 1.0);
        assert!(percentile(&[], 0.5).is_nan());
    }

    #[test]
    fn repeat_runs_the_closure_each_time_and_keeps_its_last_result() {
        let mut calls = 0;
        let (s, last) = repeat(4, || {
            calls += 1;
            calls
        });
        assert_eq!((s.n, last, calls), (4, 4, 4));
        assert!(s.min >= 0.0 && s.min <= s.median && s.median <= s.max);
    }

    #[test]
    fn filters_select_cases_by_substring() {
        let f = vec!["write".to_string(), "read".to_string()];
        assert!(selected(&f, "mcap write, 1 chunk") && selected(&f, "reader"));
        assert!(!selected(&f, "record through zenoh"));
        assert!(selected(&[], "anything"));
    }
}
