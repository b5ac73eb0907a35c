//! `seg-train` end to end: `synth`, then `fit --algo cql --steps 300` on it (a smoke
//! run with the default networks, small batches), outputs checked and the checkpoint
//! loaded by the policy side; and clear errors for bad arguments.

// Test helpers outside #[test] fns panic on failure too (clippy.toml allows unwrap in tests only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::temp_dir;
use std::process::Command;

fn seg_train() -> Command {
    Command::new(env!("CARGO_BIN_EXE_seg-train"))
}

#[test]
fn fit_cql_300_steps_on_a_synthetic_data_set() {
    let dir = temp_dir("cli-fit");
    let data = dir.join("synth.safetensors");
    let st = seg_train()
        .args(["synth", "--out", data.to_str().unwrap(), "--episodes", "6", "--steps-per-episode", "30"])
        .status()
        .unwrap();
    assert!(st.success());
    let out = dir.join("run");
    let o = seg_train()
        .args(["fit", "--algo", "cql", "--data", data.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--steps", "300", "--seed", "3", "--threads", "1", "--set", "batch_size=16", "--no-progress"])
        .args(["--set", "checkpoint_every_epoch=true", "--set", "bc.ema=0.9"])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "seg-train fit failed:\n{log}");
    for f in [
        "config.toml",
        "metrics.csv",
        "curves.png",
        "pretrain.safetensors",
        "checkpoint.safetensors",
        "checkpoint.json",
        "summary.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing; log:\n{log}");
    }
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert!(rows[0].starts_with("stage,epoch,steps,wall_s,steps_per_s,bc_loss,critic_loss"));
    assert!(rows.iter().any(|r| r.starts_with("bc,")) && rows.iter().any(|r| r.starts_with("cql,")));
    assert!(rows.last().unwrap().split(',').nth(2) == Some("300"), "last row {:?}", rows.last());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps_bc"].as_u64().unwrap() + summary["steps_rl"].as_u64().unwrap(), 300);
    let p = seg_nets::Policy::load(&out.join("checkpoint.safetensors"), tch::Device::Cpu).unwrap();
    assert_eq!((p.k(), p.l(), p.meta.algorithm.as_str(), p.meta.steps), (4, 360, "cql", 300));
    assert!(p.meta.dataset.as_ref().unwrap().hash.starts_with("sha256:"));
    // Snapshots: 180 transitions / 16 = 12 steps per epoch; 60 stage 1 steps (5 epochs),
    // 240 stage 2 steps (20 epochs). The last stage 1 snapshot holds stage 1's result
    // (the moving average, `bc.ema`), tensor for tensor.
    for e in 1..=5 {
        assert!(out.join(format!("pretrain-epoch-{e:03}.safetensors")).exists(), "stage 1 snapshot {e} missing");
    }
    assert!(!out.join("pretrain-epoch-006.safetensors").exists());
    for e in 1..=20 {
        assert!(out.join(format!("epoch-{e:03}.safetensors")).exists(), "stage 2 snapshot {e} missing");
    }
    let tensors = |f: &str| {
        let mut v = tch::Tensor::read_safetensors(out.join(f)).unwrap();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let (last, pre, first) = (
        tensors("pretrain-epoch-005.safetensors"),
        tensors("pretrain.safetensors"),
        tensors("pretrain-epoch-001.safetensors"),
    );
    assert_eq!(last.len(), pre.len());
    assert!(last.iter().zip(&pre).all(|(a, b)| a.0 == b.0 && a.1.equal(&b.1)), "last snapshot differs from pretrain");
    assert!(!first.iter().zip(&pre).all(|(a, b)| a.1.equal(&b.1)), "stage 1 snapshots do not move");
    // Stage 2 of another algorithm from this run's pretraining.
    let o = seg_train()
        .args(["fit", "--algo", "td3-bc", "--data", data.to_str().unwrap(), "--out", dir.join("td3").to_str().unwrap()])
        .args(["--pretrained", out.join("pretrain.safetensors").to_str().unwrap()])
        .args(["--steps", "20", "--threads", "1", "--set", "batch_size=16", "--no-progress"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The two policies (one data set, one normaliser) as an ensemble.
    let ens = dir.join("ensemble");
    let o = seg_train()
        .args(["ensemble", "--out", ens.to_str().unwrap(), out.to_str().unwrap(), dir.join("td3").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = seg_nets::Policy::load(&ens.join("checkpoint.safetensors"), tch::Device::Cpu).unwrap();
    assert_eq!((p.members(), p.meta.algorithm.as_str(), p.meta.steps), (2, "cql", 320));
    assert_eq!(p.meta.combine, seg_nets::EnsembleCombine::Mean);
    // The ensemble alone, re-combined: the same two members, another combination.
    let vote = dir.join("ensemble-vote");
    let o = seg_train()
        .args(["ensemble", "--combine", "gear-vote", "--out", vote.to_str().unwrap(), ens.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = seg_nets::Policy::load(&vote.join("checkpoint.safetensors"), tch::Device::Cpu).unwrap();
    assert_eq!((v.members(), v.meta.combine), (2, seg_nets::EnsembleCombine::GearVote));
    // One policy alone is no ensemble; an unknown combination is named.
    for (args, needle) in [
        (vec!["ensemble", "--out", vote.to_str().unwrap(), out.to_str().unwrap()], "at least two"),
        (vec!["ensemble", "--combine", "vote", "--out", vote.to_str().unwrap(), ens.to_str().unwrap()], "gear-vote"),
    ] {
        let o = seg_train().args(&args).output().unwrap();
        assert!(!o.status.success());
        assert!(String::from_utf8_lossy(&o.stderr).contains(needle), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = seg_train()
        .args(["ensemble", "--out", ens.to_str().unwrap(), out.to_str().unwrap(), dir.join("nope").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_fail_with_clear_errors() {
    let dir = temp_dir("cli-bad");
    let missing = dir.join("nope.safetensors");
    let o = seg_train()
        .args(["fit", "--algo", "cql", "--data", missing.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.safetensors"));
    let o = seg_train()
        .args(["fit", "--algo", "cql", "--data", "x", "--out", "y", "--set", "cql.alhpa=2"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("alhpa"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn typed_errors_name_the_file_and_the_device() {
    let dir = temp_dir("cli-typed");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("summary.json"), "{\"steps_bc\": 3,").unwrap();
    let e = seg_train::fit::FitSummary::read(&run).unwrap_err();
    assert!(matches!(e, seg_train::TrainError::Json { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("summary.json") && msg.contains("JSON") && msg.contains("line 1"), "{msg}");
    let cfg = seg_train::config::TrainConfig { device: "gpu0".into(), ..Default::default() };
    let e = seg_train::algo::device_of(&cfg).unwrap_err();
    assert!(matches!(&e, seg_train::TrainError::Device(d) if d == "gpu0"), "{e:?}");
    assert!(e.to_string().contains("expected cpu, cuda or cuda:N"));
    std::fs::remove_dir_all(&dir).ok();
}
