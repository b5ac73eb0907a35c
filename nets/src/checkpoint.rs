//! Checkpoints: one safetensors file with every network's weights, named
//! `<part>.<variable>` (e.g. `encoder.goal.weight`, `actor.0.bias`, `critic.w1`), and
//! its metadata as JSON in the safetensors header (`__metadata__["seg_checkpoint"]`).
//! A copy of the metadata is written beside it as `<stem>.json` for people and
//! scripts; loading reads the header only, so the `.safetensors` file is self-contained.

use crate::NetError;
use crate::actor::PolicyHead;
use crate::config::NetConfig;
use crate::normalise::Normaliser;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor, nn};

/// Format tag of [`CheckpointMeta::format`].
pub const CHECKPOINT_FORMAT: &str = "seg-checkpoint/2";
/// Key of the metadata JSON in the safetensors header.
pub const META_KEY: &str = "seg_checkpoint";

/// What a checkpoint is: everything needed to rebuild the networks and use them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// Training algorithm (`cql`, `sac`, `sac-n`, `bc`, `td3-bc`, `bc-pretrain`).
    pub algorithm: String,
    /// The policy head stored as part `actor`.
    pub policy: PolicyHead,
    /// Architecture sizes, `K`, `L` and the action grid.
    pub net: NetConfig,
    /// Members of the critic ensemble stored as part `critic` (0: none).
    pub critics: usize,
    /// Input normalisation.
    pub normaliser: Normaliser,
    /// Parts stored (`encoder`, `actor`, `critic`, `target_encoder`, ...).
    pub parts: Vec<String>,
    /// Gradient steps taken (both stages).
    pub steps: u64,
    /// The data set trained on (path and content hash), if any.
    pub dataset: Option<DatasetRef>,
    /// The source revision that trained it (`git describe --always --dirty`, or `unknown`).
    pub git_revision: String,
    /// The full training configuration (free-form JSON).
    pub config: serde_json::Value,
    /// How the policy's actions are executed on the grid (`seg-policy`'s default for
    /// this checkpoint; older checkpoints: `nearest`).
    #[serde(default)]
    pub executor: seg_world::Executor,
    /// How an ensemble's members' actions make the policy's action (older checkpoints
    /// and single policies: the mean; not written when it is the mean).
    #[serde(default, skip_serializing_if = "EnsembleCombine::is_mean")]
    pub combine: EnsembleCombine,
}

/// How a policy ensemble acts on its members' continuous actions `(accel, steer, gear)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnsembleCombine {
    /// The mean of every member's action, per dimension.
    #[default]
    Mean,
    /// The gear of the mean (the members' vote, weighted by their gear outputs); the
    /// acceleration, steering and gear then the mean over the members in that gear only,
    /// so that a member that would reverse does not pull a forward manoeuvre's
    /// acceleration and steering (the acceleration pushes in the gear's direction).
    GearVote,
}

impl EnsembleCombine {
    /// The default, [`EnsembleCombine::Mean`].
    pub fn is_mean(&self) -> bool {
        *self == Self::Mean
    }
}

impl std::str::FromStr for EnsembleCombine {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mean" => Ok(Self::Mean),
            "gear-vote" => Ok(Self::GearVote),
            other => Err(format!("unknown ensemble combination {other:?}: mean or gear-vote")),
        }
    }
}

/// The data set a checkpoint was trained on.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetRef {
    /// Path as given on the command line.
    pub path: String,
    /// Content hash (the data set's own, from its metadata, or of the file).
    pub hash: String,
}

fn bad(path: &Path, reason: impl Into<String>) -> NetError {
    NetError::BadCheckpoint { path: path.to_path_buf(), reason: reason.into() }
}

/// Writes the named parts and the metadata to `path` (atomically: a sibling temporary
/// file renamed into place), plus the JSON copy `<stem>.json`.
pub fn save(path: &Path, meta: &CheckpointMeta, parts: &[(&str, &nn::VarStore)]) -> Result<(), NetError> {
    let mut named: BTreeMap<String, Tensor> = BTreeMap::new();
    for (part, vs) in parts {
        for (name, t) in vs.variables() {
            named.insert(format!("{part}.{name}"), t);
        }
    }
    save_named(path, meta, &named)
}

/// Writes one checkpoint holding the policies (encoder and actor) of `members` as an
/// ensemble: member 0's as parts `encoder` and `actor`, member `k`'s as
/// [`crate::member_parts`]`(k)`; [`crate::Policy`] acts with them as `combine` says. At
/// least two policies in all (one ensemble alone may be given: to re-combine it). The members
/// must share the architecture, the policy head, the normaliser (fitted on the data
/// set, so the members of one data set share it) and the executor; the metadata is member 0's, with the parts, the summed steps and
/// the members' paths and configurations. Critics and targets are left out. A member
/// that is itself an ensemble brings all its members, in order (an ensemble of
/// ensembles is one flat ensemble: `models/best` and five more seeds make ten).
pub fn save_ensemble(
    path: &Path,
    members: &[Checkpoint],
    combine: EnsembleCombine,
) -> Result<CheckpointMeta, NetError> {
    let first = members.first().ok_or_else(|| bad(path, "an ensemble needs at least two policies, got none"))?;
    let policies: usize = members.iter().map(|m| crate::policy::ensemble_size(&m.meta)).sum();
    if policies < 2 {
        return Err(bad(path, format!("an ensemble needs at least two policies; {} holds one", first.path.display())));
    }
    for m in &members[1..] {
        let differs = [
            ("architecture", m.meta.net != first.meta.net),
            ("policy head", m.meta.policy != first.meta.policy),
            ("normaliser (trained on another data set?)", m.meta.normaliser != first.meta.normaliser),
            ("executor", m.meta.executor != first.meta.executor),
        ];
        if let Some((what, _)) = differs.iter().find(|(_, d)| *d) {
            return Err(NetError::Mismatch {
                path: m.path.clone(),
                what: (*what).to_owned(),
                expected: format!("that of {}", first.path.display()),
                found: "another".to_owned(),
            });
        }
    }
    let mut named: BTreeMap<String, Tensor> = BTreeMap::new();
    let mut parts = Vec::new();
    let (mut paths, mut configs) = (Vec::new(), Vec::new());
    let mut k = 0;
    for m in members {
        let inner = crate::policy::ensemble_size(&m.meta);
        // A nested ensemble's own list of members, where it has one.
        let nested_paths = m.meta.config.get("ensemble_of").and_then(|v| v.as_array()).filter(|v| v.len() == inner);
        let nested_configs =
            m.meta.config.get("member_configs").and_then(|v| v.as_array()).filter(|v| v.len() == inner);
        for j in 0..inner {
            let (src_enc, src_act) = crate::policy::member_parts(j);
            let (enc, act) = crate::policy::member_parts(k);
            for (src, dst) in [(src_enc, enc), (src_act, act)] {
                if !m.has_part(&src) {
                    return Err(NetError::MissingTensor {
                        path: m.path.clone(),
                        name: format!("{src}.* (part {src})"),
                    });
                }
                let prefix = format!("{src}.");
                for (name, t) in &m.tensors {
                    if let Some(rest) = name.strip_prefix(&prefix) {
                        named.insert(format!("{dst}.{rest}"), t.shallow_clone());
                    }
                }
                parts.push(dst);
            }
            paths.push(match nested_paths {
                Some(p) => {
                    serde_json::json!(format!("{} (member {j} of {})", p[j].as_str().unwrap_or("?"), m.path.display()))
                }
                None if inner > 1 => serde_json::json!(format!("member {j} of {}", m.path.display())),
                None => serde_json::json!(m.path.display().to_string()),
            });
            configs.push(match nested_configs {
                Some(c) => c[j].clone(),
                None if inner > 1 => serde_json::Value::Null,
                None => m.meta.config.clone(),
            });
            k += 1;
        }
    }
    let meta = CheckpointMeta {
        parts,
        steps: members.iter().map(|m| m.meta.steps).sum(),
        config: serde_json::json!({ "ensemble_of": paths, "member_configs": configs }),
        combine,
        ..first.meta.clone()
    };
    save_named(path, &meta, &named)?;
    Ok(meta)
}

/// Writes tensors by their full names (`<part>.<variable>`) and the metadata.
fn save_named(path: &Path, meta: &CheckpointMeta, tensors: &BTreeMap<String, Tensor>) -> Result<(), NetError> {
    let mut named: BTreeMap<String, (Vec<usize>, Vec<u8>)> = BTreeMap::new();
    for (name, t) in tensors {
        let t = t.detach().to_device(Device::Cpu).to_kind(Kind::Float).contiguous();
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        let values = Vec::<f32>::try_from(&t.reshape([-1]))?;
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        named.insert(name.clone(), (shape, bytes));
    }
    let json = serde_json::to_string(meta).map_err(|e| bad(path, format!("metadata: {e}")))?;
    let views = named
        .iter()
        .map(|(k, (shape, bytes))| {
            TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map(|v| (k.clone(), v))
                .map_err(|e| bad(path, e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| NetError::io(dir, e))?;
    }
    let info = HashMap::from([(META_KEY.to_owned(), json)]);
    safetensors::tensor::serialize_to_file(views, Some(info), path).map_err(|e| bad(path, format!("writing: {e}")))?;
    let pretty = serde_json::to_string_pretty(meta).map_err(|e| bad(path, format!("metadata: {e}")))?;
    let side = json_path(path);
    std::fs::write(&side, pretty + "\n").map_err(|e| NetError::io(side, e))?;
    Ok(())
}

/// The JSON copy of a checkpoint's metadata: `<stem>.json` beside it.
pub fn json_path(path: &Path) -> PathBuf {
    path.with_extension("json")
}

/// A loaded checkpoint: metadata and every tensor (CPU, f32).
#[derive(Debug)]
pub struct Checkpoint {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its metadata.
    pub meta: CheckpointMeta,
    tensors: HashMap<String, Tensor>,
}

impl Checkpoint {
    /// Reads a checkpoint file.
    pub fn read(path: &Path) -> Result<Self, NetError> {
        let bytes = std::fs::read(path).map_err(|e| NetError::io(path, e))?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(path, format!("safetensors: {e}")))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| bad(path, format!("safetensors: {e}")))?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(META_KEY))
            .ok_or_else(|| bad(path, format!("no `{META_KEY}` entry in the safetensors metadata")))?;
        // The format first: an older checkpoint's metadata need not parse as this one's.
        let raw: serde_json::Value = serde_json::from_str(json).map_err(|e| bad(path, format!("metadata: {e}")))?;
        let format = raw.get("format").and_then(serde_json::Value::as_str).unwrap_or("(none)");
        if format != CHECKPOINT_FORMAT {
            return Err(NetError::Mismatch {
                path: path.to_path_buf(),
                what: "format".into(),
                expected: CHECKPOINT_FORMAT.into(),
                found: format.to_owned(),
            });
        }
        let meta: CheckpointMeta = serde_json::from_value(raw).map_err(|e| bad(path, format!("metadata: {e}")))?;
        let mut tensors = HashMap::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(bad(path, format!("tensor {name} is {:?}, expected F32", view.dtype())));
            }
            let values: Vec<f32> =
                view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
            tensors.insert(name, Tensor::from_slice(&values).view(shape.as_slice()));
        }
        Ok(Self { path: path.to_path_buf(), meta, tensors })
    }

    /// Values stored in the tensors of `part` (`part.*`).
    pub fn part_values(&self, part: &str) -> u128 {
        let prefix = format!("{part}.");
        self.tensors.iter().filter(|(k, _)| k.starts_with(&prefix)).map(|(_, t)| t.numel() as u128).sum()
    }

    /// Fails with [`NetError::BadCheckpoint`] unless the encoder and actor tensors hold
    /// at least [`crate::NetConfig::min_policy_weights`] values: metadata that claims
    /// a larger architecture than the file holds is refused before any network is
    /// built (libtorch would allocate it in full first).
    pub fn check_policy_size(&self) -> Result<(), NetError> {
        let need = self.meta.net.min_policy_weights();
        let have = self.part_values("encoder") + self.part_values("actor");
        if have < need {
            return Err(bad(
                &self.path,
                format!(
                    "its metadata describes networks of at least {need} weights, but its encoder and actor \
                     tensors hold {have} values"
                ),
            ));
        }
        Ok(())
    }

    /// Whether the checkpoint stores `part`.
    pub fn has_part(&self, part: &str) -> bool {
        self.meta.parts.iter().any(|p| p == part)
    }

    /// Copies part `part` of the checkpoint into `vs`. Every variable of `vs` must be in
    /// the file with the same shape, and the file's part must have no extra tensors:
    /// anything else is an architecture mismatch, reported with the tensor's name.
    pub fn load_part(&self, part: &str, vs: &mut nn::VarStore) -> Result<(), NetError> {
        if !self.has_part(part) {
            return Err(NetError::MissingTensor { path: self.path.clone(), name: format!("{part}.* (part {part})") });
        }
        let vars = vs.variables();
        let prefix = format!("{part}.");
        for name in self.tensors.keys().filter_map(|k| k.strip_prefix(&prefix)) {
            if !vars.contains_key(name) {
                return Err(NetError::Mismatch {
                    path: self.path.clone(),
                    what: format!("part {part}"),
                    expected: "the configured architecture".into(),
                    found: format!("an extra tensor {prefix}{name}"),
                });
            }
        }
        tch::no_grad(|| -> Result<(), NetError> {
            for (name, mut var) in vars {
                let full = format!("{prefix}{name}");
                let src = self
                    .tensors
                    .get(&full)
                    .ok_or_else(|| NetError::MissingTensor { path: self.path.clone(), name: full.clone() })?;
                if src.size() != var.size() {
                    return Err(NetError::Mismatch {
                        path: self.path.clone(),
                        what: format!("tensor {full} shape"),
                        expected: format!("{:?}", var.size()),
                        found: format!("{:?}", src.size()),
                    });
                }
                var.f_copy_(&src.to_device(var.device()))?;
            }
            Ok(())
        })
    }
}

/// Fails with [`NetError::Mismatch`] unless the checkpoint's `K` and `L` are the
/// caller's (a policy fed with other scans would silently misbehave).
pub fn expect_shape(meta: &CheckpointMeta, path: &Path, k: usize, l: usize) -> Result<(), NetError> {
    let mismatch = |what: &str, expected: usize, found: usize| NetError::Mismatch {
        path: path.to_path_buf(),
        what: what.to_owned(),
        expected: expected.to_string(),
        found: found.to_string(),
    };
    if meta.net.k != k {
        return Err(mismatch("K (scans per state)", k, meta.net.k));
    }
    if meta.net.l != l {
        return Err(mismatch("L (beams per scan)", l, meta.net.l));
    }
    if meta.normaliser.beams() != l {
        return Err(mismatch("normaliser beam count", l, meta.normaliser.beams()));
    }
    // The per-beam standard deviations too (fuzzed: 5 of them beside 8 means panicked
    // in the first normalisation).
    if meta.normaliser.scan_std_m.len() != l {
        return Err(mismatch("normaliser scan standard deviations", l, meta.normaliser.scan_std_m.len()));
    }
    Ok(())
}
