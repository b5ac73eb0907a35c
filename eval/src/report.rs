//! The paper's metrics tables (method x task type) as text, Markdown, CSV and the JSON
//! shape every evaluation command prints:
//! `{"split": "15,16", "rows": [{"method": "expert", "task_type": "i", "episodes": N,
//! "tsr": .., "tfr": .., "cr": .., "tr": .., "ape_m": .., "aoe_deg": .., "apt_s": ..,
//! "strict_tsr": .., "tsr_ci95": [lo, hi], "tfr_ci95": .., "cr_ci95": .., "tr_ci95": ..},
//! ..]}` (rates as fractions 0..1, `null` means "no parked episode"; `*_ci95` the 95 %
//! Wilson interval of each rate).

use seg_world::{MetricsRow, TaskType};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// One row of a table: a method on one task type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    pub method: String,
    pub task_type: TaskType,
    #[serde(flatten)]
    pub metrics: MetricsRow,
}

/// A table for one split of target slots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// The target slots, comma separated (e.g. `"15,16"`).
    pub split: String,
    pub rows: Vec<TableRow>,
}

impl Table {
    /// The slots of a split as the table names them.
    pub fn split_name(slots: &[u8]) -> String {
        slots.iter().map(u8::to_string).collect::<Vec<_>>().join(",")
    }

    /// Markdown in the paper's format (rates in percent).
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "Target slots {{{}}}\n", self.split.replace(',', ", "));
        let _ = writeln!(
            s,
            "| Method | Task type | Episodes | TSR (%) [95 % CI] | TFR (%) [95 % CI] | CR (%) [95 % CI] | TR (%) [95 % CI] | APE (m) | AOE (deg) | APT (s) | strict TSR (%) |"
        );
        let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for r in &self.rows {
            let m = &r.metrics;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} |",
                r.method,
                r.task_type,
                m.episodes,
                rate_ci(m.tsr, m.tsr_ci95),
                rate_ci(m.tfr, m.tfr_ci95),
                rate_ci(m.cr, m.cr_ci95),
                rate_ci(m.tr, m.tr_ci95),
                opt(m.ape_m, 3),
                opt(m.aoe_deg, 3),
                opt(m.apt_s, 3),
                100.0 * m.strict_tsr,
            );
        }
        s
    }

    /// CSV with a header line (rates as fractions, empty for "no parked episode").
    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "split,method,task_type,episodes,tsr,tfr,cr,tr,ape_m,aoe_deg,apt_s,strict_tsr,\
             tsr_lo,tsr_hi,tfr_lo,tfr_hi,cr_lo,cr_hi,tr_lo,tr_hi\n",
        );
        for r in &self.rows {
            let m = &r.metrics;
            let o = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6}"));
            let ci = [m.tsr_ci95, m.tfr_ci95, m.cr_ci95, m.tr_ci95]
                .iter()
                .map(|[a, b]| format!("{a:.6},{b:.6}"))
                .collect::<Vec<_>>()
                .join(",");
            let _ = writeln!(
                s,
                "\"{}\",{},{},{},{:.6},{:.6},{:.6},{:.6},{},{},{},{:.6},{}",
                self.split,
                r.method,
                r.task_type,
                m.episodes,
                m.tsr,
                m.tfr,
                m.cr,
                m.tr,
                o(m.ape_m),
                o(m.aoe_deg),
                o(m.apt_s),
                m.strict_tsr,
                ci
            );
        }
        s
    }
}

/// A rate in percent with its 95 % interval: `97.92 [95.1, 99.1]`.
pub fn rate_ci(rate: f64, ci: [f64; 2]) -> String {
    format!("{:.2} [{:.1}, {:.1}]", 100.0 * rate, 100.0 * ci[0], 100.0 * ci[1])
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> TableRow {
        TableRow {
            method: "expert".into(),
            task_type: TaskType::Ii,
            metrics: MetricsRow {
                episodes: 4,
                tsr: 0.75,
                tfr: 0.25,
                cr: 0.0,
                tr: 0.0,
                ape_m: Some(0.5),
                aoe_deg: Some(3.25),
                apt_s: Some(30.0),
                strict_tsr: 0.5,
                tsr_ci95: seg_world::wilson95(3, 4),
                tfr_ci95: seg_world::wilson95(1, 4),
                cr_ci95: seg_world::wilson95(0, 4),
                tr_ci95: seg_world::wilson95(0, 4),
            },
        }
    }

    #[test]
    fn json_has_the_documented_shape() {
        let t = Table { split: Table::split_name(&[15, 16]), rows: vec![row()] };
        let v: serde_json::Value = serde_json::to_value(&t).unwrap();
        assert_eq!(v["split"], "15,16");
        let r = &v["rows"][0];
        for key in [
            "method",
            "task_type",
            "episodes",
            "tsr",
            "tfr",
            "cr",
            "tr",
            "ape_m",
            "aoe_deg",
            "apt_s",
            "strict_tsr",
            "tsr_ci95",
            "tfr_ci95",
            "cr_ci95",
            "tr_ci95",
        ] {
            assert!(r.get(key).is_some(), "missing {key} in {r}");
        }
        assert_eq!(r["task_type"], "ii");
        assert_eq!(r["tsr"], 0.75);
        let back: Table = serde_json::from_value(v).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn markdown_and_csv_show_percent_and_fractions() {
        // A second row with no parked episode: its error columns are "-" (Markdown) and
        // empty (CSV).
        let mut none = row();
        none.task_type = TaskType::Iii;
        none.metrics.tsr = 0.0;
        none.metrics.cr = 1.0;
        none.metrics.tfr = 0.0;
        none.metrics.strict_tsr = 0.0;
        none.metrics.tsr_ci95 = seg_world::wilson95(0, 4);
        none.metrics.cr_ci95 = seg_world::wilson95(4, 4);
        none.metrics.tfr_ci95 = seg_world::wilson95(0, 4);
        (none.metrics.ape_m, none.metrics.aoe_deg, none.metrics.apt_s) = (None, None, None);
        let t = Table { split: "15,16".into(), rows: vec![row(), none] };
        seg_common::snapshot::assert_snapshot(env!("CARGO_MANIFEST_DIR"), "table.md", &t.to_markdown());
        seg_common::snapshot::assert_snapshot(env!("CARGO_MANIFEST_DIR"), "table.csv", &t.to_csv());
    }
}
