//! Checkpoint loading (`seg_nets::Checkpoint::read`, then what the policy node does with
//! it: `expect_shape`, `Policy::from_checkpoint` and one action on a zero observation).
//! The reader takes a path, so each input goes to a scratch file.
//!
//! Seeds: tiny checkpoints written by `seg_nets::checkpoint::save` (K = 2, L = 8, the
//! three policy heads), a tiny two-member ensemble (`save_ensemble`), and a small
//! safetensors file with the real checkpoint's metadata (`models/best/checkpoint.json`,
//! the same JSON as in `checkpoint.safetensors`' header) and one tensor; the 4.9 MB real
//! file itself would make every input a 4.9 MB copy.
//!
//! Structure-aware mutation: a quarter of the mutants mutate the bytes; the others
//! parse the safetensors layout (8-byte header length, JSON header, data) and mutate
//! the JSON header as text, or the checkpoint metadata inside it (a JSON string in
//! `__metadata__`), or a tensor's `dtype`/`shape`/`data_offsets`, and re-pack the file
//! with a correct header length.
//!
//! libtorch allocates outside the Rust allocator, so the allocation limit would not
//! see a huge network: the library's size check (`Checkpoint::check_policy_size`)
//! must refuse one first, and only the harness's own observation is bounded here.

use super::{Env, Target, scratch_file, scratch_path};
use crate::engine::{InputKind, Mutator, Outcome, TEXT_TOKENS, identifiers};
use seg_nets::checkpoint::{CHECKPOINT_FORMAT, CheckpointMeta, META_KEY, expect_shape, save};
use seg_nets::{Actor, Checkpoint, DatasetRef, Encoder, NetConfig, Normaliser, Obs, Part, Policy, PolicyHead};
use serde_json::Value;
use std::collections::HashMap;
use tch::{Device, Kind, Tensor};

/// A tiny checkpoint file's bytes.
fn tiny(head: PolicyHead, pose_scales: Vec<f64>) -> Result<Vec<u8>, String> {
    let e = |e: seg_nets::NetError| e.to_string();
    let mut net = NetConfig::tiny(2, 8);
    net.actor_hidden = vec![8];
    net.scan_hidden = 8;
    net.d_model = 8;
    net.pose_scales_m = pose_scales;
    let enc = Part::build(Device::Cpu, |p| Encoder::new(p, &net)).map_err(e)?;
    let actor = Part::build(Device::Cpu, |p| Ok(Actor::new(p, &net, head))).map_err(e)?;
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        algorithm: "bc".into(),
        policy: head,
        net: net.clone(),
        critics: 0,
        normaliser: Normaliser::fixed(net.l, 12.0),
        parts: vec!["encoder".into(), "actor".into()],
        steps: 3,
        dataset: Some(DatasetRef { path: "d.safetensors".into(), hash: "sha256:00".into() }),
        git_revision: "seed".into(),
        config: serde_json::json!({ "seed": 1, "algo": "bc" }),
        executor: seg_world::Executor::default(),
        combine: seg_nets::EnsembleCombine::Mean,
    };
    let path = scratch_path("checkpoint-seed.safetensors")?;
    save(&path, &meta, &[("encoder", &enc.vs), ("actor", &actor.vs)]).map_err(e)?;
    let bytes = std::fs::read(&path).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(seg_nets::checkpoint::json_path(&path));
    Ok(bytes)
}

/// A tiny ensemble checkpoint's bytes: two tiny members (`seg_nets::checkpoint::save_ensemble`).
fn tiny_ensemble() -> Result<Vec<u8>, String> {
    let e = |e: seg_nets::NetError| e.to_string();
    let mut members = Vec::new();
    for k in 0..2 {
        let p = scratch_path(&format!("ensemble-member-{k}.safetensors"))?;
        std::fs::write(&p, tiny(PolicyHead::Deterministic, Vec::new())?).map_err(|e| e.to_string())?;
        members.push(Checkpoint::read(&p).map_err(e)?);
        let _ = std::fs::remove_file(&p);
    }
    let path = scratch_path("ensemble-seed.safetensors")?;
    seg_nets::checkpoint::save_ensemble(&path, &members, seg_nets::checkpoint::EnsembleCombine::GearVote).map_err(e)?;
    let bytes = std::fs::read(&path).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(seg_nets::checkpoint::json_path(&path));
    Ok(bytes)
}

/// A safetensors file with the real checkpoint's metadata and one 2x2 tensor.
fn real_meta(env: &Env) -> Result<Vec<u8>, String> {
    let json = env.read_text("models/best/checkpoint.json")?;
    // The header holds it compact, as `save` writes it.
    let compact = serde_json::to_string(&serde_json::from_str::<Value>(&json).map_err(|e| e.to_string())?)
        .map_err(|e| e.to_string())?;
    let data: Vec<u8> = [1.0f32, -2.0, 0.5, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 2], &data).map_err(|e| e.to_string())?;
    safetensors::tensor::serialize(
        [("encoder.goal.weight", view)],
        Some(HashMap::from([(META_KEY.to_owned(), compact)])),
    )
    .map_err(|e| e.to_string())
}

fn seeds(env: &Env) -> Result<Vec<Vec<u8>>, String> {
    // One libtorch thread: the networks are tiny, and the machine may be shared.
    tch::set_num_threads(1);
    Ok(vec![
        tiny(PolicyHead::Deterministic, Vec::new())?,
        tiny(PolicyHead::Gaussian, vec![1.0])?,
        tiny(PolicyHead::Categorical, Vec::new())?,
        tiny_ensemble()?,
        real_meta(env)?,
    ])
}

fn dict(env: &Env) -> Vec<Vec<u8>> {
    let mut d: Vec<Vec<u8>> = TEXT_TOKENS.iter().map(|t| t.as_bytes().to_vec()).collect();
    for w in [
        "\\\"",
        "\\\\",
        ":",
        "null",
        "[0]",
        "[-1]",
        "[0,0]",
        "\"F32\"",
        "\"F64\"",
        "\"BF16\"",
        "\"U8\"",
        "\"BOOL\"",
        "dtype",
        "shape",
        "data_offsets",
        "__metadata__",
        "seg_checkpoint",
        "seg-checkpoint/1",
        "deterministic",
        "gaussian",
        "categorical",
        "nearest",
        "encoder",
        "actor",
        "critic",
        "target_encoder",
        "member1.encoder",
        "member1.actor",
        "member2.actor",
    ] {
        d.push(w.as_bytes().to_vec());
    }
    if let Ok(text) = env.read_text("models/best/checkpoint.json") {
        d.extend(identifiers(&text).into_iter().map(String::into_bytes));
    }
    d.sort();
    d.dedup();
    d
}

/// The parts of a safetensors file: header JSON text and the data after it.
fn split(bytes: &[u8]) -> Option<(&[u8], &[u8])> {
    let n = usize::try_from(u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?)).ok()?;
    let header = bytes.get(8..8usize.checked_add(n)?)?;
    Some((header, &bytes[8 + n..]))
}

fn pack(header: &[u8], data: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header);
    out.extend_from_slice(data);
}

/// Interesting tensor dimensions.
const DIMS: &[i64] = &[0, 1, 2, 3, 4, 8, 16, 255, 65_536, 4_294_967_296, i64::MAX];

/// The structure-aware mutator (see the module docs).
fn mutate(m: &mut Mutator<'_>, parent: &[u8], other: &[u8], out: &mut Vec<u8>) {
    let Some((header, data)) = split(parent).filter(|_| !m.rng.one_in(4)) else {
        return m.mutate(parent, other, InputKind::Binary, out);
    };
    let parsed: Option<serde_json::Map<String, Value>> = serde_json::from_slice(header).ok();
    match (m.rng.below(3), parsed) {
        (0, Some(mut map)) => {
            // The checkpoint metadata, as text.
            let meta = map
                .get("__metadata__")
                .and_then(|v| v.get(META_KEY))
                .and_then(Value::as_str)
                .unwrap_or("{}")
                .as_bytes()
                .to_vec();
            let mut mutated = Vec::new();
            m.mutate(&meta, b"", InputKind::Text, &mut mutated);
            let text = String::from_utf8_lossy(&mutated).into_owned();
            map.entry("__metadata__").or_insert_with(|| Value::Object(serde_json::Map::new()));
            if let Some(Value::Object(md)) = map.get_mut("__metadata__") {
                md.insert(META_KEY.to_owned(), Value::String(text));
            }
            let header = serde_json::to_vec(&map).unwrap_or_default();
            pack(&header, data, out);
        }
        (1, Some(mut map)) => {
            // One tensor entry's dtype, shape or offsets.
            let names: Vec<String> = map.keys().filter(|k| *k != "__metadata__").cloned().collect();
            if names.is_empty() {
                return m.mutate(parent, other, InputKind::Binary, out);
            }
            let name = m.rng.pick(&names).clone();
            if let Some(Value::Object(t)) = map.get_mut(&name) {
                match m.rng.below(3) {
                    0 => {
                        let d = *m.rng.pick(&["F32", "F64", "F16", "BF16", "I64", "U8", "BOOL", "F8_E4M3", "X"]);
                        t.insert("dtype".into(), Value::from(d));
                    }
                    1 => {
                        let rank = m.rng.below(4);
                        let shape: Vec<Value> = (0..rank).map(|_| Value::from(*m.rng.pick(DIMS))).collect();
                        t.insert("shape".into(), Value::Array(shape));
                    }
                    _ => {
                        let len = data.len() as i64;
                        let a = *m.rng.pick(&[0, 1, 4, len / 2, len, len + 4]);
                        let b = *m.rng.pick(&[0, 4, 16, len / 2, len, len + 4, i64::MAX]);
                        t.insert("data_offsets".into(), Value::Array(vec![Value::from(a), Value::from(b)]));
                    }
                }
            }
            let header = serde_json::to_vec(&map).unwrap_or_default();
            pack(&header, data, out);
        }
        _ => {
            // The header JSON as text.
            let mut mutated = Vec::new();
            m.mutate(header, b"", InputKind::Text, &mut mutated);
            pack(&mutated, data, out);
        }
    }
    out.truncate(m.max_len);
}

/// Whether the harness's zero observation (`[1, K, L]`) is cheap. The networks' size
/// needs no bound here: `Policy::from_checkpoint` refuses metadata that claims more
/// weights than the file holds (`Checkpoint::check_policy_size`) before building, so
/// mutants with huge widths exercise that check.
fn small(net: &NetConfig) -> bool {
    net.k <= 64 && net.k.saturating_mul(net.l) <= 1 << 20
}

fn run(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    let path = scratch_file("checkpoint.safetensors", data)?;
    let Some(ck) = out.ok("read", Checkpoint::read(&path)) else { return Ok(()) };
    out.add("read");
    let meta = &ck.meta;
    for p in &meta.parts {
        if ["encoder", "actor", "critic", "target_encoder", "target_critic"].contains(&p.as_str()) {
            out.add(&format!("part {p}"));
        } else {
            out.add("part of another name");
        }
    }
    out.count("parts", meta.parts.len());
    if let Err(e) = expect_shape(meta, &path, meta.net.k, meta.net.l) {
        out.error("shape", &e);
    }
    if !small(&meta.net) {
        out.add("observation too large for the harness");
        return Ok(());
    }
    let Some(policy) = out.ok("policy", Policy::from_checkpoint(&ck, Device::Cpu)) else { return Ok(()) };
    out.add("policy");
    let (k, l) = (policy.k() as i64, policy.l() as i64);
    let obs = Obs {
        scans_m: Tensor::zeros([1, k, l], (Kind::Float, Device::Cpu)),
        pose: Tensor::zeros([1, 3], (Kind::Float, Device::Cpu)),
        motion: Tensor::zeros([1, 3], (Kind::Float, Device::Cpu)),
    };
    match policy.act_grid(&obs) {
        Ok((index, action)) => {
            out.add("acted");
            let _ = std::hint::black_box((index.size(), action.size()));
        }
        Err(e) => out.error("act", &e),
    }
    Ok(())
}

/// The checkpoint target.
pub static TARGETS: [Target; 1] = [Target {
    name: "checkpoint",
    about: "seg_nets::Checkpoint::read, expect_shape, Policy::from_checkpoint, act_grid; structure-aware \
            safetensors mutation; seeds: tiny checkpoints, models/best/checkpoint.json",
    kind: InputKind::Binary,
    hidden: false,
    max_len: 64 * 1024,
    seeds,
    dict,
    run,
    mutate: Some(mutate),
}];
