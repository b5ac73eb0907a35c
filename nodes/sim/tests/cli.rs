//! The `seg-sim` command line as a user runs it.
#![allow(clippy::unwrap_used)] // test helpers: a panic with the error is the failure report

use std::process::Command;

fn seg_sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_seg-sim"))
}

#[test]
fn render_writes_a_png_of_the_requested_size() {
    let dir = std::env::temp_dir().join(format!("seg-sim-render-{}", std::process::id()));
    let out = dir.join("s15.png");
    let st = seg_sim()
        .args(["render", "--type", "iii", "--slot", "15", "--seed", "3", "--px-per-m", "10", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // IHDR width/height, big-endian at offsets 16 and 20: the lot is ~80 m x ~21 m.
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert!((780..=900).contains(&w) && (200..=300).contains(&h), "{w}x{h}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn render_rejects_a_bad_slot_with_a_clear_error() {
    let o = seg_sim().args(["render", "--type", "i", "--slot", "33", "--out", "/tmp/never.png"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("33 is not in 1..=32"), "{err}");
}

fn rollout_json(extra: &[&str]) -> serde_json::Value {
    let o = seg_sim()
        .args(["rollout", "--types", "i,iii", "--slots", "15,16", "--episodes-per-cell", "1", "--json"])
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert_eq!(stdout.trim().lines().count(), 1, "exactly one JSON object: {stdout}");
    serde_json::from_str(stdout.trim()).unwrap()
}

#[test]
fn rollout_json_has_the_shared_shape_and_is_deterministic() {
    let a = rollout_json(&["--seed", "5", "--jobs", "1"]);
    assert_eq!(a["split"], "15,16");
    let rows = a["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (r, t) in rows.iter().zip(["i", "iii"]) {
        assert_eq!(r["method"], "expert");
        assert_eq!(r["task_type"], t);
        assert_eq!(r["episodes"], 2);
        for k in ["tsr", "tfr", "cr", "tr", "strict_tsr"] {
            let v = r[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&v), "{k} = {v}");
        }
        let total: f64 = ["tsr", "tfr", "cr", "tr"].iter().map(|k| r[*k].as_f64().unwrap()).sum();
        assert!((total - 1.0).abs() < 1e-12, "outcome rates sum to 1");
        for k in ["ape_m", "aoe_deg", "apt_s"] {
            assert!(r.get(k).is_some(), "missing {k}");
        }
    }
    // Same seed, any thread count: identical numbers.
    assert_eq!(a, rollout_json(&["--seed", "5", "--jobs", "2"]));
    assert_ne!(a, rollout_json(&["--seed", "6", "--jobs", "2"]));
}
