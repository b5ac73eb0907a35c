//! Randomly initialised checkpoints (fixed seed): a policy to exercise the node, the
//! graph and the evaluation without training (`seg-policy init`).

use seg_nets::checkpoint::{self, CHECKPOINT_FORMAT, CheckpointMeta};
use seg_nets::{Actor, Encoder, NetConfig, Normaliser, Part, PolicyHead};
use std::path::Path;
use tch::Device;

/// Writes an untrained policy of architecture `net` (weights drawn from `seed`) to
/// `path`, with the fixed normalisation for scans of `range_max_m`.
pub fn write_random_checkpoint(
    path: &Path,
    net: &NetConfig,
    seed: i64,
    algorithm: &str,
    range_max_m: f32,
) -> anyhow::Result<()> {
    tch::manual_seed(seed);
    let head = PolicyHead::Deterministic;
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, net))?;
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, net, head)))?;
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.to_owned(),
        algorithm: algorithm.to_owned(),
        policy: head,
        net: net.clone(),
        critics: 0,
        normaliser: Normaliser::fixed(net.l, range_max_m),
        parts: vec!["encoder".to_owned(), "actor".to_owned()],
        steps: 0,
        dataset: None,
        git_revision: "unknown".to_owned(),
        config: serde_json::json!({ "random_init_seed": seed }),
        executor: seg_world::Executor::Nearest,
        combine: seg_nets::EnsembleCombine::Mean,
    };
    checkpoint::save(path, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs)])?;
    Ok(())
}

/// A tiny untrained policy (`NetConfig::tiny(k, l)`, weights from `seed`, scans up to
/// 80 m) written to `dir/{name}.safetensors`: the checkpoint of the policy crates' tests.
pub fn tiny_checkpoint(dir: &Path, name: &str, k: usize, l: usize, seed: i64) -> anyhow::Result<std::path::PathBuf> {
    let path = dir.join(format!("{name}.safetensors"));
    write_random_checkpoint(&path, &NetConfig::tiny(k, l), seed, "random", 80.0)?;
    Ok(path)
}
