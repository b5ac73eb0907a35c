//! The policy driver, its checkpoint errors and the in-process evaluation, on randomly
//! initialised tiny policies (the node: `nodes/policy/tests/node.rs`).

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_lidar::{Lidar, LidarConfig};
use seg_nets::checkpoint::{self, CHECKPOINT_FORMAT, CheckpointMeta};
use seg_nets::{Actor, Encoder, NetConfig, Normaliser, Part, PolicyHead};
use seg_policy::eval::{EvalOptions, Split, compare_runs, evaluate, table};
use seg_policy::{PolicyDriver, resolve_checkpoint};
use seg_world::{Env, EnvConfig, Scenario, TaskType};
use std::path::{Path, PathBuf};
use tch::Device;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("seg-policy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_checkpoint(dir: &Path, name: &str, k: usize, l: usize, seed: i64) -> PathBuf {
    seg_policy::random::tiny_checkpoint(dir, name, k, l, seed).unwrap()
}

#[test]
fn checkpoint_errors_name_the_path_and_what_is_wrong() {
    let dir = temp_dir("errors");
    // Missing file, and a folder without a checkpoint.
    let missing = dir.join("nope.safetensors");
    let e = format!("{:#}", PolicyDriver::load(&missing).unwrap_err());
    assert!(e.contains("nope.safetensors") && e.contains("does not exist"), "{e}");
    let e = format!("{:#}", PolicyDriver::load(&dir).unwrap_err());
    assert!(e.contains(&dir.display().to_string()) && e.contains("checkpoint.safetensors"), "{e}");
    // Wrong L (the lidar's; the checkpoint's K is taken as it is: see
    // `the_driver_stacks_the_checkpoints_k`).
    let l90 = tiny_checkpoint(&dir, "l90", 4, 90, 1);
    let e = format!("{:#}", PolicyDriver::load(&l90).unwrap_err());
    assert!(e.contains("l90.safetensors") && e.contains('L') && e.contains("90") && e.contains("360"), "{e}");
    // Wrong architecture: the metadata says d_model 16, the tensors are of d_model 32.
    let stored = NetConfig { d_model: 32, ..NetConfig::tiny(4, 360) };
    let claimed = NetConfig::tiny(4, 360);
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &stored)).unwrap();
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &stored, PolicyHead::Deterministic))).unwrap();
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        algorithm: "test".into(),
        policy: PolicyHead::Deterministic,
        net: claimed,
        critics: 0,
        normaliser: Normaliser::fixed(360, 80.0),
        parts: vec!["encoder".into(), "actor".into()],
        steps: 0,
        dataset: None,
        git_revision: "unknown".into(),
        config: serde_json::json!({}),
        executor: seg_world::Executor::Nearest,
        combine: seg_nets::EnsembleCombine::Mean,
    };
    let arch = dir.join("arch.safetensors");
    checkpoint::save(&arch, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs)]).unwrap();
    let e = format!("{:#}", PolicyDriver::load(&arch).unwrap_err());
    assert!(e.contains("arch.safetensors") && e.contains("shape"), "{e}");
    // Not a checkpoint at all.
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not a safetensors file").unwrap();
    let e = format!("{:#}", PolicyDriver::load(&junk).unwrap_err());
    assert!(e.contains("junk.safetensors"), "{e}");
    // A run folder resolves to its checkpoint.safetensors.
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let ck = tiny_checkpoint(&run, "checkpoint", 4, 360, 1);
    assert_eq!(resolve_checkpoint(&run).unwrap(), ck);
    assert!(PolicyDriver::load(&run).is_ok());
}

/// The driver stacks as many scans as the checkpoint was trained on: a K = 3 and a
/// K = 8 checkpoint both load, and their observations hold K scans, the first tick's
/// scan repeated (padding), then the newest last.
#[test]
fn the_driver_stacks_the_checkpoints_k() {
    let dir = temp_dir("k");
    let cfg = EnvConfig::default();
    let scenario = Scenario::generate(&cfg, 3, TaskType::I, 15).unwrap();
    let env = Env::with_scenario(cfg, &scenario).unwrap();
    let lidar = Lidar::new(LidarConfig::default()).unwrap();
    let scan0 = seg_eval::scene::scan_env(&lidar, &env);
    let ego = *env.ev();
    let mut scan1 = scan0.clone();
    for r in &mut scan1.ranges_m {
        *r = (*r * 0.5).max(scan1.range_min_m);
    }
    for k in [3usize, 8] {
        let ck = tiny_checkpoint(&dir, &format!("k{k}"), k, 360, 1);
        let mut d = PolicyDriver::load(&ck).unwrap();
        assert_eq!(d.policy().k(), k);
        d.start_episode(env.ev_target());
        d.act(&scan0, &ego).unwrap();
        let o = d.observation();
        assert_eq!((o.k, o.beams, o.scans.len()), (k, 360, k * 360), "K = {k}");
        assert!(o.scans.chunks(360).all(|c| c == &scan0.ranges_m[..]), "K = {k}: the first tick pads");
        d.act(&scan1, &ego).unwrap();
        let o = d.observation();
        assert_eq!(&o.scans[(k - 1) * 360..], &scan1.ranges_m[..], "K = {k}: the newest scan is last");
        assert!(o.scans[..(k - 1) * 360].chunks(360).all(|c| c == &scan0.ranges_m[..]), "K = {k}: older ones");
    }
}

#[test]
fn evaluation_is_deterministic_whatever_the_thread_count() {
    let dir = temp_dir("eval");
    let ck = tiny_checkpoint(&dir, "ck", 4, 360, 7);
    let opts = EvalOptions {
        types: vec![TaskType::I, TaskType::Iii],
        split: Split::All,
        episodes_per_cell: 1,
        jobs: 1,
        ..EvalOptions::default()
    };
    let a = evaluate(&ck, &opts, &|_, _| {}).unwrap();
    let b = evaluate(&ck, &EvalOptions { jobs: 2, ..opts.clone() }, &|_, _| {}).unwrap();
    compare_runs(&a.episodes, &b.episodes).unwrap();
    assert_eq!(a.episodes.len(), 2 * 4);
    assert_eq!(a.method, "random");
    // Every tick was timed, and every episode ran its ticks with one action each.
    let ticks: u32 = a.episodes.iter().map(|e| e.ticks).sum();
    assert_eq!(a.times.count(), ticks as usize);
    for e in &a.episodes {
        assert_eq!(e.ev_actions.len(), e.ticks as usize);
        assert!(e.ticks > 0);
    }
    // The episodes are the spec list's, and the tables count them by split and type.
    let specs = opts.specs();
    for (e, s) in a.episodes.iter().zip(&specs) {
        assert_eq!((e.task_type, e.slot, e.index, e.seed), (s.task_type, s.slot, s.index, s.seed));
    }
    let tables = a.tables(&opts.types, opts.split);
    assert_eq!(tables.len(), 2);
    assert_eq!((tables[0].split.as_str(), tables[1].split.as_str()), ("15,16", "11,12"));
    for t in &tables {
        assert_eq!(t.rows.len(), 2);
        for r in &t.rows {
            let m = &r.metrics;
            assert_eq!(m.episodes, 2);
            assert!((m.tsr + m.tfr + m.cr + m.tr - 1.0).abs() < 1e-12, "{m:?}");
        }
    }
    // A different policy drives differently.
    let other = tiny_checkpoint(&dir, "other", 4, 360, 8);
    let c = evaluate(&other, &opts, &|_, _| {}).unwrap();
    assert!(compare_runs(&a.episodes, &c.episodes).is_err(), "two random policies gave the same episodes");
    let t = table("x", &[TaskType::I], &[15], &a.episodes);
    assert_eq!(t.rows[0].metrics.episodes, 1);
}

/// `select` on three random policies: the chosen one is `best_of` over figures computed
/// independently with `evaluate`, its file is copied byte for byte, the run-folder form
/// finds the snapshots, and the certification's seed is refused.
#[test]
fn select_chooses_by_validation_figures_and_copies_the_choice() {
    use seg_policy::select::{VALIDATION_SEED, best_of, select, validation_options, write_selection};
    let dir = temp_dir("select");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let cands: Vec<PathBuf> =
        (1..=3).map(|i| tiny_checkpoint(&run, &format!("pretrain-epoch-{i:03}"), 4, 360, 10 + i)).collect();
    let opts = validation_options(&[TaskType::I, TaskType::Ii], &[16, 15], 2, 2).unwrap();
    assert_eq!((opts.seed, opts.split, opts.target_slots()), (VALIDATION_SEED, Split::Id, vec![15, 16]));
    // The held-out slots never choose a checkpoint; other slots of the lot may.
    let e = validation_options(&[TaskType::I], &[15, 11], 2, 2).unwrap_err();
    assert!(e.to_string().contains("validation slot 11 is held out"), "{e}");
    assert!(validation_options(&[TaskType::I], &[33], 2, 2).unwrap_err().to_string().contains("slot 33"));
    let wide = validation_options(&[TaskType::I], &[13, 14, 15, 16], 1, 1).unwrap();
    let slots: Vec<u8> = wide.specs().iter().map(|s| s.slot).collect();
    assert_eq!(slots, [13, 14, 15, 16]);
    let sel = select(&cands, &opts, &|_| {}).unwrap();
    assert_eq!(sel.candidates.len(), 3);
    // Independent figures, candidate by candidate.
    let mut scored = Vec::new();
    for (c, s) in cands.iter().zip(&sel.candidates) {
        let r = evaluate(c, &opts, &|_, _| {}).unwrap();
        let t = table(&r.method, &opts.types, &[15, 16], &r.episodes);
        let tsr: Vec<f64> = t.rows.iter().map(|r| r.metrics.tsr).collect();
        let cr: Vec<f64> = t.rows.iter().map(|r| r.metrics.cr).collect();
        assert_eq!((&s.tsr, &s.cr), (&tsr, &cr), "{}", c.display());
        assert_eq!(r.episodes.len(), 2 * 2 * 2);
        scored.push(s.clone());
    }
    assert_eq!(Some(sel.best), best_of(&scored));
    let out = dir.join("chosen");
    let dst = write_selection(&out, &sel).unwrap();
    assert_eq!(std::fs::read(&dst).unwrap(), std::fs::read(&cands[sel.best]).unwrap());
    assert!(PolicyDriver::load(&out).is_ok(), "the selection folder is a checkpoint folder");
    let back: seg_policy::select::Selection =
        serde_json::from_str(&std::fs::read_to_string(out.join("selection.json")).unwrap()).unwrap();
    assert_eq!(back, sel);
    assert!(std::fs::read_to_string(out.join("selection.md")).unwrap().contains("**pretrain-epoch-"));
    // The run-folder form: every snapshot from --from-epoch, in epoch order.
    let args = |ckpts: Vec<PathBuf>, from_epoch: usize| seg_policy::cli::SelectArgs {
        ckpts,
        out: out.clone(),
        episodes_per_cell: 1,
        types: vec![TaskType::I],
        slots: vec![15, 16],
        seed: VALIDATION_SEED,
        from_epoch,
        jobs: 1,
    };
    assert_eq!(seg_policy::cli::select_candidates(&args(vec![run.clone()], 2)).unwrap(), cands[1..].to_vec());
    let e = seg_policy::cli::select_candidates(&args(vec![dir.join("chosen")], 1)).unwrap_err().to_string();
    assert!(e.contains("no per-epoch snapshot") && e.contains("checkpoint_every_epoch"), "{e}");
    // Never the certification's episodes.
    let mut cert = opts.clone();
    cert.seed = seg_policy::eval::EVAL_SEED;
    let e = select(&cands, &cert, &|_| {}).unwrap_err().to_string();
    assert!(e.contains("certification"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A checkpoint trained on motion-compensated states (`net.motion_compensate`) is
/// driven with them: the older scans of the driver's stack are redrawn from the
/// current lidar pose (`seg_lidar::warp`), exactly as the data set builder stores them;
/// a raw checkpoint keeps the raw scans.
#[test]
fn the_driver_compensates_when_the_checkpoint_does() {
    let dir = temp_dir("compensate");
    let cfg = EnvConfig::default();
    let scenario = Scenario::generate(&cfg, 3, TaskType::Ii, 15).unwrap();
    let mut env = Env::with_scenario(cfg, &scenario).unwrap();
    let lidar = Lidar::new(LidarConfig::default()).unwrap();
    let params = seg_world::VehicleParams::default();
    let ego0 = *env.ev();
    let scan0 = seg_eval::scene::scan_env(&lidar, &env);
    // Drive forward a few ticks so that the second scan is taken elsewhere.
    for _ in 0..15 {
        env.step(seg_world::Action::new(1.0, 0.0, 1.0), None);
    }
    let ego1 = *env.ev();
    let scan1 = seg_eval::scene::scan_env(&lidar, &env);
    assert!(ego1.pose.distance(&ego0.pose) > 0.3, "the EV moved");
    let comp = dir.join("comp.safetensors");
    let net = NetConfig { motion_compensate: true, ..NetConfig::tiny(4, 360) };
    seg_policy::random::write_random_checkpoint(&comp, &net, 1, "random", 80.0).unwrap();
    let raw = tiny_checkpoint(&dir, "raw", 4, 360, 1);
    let stack = |ck: &Path| {
        let mut d = PolicyDriver::load(ck).unwrap();
        d.start_episode(env.ev_target());
        d.act(&scan0, &ego0).unwrap();
        d.act(&scan1, &ego1).unwrap();
        d.observation().scans.clone()
    };
    let (c, r) = (stack(&comp), stack(&raw));
    assert_eq!(&c[3 * 360..], &scan1.ranges_m[..], "the newest scan is the raw one");
    assert_eq!(&r[..360], &scan0.ranges_m[..], "raw: the older scans as taken");
    let mut want = vec![0.0f32; 360];
    let at = |e: &seg_world::VehicleState| seg_lidar::box_center(e, &params);
    seg_lidar::warp::Warp::new(360).warp_into(
        &scan0.ranges_m,
        &at(&ego0),
        &at(&ego1),
        &scan1.ranges_m,
        0.0,
        80.0,
        &mut want,
    );
    assert!(c[..3 * 360].chunks(360).all(|s| s == &want[..]), "compensated: scan 0 redrawn from tick 1's pose");
    assert_ne!(&c[..360], &r[..360]);
}
