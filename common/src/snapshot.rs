//! Snapshot tests: a text the code renders (a report's table, a CSV) compared with the
//! committed file of what it rendered when last reviewed.
//!
//! ```no_run
//! # let markdown = String::new();
//! seg_common::snapshot::assert_snapshot(env!("CARGO_MANIFEST_DIR"), "eval_table.md", &markdown);
//! ```
//!
//! compares `markdown` with `<crate>/tests/snapshots/eval_table.md`. A difference fails
//! the test with the first differing lines; a missing file fails too. To accept a
//! change, run the test with `SEG_UPDATE_SNAPSHOTS=1` (it writes the file and passes),
//! review the file's diff, and commit it.
//!
//! Why not insta: its default update mode depends on the `CI` environment variable, and
//! this project runs the same code paths in CI as on a user's machine. Here the only
//! switch is `SEG_UPDATE_SNAPSHOTS`, which nobody sets by accident.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The variable that makes [`assert_snapshot`] write the snapshot instead of comparing.
pub const UPDATE_VAR: &str = "SEG_UPDATE_SNAPSHOTS";

/// Where [`assert_snapshot`] keeps the snapshot `name` of the crate at `manifest_dir`.
pub fn snapshot_path(manifest_dir: &str, name: &str) -> PathBuf {
    Path::new(manifest_dir).join("tests").join("snapshots").join(name)
}

/// Compares `actual` with the committed snapshot `name` of the crate at `manifest_dir`
/// (pass `env!("CARGO_MANIFEST_DIR")`); panics naming the file and the first differing
/// lines. With `SEG_UPDATE_SNAPSHOTS=1` in the environment it writes `actual` there.
pub fn assert_snapshot(manifest_dir: &str, name: &str, actual: &str) {
    let update = std::env::var(UPDATE_VAR).is_ok_and(|v| v == "1");
    if let Err(msg) = check(&snapshot_path(manifest_dir, name), actual, update) {
        panic!("{msg}");
    }
}

/// [`assert_snapshot`]'s work, with the update switch given: `Err` is the failure's text.
pub fn check(path: &Path, actual: &str, update: bool) -> Result<(), String> {
    if update {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
        }
        std::fs::write(path, actual).map_err(|e| format!("writing snapshot {}: {e}", path.display()))?;
        eprintln!("snapshot {} written ({UPDATE_VAR}=1): review its diff and commit it", path.display());
        return Ok(());
    }
    let expected = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(format!(
                "snapshot {} does not exist: run the test with {UPDATE_VAR}=1 to write it, review it and commit it",
                path.display()
            ));
        }
        Err(e) => return Err(format!("reading snapshot {}: {e}", path.display())),
    };
    if expected == actual {
        return Ok(());
    }
    Err(format!(
        "the text differs from snapshot {} (- snapshot, + now); if the change is intended, run the test with \
         {UPDATE_VAR}=1 and commit the file:\n{}",
        path.display(),
        line_diff(&expected, actual, 12)
    ))
}

/// The lines where `expected` and `actual` differ, position by position (at most `max`
/// pairs), as `-N: line` / `+N: line`, then the line counts if they differ.
pub fn line_diff(expected: &str, actual: &str, max: usize) -> String {
    let (e, a): (Vec<&str>, Vec<&str>) = (expected.lines().collect(), actual.lines().collect());
    let mut out = String::new();
    let mut shown = 0;
    for i in 0..e.len().max(a.len()) {
        let (x, y) = (e.get(i), a.get(i));
        if x == y {
            continue;
        }
        if shown == max {
            out.push_str("  ...\n");
            break;
        }
        if let Some(x) = x {
            let _ = writeln!(out, "-{}: {x}", i + 1);
        }
        if let Some(y) = y {
            let _ = writeln!(out, "+{}: {y}", i + 1);
        }
        shown += 1;
    }
    if e.len() != a.len() {
        let _ = writeln!(out, "  ({} lines in the snapshot, {} now)", e.len(), a.len());
    }
    if shown == 0 && e.len() == a.len() {
        out.push_str("  (the lines are equal; the line endings or the final newline differ)\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("seg-snapshot-{}-{name}", std::process::id())).join("s.md")
    }

    #[test]
    fn equal_text_passes_and_a_change_fails_naming_file_and_line() {
        let p = tmp("change");
        check(&p, "| a | 1 |\n| b | 2 |\n", true).unwrap();
        check(&p, "| a | 1 |\n| b | 2 |\n", false).unwrap();
        let e = check(&p, "| a | 1 |\n| b | 3 |\n", false).unwrap_err();
        assert!(e.contains(&p.display().to_string()), "{e}");
        assert!(e.contains("-2: | b | 2 |\n+2: | b | 3 |"), "{e}");
        assert!(!e.contains("-1:"), "{e}");
        // A line more, and only the final newline.
        let e = check(&p, "| a | 1 |\n| b | 2 |\n| c |\n", false).unwrap_err();
        assert!(e.contains("+3: | c |") && e.contains("2 lines in the snapshot, 3 now"), "{e}");
        let e = check(&p, "| a | 1 |\n| b | 2 |", false).unwrap_err();
        assert!(e.contains("final newline"), "{e}");
        std::fs::remove_dir_all(p.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_missing_snapshot_fails_and_says_how_to_write_it() {
        let p = tmp("missing");
        let e = check(&p, "x\n", false).unwrap_err();
        assert!(e.contains("does not exist") && e.contains(UPDATE_VAR), "{e}");
        assert!(!p.exists());
    }

    #[test]
    fn long_diffs_are_cut() {
        let e: String = (0..30).map(|i| i.to_string() + "\n").collect();
        let a: String = (100..130).map(|i| i.to_string() + "\n").collect();
        let d = line_diff(&e, &a, 5);
        assert_eq!(d.lines().filter(|l| l.starts_with('-')).count(), 5);
        assert!(d.ends_with("  ...\n"), "{d}");
    }
}
