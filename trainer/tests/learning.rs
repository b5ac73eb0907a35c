//! Tests that catch silent learning bugs (issue 5's must-shows): gradient isolation
//! between actor and critics, every parameter trained and no target touched, BC fits,
//! the value of a constant-reward probe, checkpoint round trips.

// Test helpers outside #[test] fns panic on failure too (clippy.toml allows unwrap in tests only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{normaliser, synth, temp_dir, tiny_cfg};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use seg_nets::{Policy, PolicyHead};
use seg_train::config::TrainConfig;
use seg_train::synthetic::SynthConfig;
use seg_train::{Algo, Learner, Metric};
use tch::{Device, Kind, nn};

const RL: [Algo; 4] = [Algo::Cql, Algo::Sac, Algo::SacN, Algo::Td3Bc];

/// libtorch's random generator is global to the process, and the test harness runs these
/// tests on parallel threads: a test that seeds it and then draws (initial weights, the
/// policy's noise) while another test reseeds gets other numbers in every run, which
/// once left the BC test short of its bound. Each test seeds and runs under this lock,
/// so its numbers are the same in every run.
static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Locks [`TORCH_RNG`] for the rest of the caller's scope and seeds the generator.
fn seeded(seed: i64) -> std::sync::MutexGuard<'static, ()> {
    let guard = TORCH_RNG.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    tch::manual_seed(seed);
    guard
}

fn small_data() -> SynthConfig {
    SynthConfig { episodes: 4, steps_per_episode: 24, k: 3, l: 16, ..SynthConfig::default() }
}

/// `(name, sum |grad|)` of every variable; an undefined gradient counts as 0.
fn grads(vs: &nn::VarStore) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> = vs
        .variables()
        .into_iter()
        .map(|(n, t)| {
            let g = t.grad();
            (n, if g.defined() { f64::try_from(g.abs().sum(Kind::Float)).unwrap() } else { 0.0 })
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn all_zero(vs: &nn::VarStore) -> bool {
    grads(vs).iter().all(|(_, g)| *g == 0.0)
}

fn all_nonzero(vs: &nn::VarStore, what: &str) {
    for (n, g) in grads(vs) {
        assert!(g > 0.0, "{what}: {n} got no gradient");
    }
}

fn cvs(l: &Learner) -> &nn::VarStore {
    &l.critic.as_ref().unwrap().vs
}

fn learner(algo: Algo, cfg: &TrainConfig, ds: &seg_train::Dataset) -> Learner {
    let cfg =
        TrainConfig { sac: seg_train::config::SacConfig { n_critics_sac_n: 5, ..cfg.sac.clone() }, ..cfg.clone() };
    Learner::rl(algo, &cfg, normaliser(ds), None).unwrap()
}

#[test]
fn actor_loss_leaves_critic_gradients_zero_and_critic_loss_leaves_actor_gradients_zero() {
    let _rng = seeded(10);
    let ds = synth(&small_data());
    let cfg = tiny_cfg(3, 16);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for algo in RL {
        let mut l = learner(algo, &cfg, &ds);
        let b = ds.sample_batch(&mut rng, 16);
        // Actor loss alone: gradients on the actor only.
        let losses = l.losses(&b).unwrap();
        l.zero_grad();
        losses.actor.as_ref().unwrap().backward();
        all_nonzero(&l.actor.vs, &format!("{algo:?} actor loss -> actor"));
        assert!(all_zero(cvs(&l)), "{algo:?}: the actor loss reached the critics: {:?}", grads(cvs(&l)));
        assert!(all_zero(&l.encoder.vs), "{algo:?}: the actor loss reached the encoder");
        if let Some(a) = &l.log_alpha {
            assert!(all_zero(&a.vs), "{algo:?}: the actor loss reached log_alpha");
        }
        // Critic loss alone: gradients on the critics and the encoder, none on the actor.
        let losses = l.losses(&b).unwrap();
        l.zero_grad();
        losses.critic.as_ref().unwrap().backward();
        all_nonzero(cvs(&l), &format!("{algo:?} critic loss -> critic"));
        all_nonzero(&l.encoder.vs, &format!("{algo:?} critic loss -> encoder"));
        assert!(all_zero(&l.actor.vs), "{algo:?}: the critic loss reached the actor: {:?}", grads(&l.actor.vs));
        // Temperature loss alone: log_alpha only.
        if l.log_alpha.is_some() {
            let losses = l.losses(&b).unwrap();
            l.zero_grad();
            losses.alpha.as_ref().unwrap().backward();
            all_nonzero(&l.log_alpha.as_ref().unwrap().vs, "alpha loss -> log_alpha");
            assert!(all_zero(&l.actor.vs) && all_zero(cvs(&l)) && all_zero(&l.encoder.vs));
        }
    }
}

#[test]
fn every_trainable_parameter_gets_a_gradient_and_targets_none() {
    let _rng = seeded(11);
    let ds = synth(&small_data());
    let cfg = tiny_cfg(3, 16);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let pre = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
    let mut cases: Vec<(String, Learner)> = vec![("pretrain".into(), pre)];
    for algo in RL.into_iter().chain([Algo::Bc]) {
        cases.push((format!("{algo:?}"), learner(algo, &cfg, &ds)));
    }
    for (name, mut l) in cases {
        let b = ds.sample_batch(&mut rng, 16);
        let losses = l.losses(&b).unwrap();
        l.zero_grad();
        losses.total().unwrap().backward();
        all_nonzero(&l.encoder.vs, &format!("{name} encoder"));
        all_nonzero(&l.actor.vs, &format!("{name} actor"));
        if let Some(c) = &l.critic {
            all_nonzero(&c.vs, &format!("{name} critic"));
        }
        if let Some(a) = &l.log_alpha {
            all_nonzero(&a.vs, &format!("{name} log_alpha"));
        }
        if let Some(t) = &l.targets {
            for vs in [&t.encoder.vs, &t.actor.vs, &t.critic.vs] {
                for (n, v) in vs.variables() {
                    assert!(!v.requires_grad(), "{name}: target {n} is trainable");
                    assert!(!v.grad().defined(), "{name}: target {n} got a gradient");
                }
            }
        }
    }
}

#[test]
fn targets_follow_by_polyak_and_td3bc_delays_the_actor() {
    let _rng = seeded(12);
    let ds = synth(&small_data());
    let cfg = tiny_cfg(3, 16);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut l = learner(Algo::Td3Bc, &cfg, &ds);
    let snapshot = |vs: &nn::VarStore| -> Vec<(String, tch::Tensor)> {
        let mut v: Vec<_> = vs.variables().into_iter().map(|(n, t)| (n, t.detach().copy())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let same = |a: &[(String, tch::Tensor)], b: &[(String, tch::Tensor)]| a.iter().zip(b).all(|(x, y)| x.1.equal(&y.1));
    let actor0 = snapshot(&l.actor.vs);
    let target0 = snapshot(&l.targets.as_ref().unwrap().critic.vs);
    l.update(&ds.sample_batch(&mut rng, 16)).unwrap(); // step 0: actor + targets
    let actor1 = snapshot(&l.actor.vs);
    let target1 = snapshot(&l.targets.as_ref().unwrap().critic.vs);
    assert!(!same(&actor0, &actor1), "step 0 must update the actor");
    assert!(!same(&target0, &target1), "step 0 must move the targets");
    let s = l.update(&ds.sample_batch(&mut rng, 16)).unwrap(); // step 1: critics only
    assert!(same(&actor1, &snapshot(&l.actor.vs)), "TD3-BC updated the actor on a delayed step");
    assert!(same(&target1, &snapshot(&l.targets.as_ref().unwrap().critic.vs)), "targets moved on a delayed step");
    assert!(s.get(Metric::ActorLoss).is_none() && s.get(Metric::CriticLoss).is_some());
    // Polyak: target' = target + rho (online - target) exactly (CQL moves every step).
    let mut c = learner(Algo::Cql, &cfg, &ds);
    c.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    let on = snapshot(&c.critic.as_ref().unwrap().vs);
    let before = snapshot(&c.targets.as_ref().unwrap().critic.vs);
    c.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    let on2 = snapshot(&c.critic.as_ref().unwrap().vs);
    let after = snapshot(&c.targets.as_ref().unwrap().critic.vs);
    let rho = cfg.rl.polyak;
    for i in 0..after.len() {
        let want = &before[i].1 + (&on2[i].1 - &before[i].1) * rho;
        assert!(after[i].1.allclose(&want, 1e-6, 1e-7, false), "{} is not a Polyak step", after[i].0);
        assert!(!on[i].1.equal(&on2[i].1));
    }
}

#[test]
fn actor_warmup_holds_the_actor_while_the_critics_learn() {
    let _rng = seeded(14);
    let ds = synth(&small_data());
    let mut cfg = tiny_cfg(3, 16);
    cfg.rl.actor_warmup_steps = 2;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for algo in [Algo::Cql, Algo::Sac] {
        let mut l = learner(algo, &cfg, &ds);
        let actor =
            |l: &Learner| l.actor.vs.variables().into_iter().map(|(n, t)| (n, t.detach().copy())).collect::<Vec<_>>();
        let same = |a: &[(String, tch::Tensor)], b: &[(String, tch::Tensor)]| {
            a.iter().all(|(n, t)| b.iter().any(|(m, u)| m == n && t.equal(u)))
        };
        let a0 = actor(&l);
        let c0: Vec<_> = cvs(&l).variables().into_iter().map(|(n, t)| (n, t.detach().copy())).collect();
        for step in 0..2 {
            let s = l.update(&ds.sample_batch(&mut rng, 16)).unwrap();
            assert!(s.get(Metric::ActorLoss).is_none(), "{algo:?}: an actor loss in warm-up step {step}");
        }
        assert!(same(&a0, &actor(&l)), "{algo:?}: the actor moved during the warm-up");
        let c1: Vec<_> = cvs(&l).variables().into_iter().map(|(n, t)| (n, t.detach().copy())).collect();
        assert!(!same(&c0, &c1), "{algo:?}: the critics did not learn during the warm-up");
        let s = l.update(&ds.sample_batch(&mut rng, 16)).unwrap();
        assert!(s.get(Metric::ActorLoss).is_some(), "{algo:?}: no actor loss after the warm-up");
        assert!(!same(&a0, &actor(&l)), "{algo:?}: the actor did not move after the warm-up");
    }
}

/// The BC error of CQL's actor after `steps` full-batch steps with `cql.bc_alpha`.
fn cql_bc_err(bc_alpha: f64, steps: usize) -> (f64, f64) {
    let _rng = seeded(15);
    let ds = synth(&SynthConfig { episodes: 2, steps_per_episode: 16, k: 3, l: 16, ..SynthConfig::default() });
    let mut cfg = tiny_cfg(3, 16);
    cfg.cql.bc_alpha = bc_alpha;
    cfg.rl.actor_lr = 2e-3;
    let mut l = learner(Algo::Cql, &cfg, &ds);
    let all = tch::Tensor::arange(ds.len() as i64, (Kind::Int64, Device::Cpu));
    let b = ds.batch(&all);
    let mut first = None;
    let mut last = f64::NAN;
    for _ in 0..steps {
        if let Some(e) = l.update(&b).unwrap().get(Metric::BcErr) {
            first.get_or_insert(e);
            last = e;
        }
    }
    (first.unwrap(), last)
}

#[test]
fn cql_bc_term_keeps_the_actor_on_the_labels() {
    // A small bc_alpha: the BC term dominates the actor's loss.
    let (first, with_bc) = cql_bc_err(0.01, 400);
    let (_, without) = cql_bc_err(0.0, 400);
    assert!(with_bc < 0.5 * first, "the BC term did not pull the actor: {first} -> {with_bc}");
    assert!(with_bc < 0.5 * without, "with the BC term {with_bc}, without {without}");
}

#[test]
fn bc_drives_the_error_on_a_tiny_dataset_near_zero() {
    let _rng = seeded(13);
    let ds = synth(&SynthConfig { episodes: 2, steps_per_episode: 16, k: 3, l: 16, ..SynthConfig::default() });
    let mut cfg = tiny_cfg(3, 16);
    cfg.bc.lr = 2e-3;
    cfg.net.actor_hidden = vec![64, 64];
    let mut l = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
    let all = tch::Tensor::arange(ds.len() as i64, (Kind::Int64, Device::Cpu));
    let b = ds.batch(&all);
    let first = l.losses(&b).unwrap().stats().unwrap().get(Metric::BcErr).unwrap();
    // Full-batch steps until the error is near zero, at most 5000 (2,184 with this seed,
    // in every run: see `TORCH_RNG`).
    let mut last = first;
    let mut steps = 0;
    while steps < 5000 && last >= 0.05 {
        last = l.update(&b).unwrap().get(Metric::BcErr).unwrap();
        steps += 1;
    }
    assert!(first > 0.3, "initial BC error {first} suspiciously small");
    assert!(last < 0.05, "BC error only went from {first} to {last} in {steps} steps");
}

#[test]
fn a_categorical_head_fits_in_stage_1_and_cql_carries_it_on_into_its_checkpoint() {
    let _rng = seeded(16);
    let ds = synth(&SynthConfig { episodes: 2, steps_per_episode: 16, k: 3, l: 16, ..SynthConfig::default() });
    let mut cfg = tiny_cfg(3, 16);
    cfg.bc.lr = 2e-3;
    cfg.bc.head = seg_train::config::ActionHead::Categorical;
    cfg.net.actor_hidden = vec![64, 64];
    let mut pre = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
    assert_eq!(pre.actor.net.head(), PolicyHead::Categorical);
    let all = tch::Tensor::arange(ds.len() as i64, (Kind::Int64, Device::Cpu));
    let b = ds.batch(&all);
    let first = pre.losses(&b).unwrap().stats().unwrap();
    let mut last = first;
    for _ in 0..3000 {
        last = pre.update(&b).unwrap();
        if last.get(Metric::BcErr).unwrap() < 0.1 {
            break;
        }
    }
    let (e0, e1) = (first.get(Metric::BcErr).unwrap(), last.get(Metric::BcErr).unwrap());
    assert!(e0 > 0.3 && e1 < 0.1, "BC error of the decoded actions {e0} -> {e1}");
    assert!(last.get(Metric::BcLoss).unwrap() < first.get(Metric::BcLoss).unwrap(), "cross-entropy did not fall");
    // Stage 2 keeps the head (and with bc-head, its weights); SAC keeps its Gaussian.
    cfg.rl.actor_init = seg_train::config::ActorInit::BcHead;
    let mut cql = Learner::rl(Algo::Cql, &cfg, normaliser(&ds), Some(&pre)).unwrap();
    assert_eq!(cql.actor.net.head(), PolicyHead::Categorical);
    let x = cql.encode(b.obs().unwrap());
    assert!(cql.actor.net.act(&x).equal(&pre.actor.net.act(&x)), "bc-head did not copy the categorical head");
    assert_eq!(learner(Algo::Sac, &cfg, &ds).actor.net.head(), PolicyHead::Gaussian);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..3 {
        let st = cql.update(&ds.sample_batch(&mut rng, 16)).unwrap();
        assert!(st.get(Metric::ActorLoss).is_some_and(f64::is_finite) || cql.steps <= cfg.rl.actor_warmup_steps);
    }
    let dir = temp_dir("categorical");
    let path = dir.join("cql.safetensors");
    cql.save(&path, None, cql.steps).unwrap();
    let p = Policy::load(&path, Device::Cpu).unwrap();
    assert_eq!(p.head(), PolicyHead::Categorical);
    let ours = tch::no_grad(|| cql.actor.net.act(&cql.encode(b.obs().unwrap())));
    assert!(p.act(b.obs().unwrap()).unwrap().equal(&ours), "actions differ after save -> load");
    std::fs::remove_dir_all(&dir).ok();
}

fn probe_q(algo: Algo) -> (f64, f64) {
    let _rng = seeded(14);
    let r = 1.0f32;
    let ds = synth(&SynthConfig {
        episodes: 4,
        steps_per_episode: 16,
        k: 2,
        l: 8,
        constant_reward: Some(r),
        ..SynthConfig::default()
    });
    let mut cfg = tiny_cfg(2, 8);
    // gamma 0.9 (Q = 10 r) and fast targets: the fixed point is reached in hundreds of
    // steps; the TD machinery under test is the same for any gamma.
    cfg.rl.gamma = 0.9;
    cfg.rl.polyak = 0.2;
    cfg.cql.alpha = 0.0;
    cfg.rl.critic_lr = 3e-3;
    cfg.rl.encoder_lr = 1e-3;
    let mut l = learner(algo, &cfg, &ds);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut q = Vec::new();
    let trace = std::env::var_os("SEG_PROBE_TRACE").is_some();
    for i in 0..800 {
        let s = l.update(&ds.sample_batch(&mut rng, 32)).unwrap();
        q.push(s.get(Metric::QData).unwrap());
        if trace && i % 50 == 0 {
            eprintln!(
                "{algo:?} step {i}: Q {:.3}, Q(pi) {:?}, td {:?}",
                q[i],
                s.get(Metric::QPolicy),
                s.get(Metric::TdLoss)
            );
        }
    }
    let tail = &q[q.len() - 50..];
    (tail.iter().sum::<f64>() / tail.len() as f64, f64::from(r) / (1.0 - cfg.rl.gamma))
}

#[test]
fn constant_reward_probe_q_approaches_r_over_one_minus_gamma() {
    for algo in [Algo::Cql, Algo::Td3Bc] {
        let (q, want) = probe_q(algo);
        assert!((q - want).abs() < 0.05 * want, "{algo:?}: Q = {q}, expected r / (1 - gamma) = {want}");
    }
}

#[test]
fn save_then_load_gives_identical_actions() {
    let _rng = seeded(15);
    let ds = synth(&small_data());
    let cfg = tiny_cfg(3, 16);
    let dir = temp_dir("learn-roundtrip");
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for algo in [Algo::Cql, Algo::Sac] {
        let mut l = learner(algo, &cfg, &ds);
        for _ in 0..3 {
            l.update(&ds.sample_batch(&mut rng, 16)).unwrap();
        }
        let path = dir.join(format!("{}.safetensors", algo.name()));
        l.save(&path, None, l.steps).unwrap();
        let p = Policy::load(&path, Device::Cpu).unwrap();
        assert_eq!(p.head(), if algo == Algo::Sac { PolicyHead::Gaussian } else { PolicyHead::Deterministic });
        assert_eq!(p.meta.algorithm, algo.name());
        let b = ds.sample_batch(&mut rng, 20);
        let ours = tch::no_grad(|| {
            let f = l.normaliser.tensors(Device::Cpu).apply(b.obs().unwrap());
            let z = l.encoder.net.forward(&f);
            l.actor.net.act(&f.state(&z, &cfg.net.pose_scales_m))
        });
        assert!(p.act(b.obs().unwrap()).unwrap().equal(&ours), "{algo:?}: actions differ after save -> load");
        // The learner reloads its own checkpoint too (the --pretrained path).
        let ck = seg_nets::Checkpoint::read(&path).unwrap();
        let mut fresh = learner(algo, &cfg, &ds);
        fresh.load(&ck).unwrap();
        let mut other = tiny_cfg(3, 16);
        other.net.d_model = 8;
        let mut wrong = learner(algo, &other, &ds);
        let e = wrong.load(&ck).unwrap_err().to_string();
        assert!(e.contains("architecture") && e.contains(&path.display().to_string()), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sac_n_ensemble_min_is_over_all_members() {
    let _rng = seeded(16);
    let ds = synth(&small_data());
    let cfg = tiny_cfg(3, 16);
    let l = learner(Algo::SacN, &cfg, &ds);
    assert_eq!(l.critic.as_ref().unwrap().net.len(), 5);
    let full = Learner::rl(Algo::SacN, &cfg, normaliser(&ds), None).unwrap();
    assert_eq!(full.critic.as_ref().unwrap().net.len(), 20);
    assert_eq!(Learner::rl(Algo::Cql, &cfg, normaliser(&ds), None).unwrap().critic.unwrap().net.len(), 2);
    assert!(Learner::rl(Algo::Bc, &cfg, normaliser(&ds), None).unwrap().critic.is_none());
}

#[test]
fn bc_ema_averages_stage_1_weights_and_adopt_installs_the_average() {
    let _rng = seeded(21);
    let ds = synth(&small_data());
    let mut cfg = tiny_cfg(3, 16);
    cfg.bc.ema = 0.75;
    cfg.bc.lr = 1e-2;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut l = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
    let snapshot = |vs: &nn::VarStore| -> Vec<(String, tch::Tensor)> {
        let mut v: Vec<_> = vs.variables().into_iter().map(|(n, t)| (n, t.detach().copy())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let w0 = snapshot(&l.actor.vs);
    l.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    let w1 = snapshot(&l.actor.vs);
    l.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    let w2 = snapshot(&l.actor.vs);
    // avg_0 = w0; avg_n = 0.75 avg_(n-1) + 0.25 w_n.
    let dir = temp_dir("bc_ema");
    let path = dir.join("avg.safetensors");
    l.save_averaged(&path, None, l.steps).unwrap();
    let unchanged = snapshot(&l.actor.vs);
    assert!(unchanged.iter().zip(&w2).all(|(a, b)| a.1.equal(&b.1)), "saving the average changed the online weights");
    let obs = ds.observations(&tch::Tensor::arange(8, (Kind::Int64, Device::Cpu))).0;
    let act = |l: &Learner| {
        tch::no_grad(|| {
            let f = l.normaliser.tensors(Device::Cpu).apply(&obs);
            let z = l.encoder.net.forward(&f);
            l.actor.net.act(&f.state(&z, &l.config().net.pose_scales_m))
        })
    };
    let online = act(&l);
    let saved = Policy::load(&path, Device::Cpu).unwrap().act(&obs).unwrap();
    l.adopt_average().unwrap();
    let adopted = snapshot(&l.actor.vs);
    for i in 0..w0.len() {
        let avg1 = &w0[i].1 * 0.75 + &w1[i].1 * 0.25;
        let want = &avg1 * 0.75 + &w2[i].1 * 0.25;
        assert!(adopted[i].1.allclose(&want, 1e-5, 1e-6, false), "{} is not the moving average", adopted[i].0);
        assert!(!w2[i].1.equal(&want), "{}: the average equals the last weights", w2[i].0);
    }
    // The saved average is what the learner drives after adopting it, not the online weights.
    let after = act(&l);
    assert!(saved.allclose(&after, 1e-5, 1e-6, false), "saved average differs from the adopted weights");
    assert!(!online.allclose(&after, 1e-5, 1e-6, false), "the average drives like the online weights");
    // A snapshot with averaging off is the online learner itself.
    cfg.bc.ema = 0.0;
    let plain = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
    plain.save_averaged(&path, None, 0).unwrap();
    let p = Policy::load(&path, Device::Cpu).unwrap().act(&obs).unwrap();
    assert!(p.allclose(&act(&plain), 1e-6, 1e-7, false));
    // Stage 2 averages its encoder and actor with `rl.ema` the same way; critics are not averaged.
    cfg.rl.ema = 0.5;
    let mut c = Learner::rl(Algo::Td3Bc, &cfg, normaliser(&ds), None).unwrap();
    let a0 = snapshot(&c.actor.vs);
    c.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    let a1 = snapshot(&c.actor.vs);
    assert!(a0.iter().zip(&a1).any(|(x, y)| !x.1.equal(&y.1)), "the actor did not move: the average would be trivial");
    let critic1 = snapshot(&c.critic.as_ref().unwrap().vs);
    c.adopt_average().unwrap();
    for i in 0..a0.len() {
        let want = &a0[i].1 * 0.5 + &a1[i].1 * 0.5;
        assert!(snapshot(&c.actor.vs)[i].1.allclose(&want, 1e-5, 1e-6, false), "stage 2 average of {}", a0[i].0);
    }
    assert!(snapshot(&c.critic.as_ref().unwrap().vs).iter().zip(&critic1).all(|(a, b)| a.1.equal(&b.1)));
    std::fs::remove_dir_all(&dir).ok();
}

/// `rl.encoder_lr = 0` freezes the encoder exactly (weights, target and average stay
/// bit-equal to it), which is what lets stage 2 take its states from a `StateCache`;
/// the cached states equal the per-update encoding, and the updates on them follow
/// the uncached updates within float rounding, for every stage 2 method.
#[test]
fn frozen_encoder_states_are_cached_and_updates_match_the_uncached_ones() {
    let ds = synth(&small_data());
    let mut cfg = tiny_cfg(3, 16);
    cfg.rl.ema = 0.5;
    cfg.rl.actor_warmup_steps = 0;
    let snapshot = |vs: &nn::VarStore| -> Vec<(String, tch::Tensor)> {
        let mut v: Vec<_> = vs.variables().into_iter().map(|(n, t)| (n, t.detach().copy())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let same = |a: &[(String, tch::Tensor)], b: &[(String, tch::Tensor)]| a.iter().zip(b).all(|(x, y)| x.1.equal(&y.1));
    // The default (the paper's 1e-5) trains the encoder: no cache.
    {
        let _rng = seeded(30);
        let l = learner(Algo::Cql, &cfg, &ds);
        assert!(!l.encoder_frozen() && l.state_cache(&ds).is_none());
        assert!(!Learner::pretrain(&cfg, normaliser(&ds)).unwrap().encoder_frozen(), "stage 1 always trains it");
    }
    cfg.rl.encoder_lr = 0.0;
    for algo in [Algo::Cql, Algo::Sac, Algo::SacN, Algo::Td3Bc, Algo::Bc] {
        let _rng = seeded(31);
        let mut plain = learner(algo, &cfg, &ds);
        tch::manual_seed(31);
        let mut cached = learner(algo, &cfg, &ds);
        assert!(cached.encoder_frozen(), "{algo:?}");
        let enc0 = snapshot(&cached.encoder.vs);
        let actor0 = snapshot(&cached.actor.vs);
        let cache = cached.state_cache(&ds).expect("a frozen encoder has a cache");
        assert_eq!(cache.s.size()[0], ds.len() as i64);
        let idx = tch::Tensor::arange(ds.len() as i64, (Kind::Int64, Device::Cpu));
        let all = ds.batch(&idx);
        assert!(cache.s.allclose(&cached.encode(all.obs().unwrap()), 1e-5, 1e-6, false), "{algo:?}: cached s_t");
        assert!(
            cache.s2.allclose(&cached.encode(all.next_obs().unwrap()), 1e-5, 1e-6, false),
            "{algo:?}: cached s_t+1"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for step in 0..6 {
            let sampler = seg_train::data::Sampler::uniform();
            let idx = ds.sample_indices(&sampler, &mut rng, 16);
            // The same libtorch random numbers (SAC's samples, CQL's candidates) for both.
            tch::manual_seed(100 + step);
            let a = plain.update(&ds.batch(&idx)).unwrap();
            tch::manual_seed(100 + step);
            let b = cached.update(&cache.batch(&ds, &idx)).unwrap();
            for m in [Metric::CriticLoss, Metric::ActorLoss, Metric::BcLoss] {
                if let (Some(x), Some(y)) = (a.get(m), b.get(m)) {
                    assert!((x - y).abs() <= 1e-4 * (1.0 + x.abs()), "{algo:?} step {step} {m:?}: {x} vs {y}");
                } else {
                    assert_eq!(a.get(m).is_some(), b.get(m).is_some(), "{algo:?} {m:?}");
                }
            }
        }
        assert!(same(&enc0, &snapshot(&cached.encoder.vs)), "{algo:?}: the frozen encoder changed");
        assert!(same(&enc0, &snapshot(&plain.encoder.vs)), "{algo:?}: the frozen encoder changed (uncached)");
        if let Some(t) = &plain.targets {
            assert!(same(&enc0, &snapshot(&t.encoder.vs)), "{algo:?}: the target encoder left the encoder");
        }
        let (pa, ca) = (snapshot(&plain.actor.vs), snapshot(&cached.actor.vs));
        for (x, y) in pa.iter().zip(&ca) {
            assert!(x.1.allclose(&y.1, 1e-4, 1e-5, false), "{algo:?}: actor {} differs", x.0);
        }
        assert!(!same(&actor0, &ca), "{algo:?}: the actor did not learn");
        // A cached batch carries no scans, and a learner whose encoder trains refuses it.
        let idx = tch::Tensor::arange(8, (Kind::Int64, Device::Cpu));
        assert!(cache.batch(&ds, &idx).obs().is_none());
        let training =
            TrainConfig { rl: seg_train::config::RlConfig { encoder_lr: 1e-5, ..cfg.rl.clone() }, ..cfg.clone() };
        let e = learner(algo, &training, &ds).update(&cache.batch(&ds, &idx)).unwrap_err().to_string();
        assert!(e.contains("cached states"), "{algo:?}: {e}");
    }
}

/// `Learner::scale_lr` scales every optimiser's rate (the schedule's step): at 0 an
/// update leaves the weights exactly as they were, at 1 (the configured rate) it moves
/// them, and an update at half the rate moves them less than one at the full rate.
#[test]
fn scaled_learning_rates_scale_the_steps() {
    let _rng = seeded(40);
    let ds = synth(&small_data());
    let cfg = tiny_cfg(3, 16);
    let snapshot = |vs: &nn::VarStore| -> Vec<tch::Tensor> {
        let mut v: Vec<_> = vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.into_iter().map(|(_, t)| t.detach().copy()).collect()
    };
    let moved = |a: &[tch::Tensor], b: &[tch::Tensor]| -> f64 {
        a.iter().zip(b).map(|(x, y)| f64::try_from((x - y).abs().sum(Kind::Float)).unwrap()).sum()
    };
    let mut steps = Vec::new();
    for factor in [0.0, 0.5, 1.0] {
        tch::manual_seed(41);
        let mut l = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
        let b = ds.batch(&tch::Tensor::arange(16, (Kind::Int64, Device::Cpu)));
        let w0 = snapshot(&l.actor.vs);
        l.scale_lr(factor);
        l.update(&b).unwrap();
        steps.push(moved(&w0, &snapshot(&l.actor.vs)));
    }
    assert_eq!(steps[0], 0.0, "a zero rate moved the weights");
    assert!(steps[1] > 0.0 && steps[1] < steps[2], "steps at 0.5 / 1.0 of the rate: {steps:?}");
}
