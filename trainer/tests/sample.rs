//! The committed sample recording (`recordings/sample.mcap`, made by the node graph, see
//! recordings/README.md) through the whole learning pipeline, as a user runs it:
//! `seg-train dataset` -> `seg-train dataset --info` -> `seg-train fit --algo cql
//! --steps 300` (a smoke run: CPU, one thread, small networks and batches), with the
//! outputs checked and the checkpoint loaded back by the policy side.

// Test helpers outside #[test] fns panic on failure too (clippy.toml allows unwrap in tests only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::temp_dir;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn seg_train(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_seg-train")).args(args).output().unwrap()
}

fn ok(what: &str, o: &Output) -> String {
    assert!(o.status.success(), "{what} failed ({}):\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn sample() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/sample.mcap");
    assert!(p.exists(), "{} is missing (see recordings/README.md)", p.display());
    p
}

#[test]
fn sample_recording_to_data_set_to_cql_smoke_run() {
    let dir = temp_dir("sample");
    let data = dir.join("sample.safetensors");
    let (s, d) = (sample().display().to_string(), data.display().to_string());

    // Build: every episode of the graph's recording is used (--strict: none dropped).
    let text = ok("seg-train dataset", &seg_train(&["dataset", &s, "--out", &d, "--strict", "--no-progress"]));
    assert!(text.contains("transitions"), "build summary:\n{text}");

    // --info prints the stored summary; its JSON form is checked field by field.
    let text = ok("seg-train dataset --info", &seg_train(&["dataset", "--info", &d]));
    assert!(text.contains("sample.safetensors"), "{text}");
    let info: serde_json::Value =
        serde_json::from_str(&ok("seg-train dataset --info --json", &seg_train(&["dataset", "--info", &d, "--json"])))
            .unwrap();
    let meta = &info["seg_dataset"];
    let transitions = meta["transitions"].as_u64().unwrap();
    let episodes = meta["episodes"].as_u64().unwrap();
    assert!(transitions > 0 && episodes == 6, "the sample holds 2 episodes per task type: {meta}");
    for t in ["i", "ii", "iii"] {
        assert_eq!(meta["episodes_per_task_type"][t].as_u64(), Some(2), "episodes of type {t}: {meta}");
        assert!(meta["transitions_per_task_type"][t].as_u64().unwrap() >= 1, "no transition of type {t}: {meta}");
    }
    // K steps give K transitions and K + 1 frames per episode.
    assert_eq!(meta["frames"].as_u64().unwrap(), transitions + episodes, "{meta}");
    let build = &info["seg_dataset_build"];
    assert_eq!(build["checks"]["replay_max_state_error"].as_f64(), Some(0.0), "{build}");
    assert!(meta["reward_stats"]["mean"].as_f64().unwrap().is_finite(), "{meta}");
    let ds = seg_train::Dataset::load(&data).unwrap();
    assert_eq!(ds.len() as u64, transitions);

    // Fit: 300 gradient steps of stage 1 + CQL.
    let out = dir.join("cql");
    let o = out.display().to_string();
    let args = [
        "fit",
        "--algo",
        "cql",
        "--data",
        &d,
        "--out",
        &o,
        "--steps",
        "300",
        "--seed",
        "5",
        "--threads",
        "1",
        "--no-progress",
        "--set",
        "batch_size=32",
        "--set",
        "net.d_model=32",
        "--set",
        "net.scan_hidden=64",
        "--set",
        "net.actor_hidden=[64, 64]",
        "--set",
        "net.critic_hidden=[64, 64]",
    ];
    ok("seg-train fit", &seg_train(&args));
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().any(|r| r[0] == "bc") && rows.iter().any(|r| r[0] == "cql"), "{csv}");
    assert_eq!(rows.last().unwrap()[2], "300", "{csv}");
    let col =
        |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}: {header:?}"));
    for r in &rows {
        assert_eq!(r.len(), header.len(), "{csv}");
        for (h, v) in header.iter().zip(r).skip(2).filter(|(_, v)| !v.is_empty()) {
            assert!(v.parse::<f64>().unwrap().is_finite(), "{h} = {v} in {csv}");
        }
    }
    let cql_rows: Vec<&Vec<&str>> = rows.iter().filter(|r| r[0] == "cql").collect();
    for c in ["critic_loss", "actor_loss", "td_loss", "cql_gap", "q_data"] {
        assert!(cql_rows.iter().all(|r| !r[col(c)].is_empty()), "cql rows lack {c}: {csv}");
    }
    assert!(rows.iter().filter(|r| r[0] == "bc").all(|r| !r[col("bc_loss")].is_empty()), "{csv}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps_bc"].as_u64().unwrap() + summary["steps_rl"].as_u64().unwrap(), 300);
    for (name, v) in summary["final_metrics"].as_object().unwrap() {
        assert!(v.as_f64().unwrap().is_finite(), "final {name} = {v}");
    }

    // The checkpoint loads on the policy side and acts on the data set's states.
    let (k, l) = (ds.meta.k, ds.meta.l);
    let p = seg_nets::Policy::load_expecting(&out.join("checkpoint.safetensors"), tch::Device::Cpu, k, l).unwrap();
    assert_eq!((p.meta.algorithm.as_str(), p.meta.steps), ("cql", 300));
    assert_eq!(p.meta.dataset.as_ref().unwrap().hash, ds.file_hash);
    let idx = tch::Tensor::arange(ds.len().min(64) as i64, (tch::Kind::Int64, tch::Device::Cpu));
    let b = ds.batch(&idx);
    let a = p.act(b.obs().unwrap()).unwrap();
    assert_eq!(a.size(), [idx.size()[0], 3]);
    let (amin, amax) = (a.min().double_value(&[]), a.max().double_value(&[]));
    assert!(amin >= -1.0 && amax <= 1.0, "actions in [{amin}, {amax}]");
    let (index, grid_action) = p.act_grid(b.obs().unwrap()).unwrap();
    assert_eq!(grid_action.size(), [idx.size()[0], 3]);
    assert!(index.min().int64_value(&[]) >= 0 && index.max().int64_value(&[]) < 242);
    std::fs::remove_dir_all(&dir).ok();
}
