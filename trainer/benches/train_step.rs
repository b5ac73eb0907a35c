//! Gradient steps per second of CQL, TD3-BC and SAC-N: ours (tch) and the `PyTorch`
//! reference `benches/torch_ref.py` (same networks, batch, update step), run one after
//! the other with the same thread count, printed side by side; and ours with the
//! presets' frozen encoder (`rl.encoder_lr = 0`, states from a `StateCache`).
//!
//!     cargo bench -p seg-train --bench train_step
//!
//! Environment: `SEG_BENCH_THREADS` (default 2), `SEG_BENCH_SECONDS` per measurement
//! (default 10), `SEG_BENCH_ALGOS` (default `cql,td3-bc,sac-n`), `SEG_BENCH_PYTHON`
//! (default `.venv/bin/python` of the workspace; `none` skips the reference).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use seg_nets::Normaliser;
use seg_train::config::TrainConfig;
use seg_train::data::Dataset;
use seg_train::synthetic::{SynthConfig, generate};
use seg_train::{Algo, Learner};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn algo_of(name: &str) -> Option<Algo> {
    [Algo::Cql, Algo::Td3Bc, Algo::SacN, Algo::Sac, Algo::Bc].into_iter().find(|a| a.name() == name)
}

fn main() {
    if !seg_common::bench::bench_mode("train_step", "cargo bench --profile dev -p seg-train --bench train_step") {
        return;
    }
    let threads: i32 = env_or("SEG_BENCH_THREADS", 2);
    let seconds: f64 = env_or("SEG_BENCH_SECONDS", 10.0);
    let algos: String = env_or("SEG_BENCH_ALGOS", "cql,td3-bc,sac-n".to_owned());
    tch::set_num_threads(threads);
    tch::manual_seed(0);
    let cfg = TrainConfig::default();
    let (meta, arrays) = generate(&SynthConfig { episodes: 25, steps_per_episode: 40, ..SynthConfig::default() });
    let ds = Dataset::from_arrays(Path::new("<synthetic>"), meta, &arrays).expect("synthetic data");
    let norm = Normaliser::fit(&ds.frames, &ds.diff_sample(1024), &ds.pose, &ds.motion).expect("statistics");
    let mut ours: BTreeMap<String, f64> = BTreeMap::new();
    println!("machine: {} threads, batch {}, nets {:?}", threads, cfg.batch_size, cfg.net);
    for name in algos.split(',') {
        let Some(algo) = algo_of(name) else {
            eprintln!("unknown algorithm {name}");
            continue;
        };
        let mut l = Learner::rl(algo, &cfg, norm.clone(), None).expect("learner");
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..5 {
            l.update(&ds.sample_batch(&mut rng, cfg.batch_size)).expect("step");
        }
        let t0 = Instant::now();
        let mut steps = 0u64;
        while t0.elapsed().as_secs_f64() < seconds {
            l.update(&ds.sample_batch(&mut rng, cfg.batch_size)).expect("step");
            steps += 1;
        }
        let sps = steps as f64 / t0.elapsed().as_secs_f64();
        println!("ours (tch)        {name:7} {sps:8.2} steps/s  ({steps} steps)");
        ours.insert(name.to_owned(), sps);
        // The presets' frozen encoder (`rl.encoder_lr = 0`): states from a `StateCache`.
        let frozen =
            TrainConfig { rl: seg_train::config::RlConfig { encoder_lr: 0.0, ..cfg.rl.clone() }, ..cfg.clone() };
        let mut l = Learner::rl(algo, &frozen, norm.clone(), None).expect("learner");
        let tc = Instant::now();
        let cache = l.state_cache(&ds).expect("a frozen encoder has a cache");
        let build_s = tc.elapsed().as_secs_f64();
        let sampler = seg_train::data::Sampler::uniform();
        let t0 = Instant::now();
        let mut steps = 0u64;
        while t0.elapsed().as_secs_f64() < seconds {
            let idx = ds.sample_indices(&sampler, &mut rng, cfg.batch_size);
            l.update(&cache.batch(&ds, &idx)).expect("step");
            steps += 1;
        }
        let fsps = steps as f64 / t0.elapsed().as_secs_f64();
        println!(
            "ours, frozen enc. {name:7} {fsps:8.2} steps/s  ({steps} steps; x{:.2}; cache of {} rows in {build_s:.2} s)",
            fsps / sps,
            ds.len()
        );
    }

    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let python =
        std::env::var("SEG_BENCH_PYTHON").unwrap_or_else(|_| root.join(".venv/bin/python").display().to_string());
    if python == "none" {
        return;
    }
    let c = &cfg;
    let sizes = serde_json::json!({
        "k": ds.meta.k, "l": ds.meta.l, "scan_hidden": c.net.scan_hidden, "d_model": c.net.d_model,
        "heads": c.net.heads, "actor_hidden": c.net.actor_hidden, "critic_hidden": c.net.critic_hidden,
        "n_critics_sac_n": c.sac.n_critics_sac_n, "batch_size": c.batch_size, "gamma": c.rl.gamma,
        "polyak": c.rl.polyak, "actor_lr": c.rl.actor_lr, "critic_lr": c.rl.critic_lr,
        "encoder_lr": c.rl.encoder_lr, "alpha_lr": c.rl.alpha_lr, "cql_alpha": c.cql.alpha,
        "cql_tau": c.cql.tau, "n_uniform": c.cql.n_uniform, "n_policy": c.cql.n_policy,
        "policy_noise": c.cql.policy_noise, "noise_clip": c.td3bc.noise_clip,
        "policy_delay": c.td3bc.policy_delay, "td3bc_alpha": c.td3bc.alpha,
    });
    let cfg_path = std::env::temp_dir().join(format!("seg-bench-{}.json", std::process::id()));
    std::fs::write(&cfg_path, sizes.to_string()).expect("writing the reference's config");
    let script = root.join("trainer/benches/torch_ref.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .args(["--config", &cfg_path.display().to_string(), "--threads", &threads.to_string()])
        .args(["--seconds", &seconds.to_string(), "--algos", &algos])
        .output();
    let _ = std::fs::remove_file(&cfg_path);
    let out = match out {
        Ok(o) if o.status.success() => o,
        Ok(o) => {
            eprintln!("{python} {}: failed:\n{}", script.display(), String::from_utf8_lossy(&o.stderr));
            return;
        }
        Err(e) => {
            eprintln!("cannot run {python}: {e} (set SEG_BENCH_PYTHON, or run scripts/setup.sh)");
            return;
        }
    };
    println!(
        "\n| algorithm | ours (tch) steps/s | PyTorch mirror steps/s | ours / mirror | PyTorch naive steps/s | ours / naive |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    let mut refs: BTreeMap<(String, String), f64> = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(line) {
            let (Some(imp), Some(algo), Some(sps)) =
                (v["impl"].as_str(), v["algo"].as_str(), v["steps_per_s"].as_f64())
            else {
                continue;
            };
            println!("pytorch ({imp:14}) {algo:7} {sps:8.2} steps/s");
            refs.insert((imp.to_owned(), algo.to_owned()), sps);
        }
    }
    for (name, sps) in &ours {
        let m = refs.get(&("pytorch-mirror".to_owned(), name.clone())).copied().unwrap_or(f64::NAN);
        let n = refs.get(&("pytorch-naive".to_owned(), name.clone())).copied().unwrap_or(f64::NAN);
        println!("| {name} | {sps:.2} | {m:.2} | {:.2}x | {n:.2} | {:.2}x |", sps / m, sps / n);
    }
}
