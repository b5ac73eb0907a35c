//! The same seed gives bit-identical weights after N steps. In its own test binary
//! (its own process), because the torch generator is global: a test running beside it
//! in the same process would draw from the same generator.

// Test helpers outside #[test] fns panic on failure too (clippy.toml allows unwrap in tests only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{normaliser, synth, tiny_cfg};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use seg_train::synthetic::SynthConfig;
use seg_train::{Algo, Learner};
use tch::nn;

fn weights(vss: &[&nn::VarStore]) -> Vec<(String, tch::Tensor)> {
    let mut v = Vec::new();
    for (i, vs) in vss.iter().enumerate() {
        for (n, t) in vs.variables() {
            v.push((format!("{i}.{n}"), t.detach().copy()));
        }
    }
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn run(algo: Algo, seed: u64) -> Vec<(String, tch::Tensor)> {
    let data = SynthConfig { episodes: 3, steps_per_episode: 20, k: 3, l: 16, ..SynthConfig::default() };
    let ds = synth(&data);
    let mut cfg = tiny_cfg(3, 16);
    cfg.sac.n_critics_sac_n = 4;
    tch::manual_seed(seed as i64);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pre = Learner::pretrain(&cfg, normaliser(&ds)).unwrap();
    for _ in 0..5 {
        pre.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    }
    let mut l = Learner::rl(algo, &cfg, normaliser(&ds), Some(&pre)).unwrap();
    for _ in 0..10 {
        l.update(&ds.sample_batch(&mut rng, 16)).unwrap();
    }
    let mut vss = vec![&l.encoder.vs, &l.actor.vs];
    if let Some(c) = &l.critic {
        vss.push(&c.vs);
    }
    if let Some(t) = &l.targets {
        vss.extend([&t.encoder.vs, &t.actor.vs, &t.critic.vs]);
    }
    weights(&vss)
}

#[test]
fn the_same_seed_gives_the_same_weights_after_n_steps() {
    tch::set_num_threads(1);
    for algo in [Algo::Cql, Algo::SacN, Algo::Td3Bc, Algo::Bc, Algo::Sac] {
        let a = run(algo, 7);
        let b = run(algo, 7);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.0, y.0);
            assert!(x.1.equal(&y.1), "{algo:?}: {} differs between two runs with seed 7", x.0);
        }
        let c = run(algo, 8);
        assert!(a.iter().zip(&c).any(|(x, y)| !x.1.equal(&y.1)), "{algo:?}: seed 8 gave seed 7's weights");
    }
}
