//! Tests of the networks: grid projection, the vectorised ensemble, the encoder's
//! wiring, the Gaussian head's density, the categorical head, checkpoints.

// Test helpers outside #[test] fns panic on failure too (clippy.toml allows unwrap in tests only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use seg_nets::checkpoint::{self, CHECKPOINT_FORMAT, CheckpointMeta, EnsembleCombine};
use seg_nets::{
    Actor, Checkpoint, CriticEnsemble, Encoder, GridProjector, NetConfig, NetError, Normaliser, Obs, Part, Policy,
    PolicyHead,
};
use seg_world::{Action, ActionGrid};
use tch::{Device, Kind, Tensor};

fn obs(b: i64, k: usize, l: usize) -> Obs {
    Obs {
        scans_m: Tensor::rand([b, k as i64, l as i64], (Kind::Float, Device::Cpu)) * 20.0,
        pose: Tensor::randn([b, 3], (Kind::Float, Device::Cpu)) * 5.0,
        motion: Tensor::randn([b, seg_nets::MOTION_DIM as i64], (Kind::Float, Device::Cpu)),
    }
}

#[test]
fn grid_projection_is_the_exact_nearest_neighbour_of_all_242_actions() {
    let g = GridProjector::new(ActionGrid::default(), Device::Cpu);
    assert_eq!(g.len(), 242);
    // Random actions, some outside [-1, 1], plus the exact atoms and the midpoints between them.
    let mut a = Tensor::rand([4000, 3], (Kind::Float, Device::Cpu)) * 3.0 - 1.5;
    let atoms = g.table().shallow_clone();
    let mids = (&atoms + 0.1).clamp(-1.0, 1.0);
    a = Tensor::cat(&[a, atoms, mids], 0);
    let (idx, proj) = g.project(&a);
    // Brute force over the whole table: squared distance of the projection == the minimum.
    let d_all =
        (a.clamp(-1.0, 1.0).unsqueeze(1) - g.table().unsqueeze(0)).square().sum_dim_intlist(-1, false, Kind::Float);
    let d_min = d_all.amin(1, false);
    let d_proj = (a.clamp(-1.0, 1.0) - &proj).square().sum_dim_intlist(-1, false, Kind::Float);
    let worst = f64::try_from((d_proj - d_min).max()).unwrap();
    assert!(worst <= 1e-6, "projection is {worst} farther than the nearest grid action");
    // The grid action of the index is the projection, and indices are in range.
    assert!(g.action(&idx).equal(&proj));
    assert!(i64::try_from(idx.min()).unwrap() >= 0 && i64::try_from(idx.max()).unwrap() < 242);
    // Same index as seg-world's ActionGrid away from ties (ties: both neighbours are nearest).
    let world = ActionGrid::default();
    let rows = Vec::<f32>::try_from(a.reshape([-1])).unwrap();
    let ours = Vec::<i64>::try_from(&idx).unwrap();
    let mut ties = 0;
    for (r, &i) in rows.chunks_exact(3).zip(&ours) {
        let (wi, _) = world.project(Action::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2])));
        if i64::from(wi) != i {
            ties += 1;
            let wa = world.action(wi).unwrap().to_array();
            let oa = world.action(i as u16).unwrap().to_array();
            let c: Vec<f64> = r.iter().map(|&v| f64::from(v).clamp(-1.0, 1.0)).collect();
            let d = |x: [f64; 3]| (0..3).map(|k| (x[k] - c[k]).powi(2)).sum::<f64>();
            assert!((d(wa) - d(oa)).abs() < 1e-6, "row {r:?}: ours {i}, seg-world {wi}");
        }
    }
    // Only ties may differ: the 242 midpoint rows are ties by construction.
    assert!(ties <= 242 + 10, "{ties} disagreements with seg-world");
    // Gear atoms are {-1, +1}; 0 goes forward (a3 >= 0), as in the simulator.
    let (_, p) = g.project(&Tensor::from_slice(&[0.0f32, 0.0, 0.0, 0.0, 0.0, -1e-3]).view([2, 3]));
    assert_eq!(Vec::<f32>::try_from(p.select(1, 2)).unwrap(), vec![1.0, -1.0]);
    // NaN projects like 0.
    let (_, p) = g.project(&Tensor::from_slice(&[f32::NAN, 0.55, -2.0]).view([1, 3]));
    assert_eq!(Vec::<f32>::try_from(p.reshape([-1])).unwrap(), vec![0.0, 0.6, -1.0]);
}

#[test]
fn vectorised_ensemble_equals_its_members_one_by_one() {
    tch::manual_seed(1);
    let cfg = NetConfig { critic_hidden: vec![24, 16], ..NetConfig::tiny(3, 10) };
    let part = Part::build(Device::Cpu, |p| Ok(CriticEnsemble::new(p, &cfg, 20))).unwrap();
    let q = &part.net;
    assert_eq!(q.len(), 20);
    let (b, c) = (7, 5);
    let state = Tensor::randn([b, cfg.state_dim() as i64], (Kind::Float, Device::Cpu));
    let actions = Tensor::rand([b, c, 3], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
    let all = q.forward(&state, &actions);
    assert_eq!(all.size(), vec![20, b, c]);
    let frozen = q.forward_frozen(&state, &actions);
    assert!(frozen.allclose(&all, 0.0, 0.0, false));
    let input =
        Tensor::cat(&[state.unsqueeze(1).expand([b, c, -1], false), actions.shallow_clone()], 2).reshape([b * c, -1]);
    for j in 0..20 {
        let one = CriticEnsemble::member_forward(&q.member(j), &input).view([b, c]);
        let diff = f64::try_from((one - all.get(j as i64)).abs().max()).unwrap();
        assert!(diff < 1e-5, "member {j} differs by {diff}");
    }
    // Members differ from each other (independent initialisation).
    assert!(!all.get(0).allclose(&all.get(1), 1e-3, 1e-3, false));
}

#[test]
fn frozen_forward_sends_no_gradient_to_the_critic() {
    let cfg = NetConfig::tiny(2, 6);
    let part = Part::build(Device::Cpu, |p| Ok(CriticEnsemble::new(p, &cfg, 2))).unwrap();
    let state = Tensor::randn([4, cfg.state_dim() as i64], (Kind::Float, Device::Cpu)).set_requires_grad(true);
    let actions = Tensor::zeros([4, 1, 3], (Kind::Float, Device::Cpu)).set_requires_grad(true);
    part.net.forward_frozen(&state, &actions).sum(Kind::Float).backward();
    for (name, v) in part.vs.variables() {
        assert!(!v.grad().defined(), "{name} got a gradient");
    }
    assert!(f64::try_from(actions.grad().abs().sum(Kind::Float)).unwrap() > 0.0);
}

/// The heads' state `z ++ m ++ q`: without scales it is `z ++ m`; with scales (1 m,
/// 4 m) it appends `tanh` of the raw pose (heading times the lever) per scale, whatever
/// the normaliser, and an actor built for that config takes it.
#[test]
fn near_field_pose_features_extend_the_heads_state() {
    let cfg = NetConfig { pose_scales_m: vec![1.0, 4.0], ..NetConfig::tiny(3, 12) };
    assert_eq!(cfg.state_dim(), NetConfig::tiny(3, 12).state_dim() + 6);
    let norm = Normaliser::fixed(12, 50.0).tensors(Device::Cpu);
    let mut o = obs(2, 3, 12);
    o.pose = Tensor::from_slice(&[0.1f32, -0.2, 0.02, 30.0, 2.0, -1.0]).reshape([2, 3]);
    let f = norm.apply(&o);
    let z = Tensor::zeros([2, cfg.d_model as i64], (Kind::Float, Device::Cpu));
    assert!(f.state(&z, &[]).equal(&Tensor::cat(&[&z, &f.motion], 1)));
    let s = f.state(&z, &cfg.pose_scales_m);
    assert_eq!(s.size(), vec![2, cfg.state_dim() as i64]);
    let q = Vec::<f32>::try_from(s.narrow(1, (cfg.d_model + seg_nets::MOTION_DIM) as i64, 6).reshape([-1])).unwrap();
    let lever = seg_nets::config::POSE_YAW_LEVER_M as f32;
    let want = [
        0.1f32.tanh(),
        (-0.2f32).tanh(),
        (0.02 * lever).tanh(),
        (0.1f32 / 4.0).tanh(),
        (-0.2f32 / 4.0).tanh(),
        (0.02 * lever / 4.0).tanh(),
        30.0f32.tanh(),
        2.0f32.tanh(),
        (-lever).tanh(),
        (30.0f32 / 4.0).tanh(),
        (2.0f32 / 4.0).tanh(),
        (-lever / 4.0).tanh(),
    ];
    for (i, (g, w)) in q.iter().zip(want).enumerate() {
        assert!((g - w).abs() < 1e-6, "feature {i}: {g} != {w}");
    }
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &cfg, PolicyHead::Deterministic))).unwrap();
    assert_eq!(actor.net.act(&s).size(), vec![2, 3]);
    let bad = NetConfig { pose_scales_m: vec![0.0], ..NetConfig::tiny(3, 12) };
    assert!(bad.validate().unwrap_err().to_string().contains("pose_scales_m"));
}

#[test]
fn encoder_output_depends_on_every_input() {
    tch::manual_seed(2);
    let cfg = NetConfig::tiny(4, 12);
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &cfg)).unwrap();
    let norm = Normaliser::fixed(12, 50.0).tensors(Device::Cpu);
    let o = obs(5, 4, 12);
    let o = Obs { scans_m: o.scans_m.set_requires_grad(true), pose: o.pose.set_requires_grad(true), motion: o.motion };
    let f = norm.apply(&o);
    let z = enc.net.forward(&f);
    assert_eq!(z.size(), vec![5, cfg.d_model as i64]);
    z.square().sum(Kind::Float).backward();
    let g = o.scans_m.grad();
    // The oldest scan enters only through the first difference, the latest through the
    // last difference and the spatial branch: all must matter.
    for step in 0..4 {
        let s = f64::try_from(g.select(1, step).abs().sum(Kind::Float)).unwrap();
        assert!(s > 0.0, "scan {step} of the stack has no influence on z");
    }
    assert!(f64::try_from(o.pose.grad().abs().sum(Kind::Float)).unwrap() > 0.0, "pose has no influence on z");
    // Each sample's z depends only on its own inputs.
    let z0 = enc.net.forward(&norm.apply(&Obs {
        scans_m: o.scans_m.narrow(0, 0, 1).detach(),
        pose: o.pose.narrow(0, 0, 1).detach(),
        motion: o.motion.narrow(0, 0, 1),
    }));
    assert!(z0.allclose(&z.narrow(0, 0, 1).detach(), 1e-5, 1e-6, false));
}

#[test]
fn gaussian_head_log_density_matches_the_change_of_variables() {
    tch::manual_seed(3);
    let cfg = NetConfig::tiny(2, 4);
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &cfg, PolicyHead::Gaussian))).unwrap();
    let x = Tensor::randn([64, cfg.state_dim() as i64], (Kind::Float, Device::Cpu));
    let s = actor.net.sample(&x);
    let (mu, log_std) = actor.net.gaussian(&x);
    // Recover u = atanh(a), then log N(u; mu, sigma) - log(1 - a^2), in f64.
    let a = s.action.to_kind(Kind::Double);
    let u: Tensor = ((&a + 1.0) / (-&a + 1.0)).log() * 0.5;
    let sd = log_std.to_kind(Kind::Double).exp();
    let z = (&u - mu.to_kind(Kind::Double)) / &sd;
    let logn = z.square() * -0.5 - sd.log() - 0.5 * (2.0 * std::f64::consts::PI).ln();
    let want = (logn - (-a.square() + 1.0).log()).sum_dim_intlist(-1, false, Kind::Double);
    // Rows whose tanh saturates in f32 cannot be inverted; check the others.
    let ok = a.abs().amax(1, false).lt(0.99);
    assert!(i64::try_from(ok.sum(Kind::Int64)).unwrap() > 16);
    let err = (want - s.log_prob.to_kind(Kind::Double)).abs().masked_select(&ok);
    let diff = f64::try_from(err.max()).unwrap();
    assert!(diff < 1e-2, "log-density off by {diff}");
    assert!(f64::try_from(s.action.abs().max()).unwrap() <= 1.0);
    // Acting is deterministic: tanh(mu).
    assert!(actor.net.act(&x).allclose(&mu.tanh(), 1e-6, 1e-6, false));
}

#[test]
fn two_hot_labels_have_the_value_as_their_mean_and_sit_on_two_atoms() {
    let v = Tensor::from_slice(&[-1.0f32, -0.93, -0.1, 0.0, 0.05, 0.2, 0.61, 1.0, 1.7, -3.0]);
    for n in [2i64, 11] {
        let q = seg_nets::actor::two_hot(&v, n);
        assert_eq!(q.size(), vec![10, n]);
        let values = seg_nets::actor::atom_values(n, Device::Cpu);
        let mean = (&q * values.unsqueeze(0)).sum_dim_intlist(-1, false, Kind::Float);
        assert!(mean.allclose(&v.clamp(-1.0, 1.0), 1e-5, 1e-6, false), "n = {n}: {mean:?}");
        assert!(q.sum_dim_intlist(-1, false, Kind::Float).allclose(
            &Tensor::ones([10], (Kind::Float, Device::Cpu)),
            1e-6,
            1e-6,
            false
        ));
        let support = q.gt(0.0).sum_dim_intlist(-1, false, Kind::Int64);
        assert!(i64::try_from(support.max()).unwrap() <= 2, "n = {n}: more than two atoms");
    }
    // 0.05 on 11 atoms (spacing 0.2): a quarter on 0.2, three quarters on 0.
    let q = seg_nets::actor::two_hot(&Tensor::from_slice(&[0.05f32]), 11);
    assert!((f64::try_from(q.get(0).get(5)).unwrap() - 0.75).abs() < 1e-5);
    assert!((f64::try_from(q.get(0).get(6)).unwrap() - 0.25).abs() < 1e-5);
}

#[test]
fn the_mode_local_mean_keeps_sub_atom_values_and_takes_one_of_two_modes() {
    let n = 11;
    // Logits of two-hot distributions: the decoded value is the label, between atoms.
    let v = Tensor::from_slice(&[-0.87f32, -0.05, 0.0, 0.13, 0.5, 0.99]);
    let logits = (seg_nets::actor::two_hot(&v, n) + 1e-9).log();
    let got = seg_nets::actor::categorical_mean(&logits);
    assert!(got.allclose(&v, 1e-4, 1e-5, false), "{got:?}");
    // Two modes, 0.55 on +0.4 and 0.45 on -0.6: the regression's mean would be -0.05
    // (neither); the head takes +0.4.
    let mut p = vec![1e-6f32; n as usize];
    p[7] = 0.55; // +0.4
    p[2] = 0.45; // -0.6
    let logits = Tensor::from_slice(&p).log().unsqueeze(0);
    let got = f64::try_from(seg_nets::actor::categorical_mean(&logits).get(0)).unwrap();
    assert!((got - 0.4).abs() < 1e-3, "{got}");
    // The gradient reaches the logits.
    let l = Tensor::randn([4, n], (Kind::Float, Device::Cpu)).set_requires_grad(true);
    seg_nets::actor::categorical_mean(&l).sum(Kind::Float).backward();
    assert!(f64::try_from(l.grad().abs().sum(Kind::Float)).unwrap() > 0.0);
}

#[test]
fn the_categorical_head_acts_in_the_box_and_its_loss_falls_to_its_labels() {
    tch::manual_seed(6);
    let cfg = NetConfig::tiny(2, 4);
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &cfg, PolicyHead::Categorical))).unwrap();
    let x = Tensor::randn([32, cfg.state_dim() as i64], (Kind::Float, Device::Cpu));
    let a = actor.net.act(&x);
    assert_eq!(a.size(), vec![32, 3]);
    assert!(f64::try_from(a.abs().max()).unwrap() <= 1.0);
    let logits = actor.net.logits(&x).unwrap();
    assert_eq!(logits.iter().map(|l| l.size()[1]).collect::<Vec<_>>(), [11, 11, 2]);
    assert!(
        Part::build(Device::Cpu, |p| Ok(Actor::new(p, &cfg, PolicyHead::Deterministic)))
            .unwrap()
            .net
            .logits(&x)
            .is_none()
    );
    // Fit labels between atoms: the decoded actions come to the labels.
    let target = (Tensor::rand([32, 3], (Kind::Float, Device::Cpu)) * 1.8 - 0.9).detach();
    let mut opt = tch::nn::OptimizerConfig::build(tch::nn::Adam::default(), &actor.vs, 1e-2).unwrap();
    let before = f64::try_from((actor.net.act(&x) - &target).abs().mean(Kind::Float)).unwrap();
    for _ in 0..400 {
        let loss = actor.net.two_hot_loss(&x, &target).unwrap();
        opt.backward_step(&loss);
    }
    let after = f64::try_from((actor.net.act(&x) - &target).abs().mean(Kind::Float)).unwrap();
    assert!(after < 0.05 && after < before / 4.0, "mean error {before} -> {after}");
}

fn save_policy(dir: &std::path::Path, cfg: &NetConfig, head: PolicyHead) -> (std::path::PathBuf, Obs, Tensor) {
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, cfg)).unwrap();
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, cfg, head))).unwrap();
    let critic = Part::build(Device::Cpu, |p| Ok(CriticEnsemble::new(p, cfg, 2))).unwrap();
    let normaliser = Normaliser::fixed(cfg.l, 50.0);
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        algorithm: "test".into(),
        policy: head,
        net: cfg.clone(),
        critics: 2,
        normaliser: normaliser.clone(),
        parts: vec!["encoder".into(), "actor".into(), "critic".into()],
        steps: 0,
        dataset: None,
        git_revision: "unknown".into(),
        config: serde_json::json!({}),
        executor: seg_world::Executor::Nearest,
        combine: seg_nets::EnsembleCombine::Mean,
    };
    let path = dir.join("ck.safetensors");
    checkpoint::save(&path, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs), ("critic", &critic.vs)]).unwrap();
    let o = obs(9, cfg.k, cfg.l);
    let norm = normaliser.tensors(Device::Cpu);
    let a = tch::no_grad(|| {
        let f = norm.apply(&o);
        let z = enc.net.forward(&f);
        actor.net.act(&f.state(&z, &cfg.pose_scales_m))
    });
    (path, o, a)
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("seg-nets-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn save_then_load_gives_identical_actions() {
    tch::manual_seed(4);
    let dir = temp_dir("roundtrip");
    for head in [PolicyHead::Deterministic, PolicyHead::Gaussian, PolicyHead::Categorical] {
        let cfg = NetConfig::tiny(3, 20);
        let (path, o, a) = save_policy(&dir, &cfg, head);
        let p = Policy::load_expecting(&path, Device::Cpu, 3, 20).unwrap();
        assert_eq!(p.head(), head);
        let b = p.act(&o).unwrap();
        assert!(a.equal(&b), "{head:?}: actions differ after save -> load");
        let (idx, ga) = p.act_grid(&o).unwrap();
        assert_eq!(idx.size(), vec![9]);
        assert_eq!(ga.size(), vec![9, 3]);
        assert!(checkpoint::json_path(&path).exists());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn loading_names_the_path_and_the_mismatch() {
    tch::manual_seed(5);
    let dir = temp_dir("mismatch");
    let cfg = NetConfig::tiny(3, 20);
    let (path, _, _) = save_policy(&dir, &cfg, PolicyHead::Deterministic);
    let p = path.display().to_string();
    // Wrong K / L for the caller.
    let e = Policy::load_expecting(&path, Device::Cpu, 4, 20).unwrap_err().to_string();
    assert!(e.contains(&p) && e.contains("K (scans per state)") && e.contains('4') && e.contains('3'), "{e}");
    let e = Policy::load_expecting(&path, Device::Cpu, 3, 360).unwrap_err().to_string();
    assert!(e.contains("L (beams per scan)") && e.contains("360"), "{e}");
    // Wrong architecture: a bigger encoder than the file's.
    let ck = Checkpoint::read(&path).unwrap();
    let big = NetConfig { d_model: 32, ..cfg.clone() };
    let mut enc = Part::build(Device::Cpu, |p| Encoder::new(p, &big)).unwrap();
    let e = ck.load_part("encoder", &mut enc.vs).unwrap_err();
    assert!(matches!(e, NetError::Mismatch { .. }), "{e}");
    assert!(e.to_string().contains("shape") && e.to_string().contains(&p), "{e}");
    // Missing part.
    let mut enc = Part::build(Device::Cpu, |p| Encoder::new(p, &cfg)).unwrap();
    let e = ck.load_part("target_encoder", &mut enc.vs).unwrap_err().to_string();
    assert!(e.contains("target_encoder"), "{e}");
    // Not a checkpoint / no file.
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"hello").unwrap();
    let e = Policy::load(&junk, Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("junk.safetensors"), "{e}");
    let e = Policy::load(&dir.join("nope.safetensors"), Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("nope.safetensors"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn normaliser_fit_standardises() {
    let frames = Tensor::randn([500, 6], (Kind::Float, Device::Cpu)) * 3.0 + 10.0;
    let pose = Tensor::randn([400, 3], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
    let motion = Tensor::randn([400, seg_nets::MOTION_DIM as i64], (Kind::Float, Device::Cpu)) * 0.5;
    let diffs = Tensor::randn([100, 2, 6], (Kind::Float, Device::Cpu)) * 0.1;
    let n = Normaliser::fit(&frames, &diffs, &pose, &motion).unwrap();
    assert_eq!(n.beams(), 6);
    assert!((n.scan_mean_m[0] - 10.0).abs() < 0.5 && (n.scan_std_m[0] - 3.0).abs() < 0.5, "{n:?}");
    assert!((n.diff_std_m - 0.1).abs() < 0.02 && (n.pose_std[2] - 2.0).abs() < 0.3, "{n:?}");
    let t = n.tensors(Device::Cpu);
    let o = Obs { scans_m: frames.view([250, 2, 6]), pose: pose.narrow(0, 0, 250), motion: motion.narrow(0, 0, 250) };
    let f = t.apply(&o);
    let m = f64::try_from(f.scan.mean(Kind::Float)).unwrap();
    assert!(m.abs() < 0.3, "normalised scan mean {m}");
    assert_eq!(f.diffs.size(), vec![250, 1, 6]);
    // A constant column is centred, not blown up.
    let flat = Tensor::ones([10, 6], (Kind::Float, Device::Cpu));
    let n = Normaliser::fit(&flat, &diffs, &pose, &motion).unwrap();
    assert!(n.scan_std_m.iter().all(|&s| s >= 1e-3));
}

#[test]
fn config_validation_catches_bad_sizes() {
    assert!(NetConfig { k: 1, ..NetConfig::default() }.validate().is_err());
    assert!(NetConfig { d_model: 30, heads: 4, ..NetConfig::default() }.validate().is_err());
    NetConfig::default().validate().unwrap();
    let e = Part::build(Device::Cpu, |p| Encoder::new(p, &NetConfig { k: 1, ..NetConfig::default() })).unwrap_err();
    assert!(e.to_string().contains("k = 1"), "{e}");
}

/// `NetConfig::min_policy_weights` stays below the weights of real architectures and
/// near them (so it bounds what building costs), and a checkpoint whose metadata
/// claims bigger networks than its tensors hold is refused, naming the file, before
/// any network is built (`d_model` = 2^20 here: building it would need ~50 TB).
#[test]
fn metadata_claiming_bigger_networks_than_the_file_holds_is_refused_before_building() {
    tch::manual_seed(6);
    let count = |vs: &tch::nn::VarStore| -> u128 { vs.variables().values().map(|t| t.numel() as u128).sum() };
    let tiny = NetConfig::tiny(3, 20);
    let wide = NetConfig { pose_scales_m: vec![1.0, 4.0], actor_hidden: vec![64, 32, 16], ..NetConfig::tiny(4, 360) };
    for (cfg, head) in [
        (tiny.clone(), PolicyHead::Deterministic),
        (wide, PolicyHead::Gaussian),
        (NetConfig { k: 4, l: 360, ..NetConfig::default() }, PolicyHead::Deterministic),
    ] {
        let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &cfg)).unwrap();
        let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &cfg, head))).unwrap();
        let (have, need) = (count(&enc.vs) + count(&actor.vs), cfg.min_policy_weights());
        assert!(need <= have && have < 2 * need, "{cfg:?}: bound {need}, weights {have}");
    }
    let dir = temp_dir("oversized");
    let (path, _, _) = save_policy(&dir, &tiny, PolicyHead::Deterministic);
    assert!(Checkpoint::read(&path).unwrap().check_policy_size().is_ok());
    // The same tensors under metadata that claims a huge encoder.
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &tiny)).unwrap();
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &tiny, PolicyHead::Deterministic))).unwrap();
    let ck = Checkpoint::read(&path).unwrap();
    let mut meta = ck.meta.clone();
    meta.net.d_model = 1 << 20;
    let big = dir.join("big.safetensors");
    checkpoint::save(&big, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs)]).unwrap();
    let e = Policy::load(&big, Device::Cpu).unwrap_err();
    assert!(matches!(e, NetError::BadCheckpoint { .. }), "{e}");
    let text = e.to_string();
    assert!(text.contains("big.safetensors") && text.contains("at least"), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Fuzz regression (`checkpoint` target): widths near `usize::MAX` made the bound's sum
/// overflow `u128` (a panic in debug builds) before the checkpoint could be refused;
/// the bound saturates, and such metadata is refused as claiming too many weights.
#[test]
fn regression_min_policy_weights_saturates_for_absurd_widths() {
    let huge = NetConfig { d_model: usize::MAX, scan_hidden: usize::MAX, l: usize::MAX, ..NetConfig::tiny(3, 20) };
    assert_eq!(huge.min_policy_weights(), u128::MAX);
    let wide_state = NetConfig { pose_scales_m: vec![1.0; 4], ..huge.clone() };
    assert_eq!(wide_state.min_policy_weights(), u128::MAX);
    // One huge width among normal ones: above any file's weights, below the saturation.
    let one = NetConfig { d_model: 1 << 40, ..NetConfig::tiny(3, 20) };
    let b = one.min_policy_weights();
    assert!(b > 1 << 80 && b < u128::MAX, "{b}");
}

#[test]
fn a_gear_vote_averages_only_the_members_in_the_voted_gear() {
    // Members' actions [n = 3, B = 3, 3] (member-major), rows (accel, steer, gear). State
    // 0: gears 1, 0.8, -1 (forward by vote); state 1: 0.6, 1, -0.1 (forward, a member
    // hesitating in reverse); state 2: 1, -1, -0.5 (reverse).
    let a = Tensor::from_slice(&[
        0.6f32, 0.2, 1.0, 0.4, -0.2, 0.6, 0.5, 0.0, 1.0, // member 0
        1.0, 1.0, 0.8, 0.2, 0.4, 1.0, -0.2, 0.0, -1.0, // member 1
        -1.0, 0.6, -1.0, 0.0, 0.1, -0.1, 0.3, -0.4, -0.5, // member 2
    ])
    .view([3, 3, 3]);
    // Member-major: member m, state b at a[m][b].
    let v = seg_nets::policy::gear_vote(&a);
    let got: Vec<f32> = Vec::<f32>::try_from(&v.reshape([-1])).unwrap();
    let m = |b: usize| -> Vec<[f32; 3]> {
        (0..3)
            .map(|k| {
                let r: Vec<f32> = Vec::<f32>::try_from(&a.get(k).get(b as i64)).unwrap();
                [r[0], r[1], r[2]]
            })
            .collect()
    };
    for b in 0..3 {
        let rows = m(b);
        let mean_gear: f32 = rows.iter().map(|r| r[2]).sum::<f32>() / 3.0;
        let keep: Vec<&[f32; 3]> = rows.iter().filter(|r| (r[2] >= 0.0) == (mean_gear >= 0.0)).collect();
        assert!(!keep.is_empty());
        for d in 0..3 {
            let want = keep.iter().map(|r| r[d]).sum::<f32>() / keep.len() as f32;
            assert!((got[3 * b + d] - want).abs() < 1e-6, "state {b} dim {d}: {} against {want}", got[3 * b + d]);
        }
        // The voted gear is the mean's, and the plain mean differs where the members split.
        assert_eq!(got[3 * b + 2] >= 0.0, mean_gear >= 0.0, "state {b}");
    }
    let plain = a.mean_dim(0, false, Kind::Float);
    assert!(!plain.allclose(&v, 1e-3, 1e-3, false), "the vote equals the plain mean on split members");
    // Unanimous members: the vote is the mean.
    let same = a.abs();
    assert!(seg_nets::policy::gear_vote(&same).allclose(&same.mean_dim(0, false, Kind::Float), 1e-6, 1e-6, false));
}

#[test]
fn an_ensemble_acts_with_the_mean_of_its_members_and_refuses_unlike_members() {
    tch::manual_seed(8);
    let cfg = NetConfig::tiny(3, 20);
    let dirs: Vec<_> = (0..3).map(|i| temp_dir(&format!("ensemble-{i}"))).collect();
    let members: Vec<_> = dirs.iter().map(|d| save_policy(d, &cfg, PolicyHead::Deterministic).0).collect();
    let cks: Vec<Checkpoint> = members.iter().map(|p| Checkpoint::read(p).unwrap()).collect();
    let out = dirs[0].join("ensemble.safetensors");
    let meta = checkpoint::save_ensemble(&out, &cks, EnsembleCombine::Mean).unwrap();
    assert_eq!(
        meta.parts,
        ["encoder", "actor", "member1.encoder", "member1.actor", "member2.encoder", "member2.actor"]
    );
    let ens = Policy::load(&out, Device::Cpu).unwrap();
    assert_eq!(ens.members(), 3);
    let o = obs(7, 3, 20);
    let singles: Vec<Tensor> = members.iter().map(|p| Policy::load(p, Device::Cpu).unwrap().act(&o).unwrap()).collect();
    assert!(!singles[0].allclose(&singles[1], 1e-3, 1e-3, false), "members with other weights act alike");
    let mean = (&singles[0] + &singles[1] + &singles[2]) / 3.0;
    assert!(ens.act(&o).unwrap().allclose(&mean, 1e-5, 1e-6, false), "not the mean of the members");
    // The same members combined by gear vote act with `gear_vote` of their actions.
    let voted = dirs[2].join("voted.safetensors");
    let vmeta = checkpoint::save_ensemble(&voted, &cks, EnsembleCombine::GearVote).unwrap();
    assert_eq!(vmeta.combine, EnsembleCombine::GearVote);
    let vote = Policy::load(&voted, Device::Cpu).unwrap();
    assert_eq!(vote.meta.combine, EnsembleCombine::GearVote, "the combination did not survive the file");
    let want = seg_nets::policy::gear_vote(&Tensor::stack(&singles, 0));
    assert!(vote.act(&o).unwrap().allclose(&want, 1e-5, 1e-6, false), "not the gear vote of the members");
    // An ensemble as a member brings all its members: (3 members) + 1 is an ensemble of
    // four, acting with the mean of the four.
    let nested = dirs[1].join("nested.safetensors");
    let meta4 = checkpoint::save_ensemble(
        &nested,
        &[Checkpoint::read(&out).unwrap(), Checkpoint::read(&members[0]).unwrap()],
        EnsembleCombine::Mean,
    )
    .unwrap();
    assert_eq!(meta4.parts.len(), 8);
    assert_eq!(meta4.config["ensemble_of"].as_array().map(Vec::len), Some(4));
    let ens4 = Policy::load(&nested, Device::Cpu).unwrap();
    assert_eq!(ens4.members(), 4);
    let mean4 = (&singles[0] + &singles[1] + &singles[2] + &singles[0]) / 4.0;
    assert!(ens4.act(&o).unwrap().allclose(&mean4, 1e-5, 1e-6, false), "not the mean of the four");
    // A one-member policy acts exactly as before (no averaging arithmetic).
    let one = Policy::load(&members[0], Device::Cpu).unwrap();
    assert_eq!(one.members(), 1);
    assert!(one.act(&o).unwrap().equal(&singles[0]));

    // Unlike members are refused, named.
    let mut wide = cfg.clone();
    wide.d_model = 32;
    let other = temp_dir("ensemble-wide");
    let (wide_path, _, _) = save_policy(&other, &wide, PolicyHead::Deterministic);
    let e = checkpoint::save_ensemble(
        &out,
        &[Checkpoint::read(&members[0]).unwrap(), Checkpoint::read(&wide_path).unwrap()],
        EnsembleCombine::Mean,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("architecture") && e.contains("ensemble-wide"), "{e}");
    assert!(
        checkpoint::save_ensemble(&out, &[], EnsembleCombine::Mean)
            .unwrap_err()
            .to_string()
            .contains("at least two policies")
    );
    // One single policy alone is no ensemble; one ensemble alone is (re-combined).
    let e = checkpoint::save_ensemble(&out, &cks[..1], EnsembleCombine::Mean).unwrap_err().to_string();
    assert!(e.contains("at least two policies") && e.contains("ensemble-0"), "{e}");
    let again = dirs[1].join("again.safetensors");
    let m = checkpoint::save_ensemble(&again, &[Checkpoint::read(&out).unwrap()], EnsembleCombine::GearVote).unwrap();
    assert_eq!((m.parts.len(), m.combine), (6, EnsembleCombine::GearVote));

    // Metadata that lists a member whose tensors are not in the file is refused.
    let ck = Checkpoint::read(&members[0]).unwrap();
    let mut meta = ck.meta.clone();
    meta.parts.push("member1.actor".into());
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &cfg)).unwrap();
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &cfg, PolicyHead::Deterministic))).unwrap();
    let liar = other.join("liar.safetensors");
    checkpoint::save(&liar, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs)]).unwrap();
    let e = Policy::load(&liar, Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("ensemble member 1"), "{e}");
    for d in dirs.iter().chain([&other]) {
        std::fs::remove_dir_all(d).ok();
    }
}
