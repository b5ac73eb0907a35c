//! Per-tick inference times: a counter and a p50/p95 summary.

use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Every recorded per-tick time, in microseconds.
#[derive(Clone, Debug, Default)]
pub struct InferenceTimes {
    micros: Vec<f64>,
}

/// Summary of [`InferenceTimes`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSummary {
    /// Ticks measured.
    pub ticks: usize,
    /// Median, microseconds.
    pub p50_us: f64,
    /// 95th percentile, microseconds.
    pub p95_us: f64,
    /// Largest, microseconds.
    pub max_us: f64,
    /// Mean, microseconds.
    pub mean_us: f64,
}

impl InferenceTimes {
    /// Adds one tick's time.
    pub fn record(&mut self, d: Duration) {
        self.micros.push(d.as_secs_f64() * 1e6);
    }

    /// Adds every time of `other`.
    pub fn extend(&mut self, other: &InferenceTimes) {
        self.micros.extend_from_slice(&other.micros);
    }

    /// Ticks measured.
    pub fn count(&self) -> usize {
        self.micros.len()
    }

    /// p50, p95, max and mean (nearest-rank percentiles); all 0 without samples.
    pub fn summary(&self) -> TimeSummary {
        let n = self.micros.len();
        if n == 0 {
            return TimeSummary::default();
        }
        let mut v = self.micros.clone();
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| v[((p * n as f64).ceil() as usize).clamp(1, n) - 1];
        TimeSummary {
            ticks: n,
            p50_us: rank(0.5),
            p95_us: rank(0.95),
            max_us: v[n - 1],
            mean_us: v.iter().sum::<f64>() / n as f64,
        }
    }
}

impl std::fmt::Display for TimeSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "policy inference: {} ticks, p50 {:.0} us, p95 {:.0} us, max {:.0} us, mean {:.0} us",
            self.ticks, self.p50_us, self.p95_us, self.max_us, self.mean_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let mut t = InferenceTimes::default();
        assert_eq!(t.summary(), TimeSummary::default());
        for us in (1..=100).rev() {
            t.record(Duration::from_micros(us));
        }
        let s = t.summary();
        assert_eq!(s.ticks, 100);
        assert!((s.p50_us - 50.0).abs() < 1e-6, "{s:?}");
        assert!((s.p95_us - 95.0).abs() < 1e-6, "{s:?}");
        assert!((s.max_us - 100.0).abs() < 1e-6, "{s:?}");
        assert!((s.mean_us - 50.5).abs() < 1e-6, "{s:?}");
    }
}
