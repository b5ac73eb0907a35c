//! The offline data set in memory, and its file format: the contract between the data
//! set builder (`seg-train dataset`, module `dataset`) and the trainer.
//!
//! One safetensors file. `F` frames (each scan stored once), `N` transitions:
//!
//! | tensor | dtype | shape | meaning |
//! |---|---|---|---|
//! | `frames` | f32 | `[F, L]` | lidar scans, metres |
//! | `obs_idx` | i64 | `[N, K]` | frame indices of `s_t`'s scan stack, oldest first |
//! | `next_obs_idx` | i64 | `[N, K]` | the same for `s_t+1` |
//! | `pose`, `next_pose` | f32 | `[N, 3]` | target slot in the EV frame `(dx m, dy m, dyaw rad)` |
//! | `motion`, `next_motion` | f32 | `[N, 2]` | `(v m/s, dv/dt m/s^2)` |
//! | `action` | f32 | `[N, 3]` | the executed grid action `a_t` |
//! | `action_index` | i64 | `[N]` | its grid index (`seg_world::ActionGrid` layout) |
//! | `expert_action` | f32 | `[N, 3]` | the expert's grid action `a*_t` |
//! | `expert_proposal` | f32 | `[N, 3]` | the expert's continuous proposal `a~_t` (LQR), in `[-1, 1]` |
//! | `reward` | f32 | `[N]` | `r_t` (DESIGN.md §7) |
//! | `done` | f32 | `[N]` | 1 when `s_t+1` is terminal by parking or collision; 0 on timeout or otherwise |
//! | `episode` | i64 | `[N]` | episode number |
//! | `task_type` | u8 or i64 | `[N]` | 0, 1, 2 for task types i, ii, iii |
//!
//! The header's `__metadata__` holds `{"seg_dataset": <DatasetMeta as JSON>}`.
//! [`write`] writes this layout from plain vectors, [`Dataset::load`] reads it back
//! into tensors and checks every shape, dtype and index.

use crate::config::SamplingConfig;
use rand::Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use seg_nets::{MOTION_DIM, Obs};
use seg_world::{ActionGrid, RewardConfig};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

/// Format tag of [`DatasetMeta::format`].
pub const DATASET_FORMAT: &str = "seg-dataset/3";
/// Key of the metadata JSON in the safetensors header.
pub const META_KEY: &str = "seg_dataset";

/// Errors reading or writing a data set file.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading or writing the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file or the arrays break the format.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong (names the tensor or field).
        reason: String,
    },
    /// A libtorch error.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// Summary statistics of the rewards.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardStats {
    /// Mean reward per transition.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Smallest reward.
    pub min: f64,
    /// Largest reward.
    pub max: f64,
    /// Mean of each term (`goal`, `progress`, `collision`, `unsafe`), when known.
    pub term_means: BTreeMap<String, f64>,
}

/// One source recording.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceFile {
    /// Path as given to the builder.
    pub path: String,
    /// Size in bytes.
    pub bytes: u64,
    /// Content hash (`sha256:<hex>`).
    pub hash: String,
}

/// The data set's JSON summary (in the safetensors header).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetMeta {
    /// [`DATASET_FORMAT`].
    pub format: String,
    /// Scans per state.
    pub k: usize,
    /// Whether each state's older scans are redrawn from its own lidar pose (the
    /// builder's `motion_compensate`; absent in older files: false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub motion_compensate: bool,
    /// Beams per scan.
    pub l: usize,
    /// Lidar maximum range, metres (a beam with no hit reads this).
    pub range_max_m: f32,
    /// Control period, seconds.
    pub dt_s: f64,
    /// The action grid of `action`, `action_index`, `expert_action`.
    pub action_grid: ActionGrid,
    /// Reward constants the rewards were computed with.
    pub reward: RewardConfig,
    /// Number of episodes.
    pub episodes: usize,
    /// Number of transitions `N`.
    pub transitions: usize,
    /// Number of frames `F`.
    pub frames: usize,
    /// Episodes per task type (`i`, `ii`, `iii`).
    #[serde(default)]
    pub episodes_per_task_type: BTreeMap<String, usize>,
    /// Transitions per task type.
    #[serde(default)]
    pub transitions_per_task_type: BTreeMap<String, usize>,
    /// Episodes per outcome (`success`, `target_failure`, `collision`, `timeout`, ...).
    #[serde(default)]
    pub outcomes: BTreeMap<String, usize>,
    /// Reward statistics.
    #[serde(default)]
    pub reward_stats: RewardStats,
    /// The recordings it was built from.
    #[serde(default)]
    pub sources: Vec<SourceFile>,
    /// Hash identifying the content (the builder's choice, e.g. over sources and config).
    #[serde(default)]
    pub hash: String,
}

/// The data set as plain vectors (row-major), what a builder fills in and [`write`]s.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DatasetArrays {
    /// `[F, L]`.
    pub frames: Vec<f32>,
    /// `[N, K]`.
    pub obs_idx: Vec<i64>,
    /// `[N, K]`.
    pub next_obs_idx: Vec<i64>,
    /// `[N, 3]`.
    pub pose: Vec<f32>,
    /// `[N, 3]`.
    pub next_pose: Vec<f32>,
    /// `[N, 2]`.
    pub motion: Vec<f32>,
    /// `[N, 2]`.
    pub next_motion: Vec<f32>,
    /// `[N, 3]`.
    pub action: Vec<f32>,
    /// `[N]`.
    pub action_index: Vec<i64>,
    /// `[N, 3]`.
    pub expert_action: Vec<f32>,
    /// `[N, 3]`.
    pub expert_proposal: Vec<f32>,
    /// `[N]`.
    pub reward: Vec<f32>,
    /// `[N]`.
    pub done: Vec<f32>,
    /// `[N]`.
    pub episode: Vec<i64>,
    /// `[N]`, 0 / 1 / 2.
    pub task_type: Vec<u8>,
}

fn fmt_err(path: &Path, reason: impl Into<String>) -> DataError {
    DataError::Format { path: path.to_path_buf(), reason: reason.into() }
}

/// Writes a data set file (atomically). Checks every length against `meta` first.
pub fn write(path: &Path, meta: &DatasetMeta, a: &DatasetArrays) -> Result<(), DataError> {
    let (n, f, k, l) = (meta.transitions, meta.frames, meta.k, meta.l);
    let f32s: [(&str, &Vec<f32>, Vec<usize>); 10] = [
        ("frames", &a.frames, vec![f, l]),
        ("pose", &a.pose, vec![n, 3]),
        ("next_pose", &a.next_pose, vec![n, 3]),
        ("motion", &a.motion, vec![n, MOTION_DIM]),
        ("next_motion", &a.next_motion, vec![n, MOTION_DIM]),
        ("action", &a.action, vec![n, 3]),
        ("expert_action", &a.expert_action, vec![n, 3]),
        ("expert_proposal", &a.expert_proposal, vec![n, 3]),
        ("reward", &a.reward, vec![n]),
        ("done", &a.done, vec![n]),
    ];
    let i64s: [(&str, &Vec<i64>, Vec<usize>); 4] = [
        ("obs_idx", &a.obs_idx, vec![n, k]),
        ("next_obs_idx", &a.next_obs_idx, vec![n, k]),
        ("action_index", &a.action_index, vec![n]),
        ("episode", &a.episode, vec![n]),
    ];
    let mut bufs: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    let check = |name: &str, len: usize, shape: &[usize]| {
        let want: usize = shape.iter().product();
        if len == want {
            Ok(())
        } else {
            Err(fmt_err(path, format!("{name} has {len} values, expected {shape:?} = {want}")))
        }
    };
    for (name, v, shape) in f32s {
        check(name, v.len(), &shape)?;
        bufs.push((name.to_owned(), Dtype::F32, shape, v.iter().flat_map(|x| x.to_le_bytes()).collect()));
    }
    for (name, v, shape) in i64s {
        check(name, v.len(), &shape)?;
        bufs.push((name.to_owned(), Dtype::I64, shape, v.iter().flat_map(|x| x.to_le_bytes()).collect()));
    }
    check("task_type", a.task_type.len(), &[n])?;
    bufs.push(("task_type".to_owned(), Dtype::U8, vec![n], a.task_type.clone()));
    let json = serde_json::to_string(meta).map_err(|e| fmt_err(path, format!("metadata: {e}")))?;
    let views = bufs
        .iter()
        .map(|(name, dt, shape, b)| {
            TensorView::new(*dt, shape.clone(), b).map(|v| (name.clone(), v)).map_err(|e| fmt_err(path, e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::Io { path: dir.to_path_buf(), source: e })?;
    }
    safetensors::tensor::serialize_to_file(views, Some(HashMap::from([(META_KEY.to_owned(), json)])), path)
        .map_err(|e| fmt_err(path, format!("writing: {e}")))
}

/// A batch of transitions: its observations (the scan stacks gathered from the frames)
/// or a frozen encoder's states of them, and the rest of each transition.
#[derive(Debug)]
pub struct Batch {
    /// `s_t` and `s_t+1`.
    pub inputs: Inputs,
    /// Executed grid action, `[B, 3]`.
    pub action: Tensor,
    /// Its grid index, `[B]` i64.
    pub action_index: Tensor,
    /// Expert grid action `a*`, `[B, 3]`.
    pub expert_action: Tensor,
    /// Expert continuous proposal `a~`, `[B, 3]`.
    pub expert_proposal: Tensor,
    /// `[B]`.
    pub reward: Tensor,
    /// `[B]`, 1 on terminal transitions.
    pub done: Tensor,
}

/// A batch's `s_t` and `s_t+1`, in one of two forms.
#[derive(Debug)]
pub enum Inputs {
    /// As recorded: scan stacks, target poses, motions ([`Dataset::batch`]).
    Observations {
        /// `s_t`.
        obs: Obs,
        /// `s_t+1`.
        next_obs: Obs,
    },
    /// As a frozen encoder's heads' inputs, computed in advance ([`crate::StateCache`]):
    /// no scans are gathered for such a batch.
    States(States),
}

impl Batch {
    /// `s_t` as an observation (`None` for a batch of cached states).
    pub fn obs(&self) -> Option<&Obs> {
        match &self.inputs {
            Inputs::Observations { obs, .. } => Some(obs),
            Inputs::States(_) => None,
        }
    }

    /// `s_t+1` as an observation (`None` for a batch of cached states).
    pub fn next_obs(&self) -> Option<&Obs> {
        match &self.inputs {
            Inputs::Observations { next_obs, .. } => Some(next_obs),
            Inputs::States(_) => None,
        }
    }
}

/// The heads' inputs `s = [z, m, near-field pose]` of a batch's two observations.
#[derive(Debug)]
pub struct States {
    /// Of `s_t`, `[B, S]`.
    pub s: Tensor,
    /// Of `s_t+1`, `[B, S]`.
    pub s2: Tensor,
}

/// A data set in memory, as tensors on one device.
#[derive(Debug)]
pub struct Dataset {
    /// The file it came from.
    pub path: PathBuf,
    /// Its summary.
    pub meta: DatasetMeta,
    /// `sha256:<hex>` of the file's bytes.
    pub file_hash: String,
    /// `[F, L]` f32.
    pub frames: Tensor,
    /// `[N, K]` i64.
    pub obs_idx: Tensor,
    /// `[N, K]` i64.
    pub next_obs_idx: Tensor,
    /// `[N, 3]`.
    pub pose: Tensor,
    /// `[N, 3]`.
    pub next_pose: Tensor,
    /// `[N, 2]`.
    pub motion: Tensor,
    /// `[N, 2]`.
    pub next_motion: Tensor,
    /// `[N, 3]`.
    pub action: Tensor,
    /// `[N]` i64.
    pub action_index: Tensor,
    /// `[N, 3]`.
    pub expert_action: Tensor,
    /// `[N, 3]`.
    pub expert_proposal: Tensor,
    /// `[N]`.
    pub reward: Tensor,
    /// `[N]`.
    pub done: Tensor,
    /// `[N]` i64.
    pub episode: Tensor,
    /// `[N]` i64 (0, 1, 2).
    pub task_type: Tensor,
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    format!("sha256:{}", crate::dataset::read::hex(&sha2::Sha256::digest(bytes)))
}

fn tensor_of(path: &Path, st: &SafeTensors<'_>, name: &str, shape: &[usize]) -> Result<Tensor, DataError> {
    let view = st.tensor(name).map_err(|_| fmt_err(path, format!("missing tensor `{name}`")))?;
    if view.shape() != shape {
        return Err(fmt_err(path, format!("tensor `{name}` has shape {:?}, expected {shape:?}", view.shape())));
    }
    let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    let data = view.data();
    let t = match view.dtype() {
        Dtype::F32 => {
            let v: Vec<f32> = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            Tensor::from_slice(&v)
        }
        Dtype::I64 => {
            let v: Vec<i64> = data
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect();
            Tensor::from_slice(&v)
        }
        Dtype::U8 => Tensor::from_slice(data).to_kind(Kind::Int64),
        other => return Err(fmt_err(path, format!("tensor `{name}` has dtype {other:?}"))),
    };
    Ok(t.view(dims.as_slice()))
}

impl Dataset {
    /// Reads and checks a data set file (CPU tensors).
    pub fn load(path: &Path) -> Result<Self, DataError> {
        let bytes = std::fs::read(path).map_err(|e| DataError::Io { path: path.to_path_buf(), source: e })?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| fmt_err(path, format!("not a safetensors file: {e}")))?;
        let (_, header) =
            SafeTensors::read_metadata(&bytes).map_err(|e| fmt_err(path, format!("not a safetensors file: {e}")))?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(META_KEY))
            .ok_or_else(|| fmt_err(path, format!("no `{META_KEY}` entry in the safetensors metadata")))?;
        let meta: DatasetMeta = serde_json::from_str(json).map_err(|e| fmt_err(path, format!("metadata: {e}")))?;
        if meta.format != DATASET_FORMAT {
            return Err(fmt_err(path, format!("format is {:?}, expected {DATASET_FORMAT:?}", meta.format)));
        }
        let (n, f, k, l) = (meta.transitions, meta.frames, meta.k, meta.l);
        let t = |name: &str, shape: &[usize]| tensor_of(path, &st, name, shape);
        let float = |name: &str, shape: &[usize]| -> Result<Tensor, DataError> {
            let x = t(name, shape)?;
            if x.kind() == Kind::Float { Ok(x) } else { Err(fmt_err(path, format!("tensor `{name}` must be f32"))) }
        };
        let long = |name: &str, shape: &[usize]| -> Result<Tensor, DataError> {
            let x = t(name, shape)?;
            if x.kind() == Kind::Int64 { Ok(x) } else { Err(fmt_err(path, format!("tensor `{name}` must be i64"))) }
        };
        let ds = Self {
            path: path.to_path_buf(),
            file_hash: sha256_hex(&bytes),
            frames: float("frames", &[f, l])?,
            obs_idx: long("obs_idx", &[n, k])?,
            next_obs_idx: long("next_obs_idx", &[n, k])?,
            pose: float("pose", &[n, 3])?,
            next_pose: float("next_pose", &[n, 3])?,
            motion: float("motion", &[n, MOTION_DIM])?,
            next_motion: float("next_motion", &[n, MOTION_DIM])?,
            action: float("action", &[n, 3])?,
            action_index: long("action_index", &[n])?,
            expert_action: float("expert_action", &[n, 3])?,
            expert_proposal: float("expert_proposal", &[n, 3])?,
            reward: float("reward", &[n])?,
            done: float("done", &[n])?,
            episode: long("episode", &[n])?,
            task_type: t("task_type", &[n])?,
            meta,
        };
        ds.validate()?;
        Ok(ds)
    }

    /// A data set from in-memory arrays (the same checks as [`Self::load`]); `label`
    /// stands in for the path in errors.
    pub fn from_arrays(label: &Path, meta: DatasetMeta, a: &DatasetArrays) -> Result<Self, DataError> {
        let (n, f, k, l) = (meta.transitions as i64, meta.frames as i64, meta.k as i64, meta.l as i64);
        let check = |name: &str, len: usize, shape: &[i64]| -> Result<(), DataError> {
            let want: i64 = shape.iter().product();
            if len as i64 == want {
                Ok(())
            } else {
                Err(fmt_err(label, format!("{name} has {len} values, expected {shape:?}")))
            }
        };
        let ft = |name: &str, v: &[f32], shape: &[i64]| -> Result<Tensor, DataError> {
            check(name, v.len(), shape)?;
            Ok(Tensor::from_slice(v).view(shape))
        };
        let it = |name: &str, v: &[i64], shape: &[i64]| -> Result<Tensor, DataError> {
            check(name, v.len(), shape)?;
            Ok(Tensor::from_slice(v).view(shape))
        };
        check("task_type", a.task_type.len(), &[n])?;
        let ds = Self {
            path: label.to_path_buf(),
            file_hash: String::new(),
            frames: ft("frames", &a.frames, &[f, l])?,
            obs_idx: it("obs_idx", &a.obs_idx, &[n, k])?,
            next_obs_idx: it("next_obs_idx", &a.next_obs_idx, &[n, k])?,
            pose: ft("pose", &a.pose, &[n, 3])?,
            next_pose: ft("next_pose", &a.next_pose, &[n, 3])?,
            motion: ft("motion", &a.motion, &[n, MOTION_DIM as i64])?,
            next_motion: ft("next_motion", &a.next_motion, &[n, MOTION_DIM as i64])?,
            action: ft("action", &a.action, &[n, 3])?,
            action_index: it("action_index", &a.action_index, &[n])?,
            expert_action: ft("expert_action", &a.expert_action, &[n, 3])?,
            expert_proposal: ft("expert_proposal", &a.expert_proposal, &[n, 3])?,
            reward: ft("reward", &a.reward, &[n])?,
            done: ft("done", &a.done, &[n])?,
            episode: it("episode", &a.episode, &[n])?,
            task_type: Tensor::from_slice(&a.task_type).to_kind(Kind::Int64),
            meta,
        };
        ds.validate()?;
        Ok(ds)
    }

    /// Checks value ranges: frame indices inside `[0, F)`, grid indices inside the grid,
    /// `done` in {0, 1}, nothing NaN.
    pub fn validate(&self) -> Result<(), DataError> {
        let p = &self.path;
        if self.meta.transitions == 0 {
            return Err(fmt_err(p, "the data set has no transitions"));
        }
        let f = self.meta.frames as i64;
        for (name, idx) in [("obs_idx", &self.obs_idx), ("next_obs_idx", &self.next_obs_idx)] {
            let (lo, hi) = (i64::try_from(idx.min())?, i64::try_from(idx.max())?);
            if lo < 0 || hi >= f {
                return Err(fmt_err(p, format!("{name} holds frame indices {lo}..={hi}, outside 0..{f}")));
            }
        }
        let g = self.meta.action_grid.len() as i64;
        let (lo, hi) = (i64::try_from(self.action_index.min())?, i64::try_from(self.action_index.max())?);
        if lo < 0 || hi >= g {
            return Err(fmt_err(p, format!("action_index holds {lo}..={hi}, outside the grid 0..{g}")));
        }
        let binary = i64::try_from(self.done.eq(0.0).logical_or(&self.done.eq(1.0)).logical_not().sum(Kind::Int64))?;
        if binary != 0 {
            return Err(fmt_err(p, format!("done holds {binary} values other than 0 and 1")));
        }
        for (name, x) in [
            ("frames", &self.frames),
            ("pose", &self.pose),
            ("next_pose", &self.next_pose),
            ("motion", &self.motion),
            ("next_motion", &self.next_motion),
            ("action", &self.action),
            ("expert_action", &self.expert_action),
            ("expert_proposal", &self.expert_proposal),
            ("reward", &self.reward),
        ] {
            let bad = i64::try_from(x.isfinite().logical_not().sum(Kind::Int64))?;
            if bad != 0 {
                return Err(fmt_err(p, format!("{name} holds {bad} non-finite values")));
            }
        }
        Ok(())
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.meta.transitions
    }

    /// True when there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.meta.transitions == 0
    }

    /// Moves every tensor to `device`.
    pub fn to_device(self, device: Device) -> Self {
        let d = |t: Tensor| t.to_device(device);
        Self {
            frames: d(self.frames),
            obs_idx: d(self.obs_idx),
            next_obs_idx: d(self.next_obs_idx),
            pose: d(self.pose),
            next_pose: d(self.next_pose),
            motion: d(self.motion),
            next_motion: d(self.next_motion),
            action: d(self.action),
            action_index: d(self.action_index),
            expert_action: d(self.expert_action),
            expert_proposal: d(self.expert_proposal),
            reward: d(self.reward),
            done: d(self.done),
            episode: d(self.episode),
            task_type: d(self.task_type),
            ..self
        }
    }

    /// The scan stacks of frame-index rows `idx` `[B, K]` -> `[B, K, L]`.
    pub fn stacks(&self, idx: &Tensor) -> Tensor {
        let (b, k) = (idx.size()[0], idx.size()[1]);
        self.frames.index_select(0, &idx.reshape([-1])).view([b, k, self.meta.l as i64])
    }

    /// The transitions of rows `idx` (`[B]` i64 on the data set's device).
    pub fn batch(&self, idx: &Tensor) -> Batch {
        let (obs, next_obs) = self.observations(idx);
        self.batch_of(idx, Inputs::Observations { obs, next_obs })
    }

    /// `s_t` and `s_t+1` of rows `idx`.
    pub fn observations(&self, idx: &Tensor) -> (Obs, Obs) {
        let sel = |t: &Tensor| t.index_select(0, idx);
        (
            Obs { scans_m: self.stacks(&sel(&self.obs_idx)), pose: sel(&self.pose), motion: sel(&self.motion) },
            Obs {
                scans_m: self.stacks(&sel(&self.next_obs_idx)),
                pose: sel(&self.next_pose),
                motion: sel(&self.next_motion),
            },
        )
    }

    /// The transitions of rows `idx` with `inputs` as their `s_t`, `s_t+1`.
    pub fn batch_of(&self, idx: &Tensor, inputs: Inputs) -> Batch {
        let sel = |t: &Tensor| t.index_select(0, idx);
        Batch {
            inputs,
            action: sel(&self.action),
            action_index: sel(&self.action_index),
            expert_action: sel(&self.expert_action),
            expert_proposal: sel(&self.expert_proposal),
            reward: sel(&self.reward),
            done: sel(&self.done),
        }
    }

    /// `batch` transitions drawn uniformly with replacement.
    pub fn sample_batch<R: Rng>(&self, rng: &mut R, batch: usize) -> Batch {
        self.sample_with(&Sampler::uniform(), rng, batch)
    }

    /// `batch` transitions drawn with replacement by `sampler`.
    pub fn sample_with<R: Rng>(&self, sampler: &Sampler, rng: &mut R, batch: usize) -> Batch {
        self.batch(&self.sample_indices(sampler, rng, batch))
    }

    /// The rows `sample_with` draws (the same random numbers), `[batch]` i64 on the
    /// data set's device.
    pub fn sample_indices<R: Rng>(&self, sampler: &Sampler, rng: &mut R, batch: usize) -> Tensor {
        let idx = sampler.indices(rng, self.len(), batch);
        Tensor::from_slice(&idx).to_device(self.frames.device())
    }

    /// The sampler of `cfg` for this data set.
    pub fn sampler(&self, cfg: &SamplingConfig) -> Result<Sampler, DataError> {
        let near = cfg.near_target_m > 0.0 && cfg.near_target_weight != 1.0;
        let cusp = cfg.cusp_episode_weight != 1.0;
        let hold = cfg.hold_weight != 1.0;
        let release = cfg.release_weight > 0.0 && cfg.still_run_cap_ticks > 0;
        if cfg.still_run_cap_ticks == 0 && cfg.setoff_share <= 0.0 && !near && !cusp && !hold && !release {
            return Ok(Sampler::uniform());
        }
        let v = Vec::<f32>::try_from(self.motion.select(1, 0).to_device(Device::Cpu))
            .map_err(|e| fmt_err(&self.path, format!("reading speeds: {e}")))?;
        let ep = Vec::<i64>::try_from(self.episode.to_device(Device::Cpu))
            .map_err(|e| fmt_err(&self.path, format!("reading episodes: {e}")))?;
        let a1 = Vec::<f32>::try_from(self.expert_action.select(1, 0).to_device(Device::Cpu))
            .map_err(|e| fmt_err(&self.path, format!("reading expert actions: {e}")))?;
        let still = cfg.still_speed_mps as f32;
        let mut w = still_run_weights(&v, &ep, still, cfg.still_run_cap_ticks);
        if release {
            let (n_runs, n_rel) =
                weight_releases(&mut w, &v, &ep, &a1, still, cfg.still_run_cap_ticks, cfg.release_weight);
            tracing::info!(
                "sampling: {n_rel} set-off states end {n_runs} standstill runs longer than {} ticks, \
                 weighted {} each",
                cfg.still_run_cap_ticks,
                cfg.release_weight
            );
        }
        balance_setoff(&mut w, &v, &a1, still, cfg.setoff_share);
        // The poses (`[dx, dy, dyaw]` rows), read once for the weights that need them.
        let pose = if near || hold {
            Vec::<f32>::try_from(self.pose.reshape([-1]).to_device(Device::Cpu))
                .map_err(|e| fmt_err(&self.path, format!("reading poses: {e}")))?
        } else {
            Vec::new()
        };
        if near {
            let n_near = weight_near_target(&mut w, &pose, cfg.near_target_m, cfg.near_target_weight);
            tracing::info!(
                "sampling: {:.1} % of the transitions are within {} m of the target, weighted x{}",
                100.0 * n_near as f64 / w.len().max(1) as f64,
                cfg.near_target_m,
                cfg.near_target_weight
            );
        }
        if cusp {
            let gear = Vec::<f32>::try_from(self.expert_proposal.select(1, 2).to_device(Device::Cpu))
                .map_err(|e| fmt_err(&self.path, format!("reading expert proposals: {e}")))?;
            let (n_ep, n_tr) = weight_cusp_episodes(&mut w, &ep, &gear, cfg.cusp_episode_weight);
            tracing::info!(
                "sampling: {n_ep} episodes ({:.1} % of the transitions) switch gear, weighted x{}",
                100.0 * n_tr as f64 / w.len().max(1) as f64,
                cfg.cusp_episode_weight
            );
        }
        if hold {
            let h = HoldSpec { still, far_m: cfg.hold_far_m, lead_ticks: cfg.hold_lead_ticks, weight: cfg.hold_weight };
            let (n_stops, n_tr) = weight_holds(&mut w, &v, &ep, &pose, &h);
            tracing::info!(
                "sampling: {n_stops} stops begin more than {} m from the target after the car moved \
                 ({:.2} % of the transitions with their {} ticks before), weighted x{}",
                cfg.hold_far_m,
                100.0 * n_tr as f64 / w.len().max(1) as f64,
                cfg.hold_lead_ticks,
                cfg.hold_weight
            );
        }
        let n_still = v.iter().filter(|x| x.abs() < still).count();
        let (w_still, w_go) = standstill_weight(&w, &v, &a1, still);
        let total: f64 = w.iter().sum();
        tracing::info!(
            "sampling: standstill (|v| < {} m/s) is {:.1} % of the data, {:.1} % of the draws \
             (runs capped at {} ticks; set-off ticks {:.1} % of the standstill draws)",
            cfg.still_speed_mps,
            100.0 * n_still as f64 / v.len().max(1) as f64,
            100.0 * w_still / total.max(f64::MIN_POSITIVE),
            cfg.still_run_cap_ticks,
            100.0 * w_go / w_still.max(f64::MIN_POSITIVE)
        );
        Ok(Sampler::weighted(&w))
    }

    /// Consecutive-scan differences of up to `max_rows` states (for normalisation).
    pub fn diff_sample(&self, max_rows: i64) -> Tensor {
        let n = self.len() as i64;
        let step = (n / max_rows.max(1)).max(1);
        let rows = Tensor::arange_start_step(0, n, step, (Kind::Int64, self.frames.device()));
        let stacks = self.stacks(&self.obs_idx.index_select(0, &rows));
        let k = stacks.size()[1];
        stacks.narrow(1, 1, k - 1) - stacks.narrow(1, 0, k - 1)
    }
}

/// Sampling weight per transition (rows in episode order): 1, except inside a run of
/// more than `cap` consecutive standstill states (`|v| < still`) of one episode, whose
/// transitions get `cap / run length` each (see [`SamplingConfig`]).
pub fn still_run_weights(speed: &[f32], episode: &[i64], still: f32, cap: usize) -> Vec<f64> {
    let mut w = vec![1.0; speed.len()];
    for (i, j) in standstill_runs(speed, episode, still) {
        let len = j - i;
        if cap > 0 && len > cap {
            w[i..j].fill(cap as f64 / len as f64);
        }
    }
    w
}

/// Gives the release of every standstill run longer than `cap` that the car leaves
/// within its episode (the run's last states whose expert action sets off, `expert_a1 >
/// 0`, up to its end) the weight `weight` instead of the run's share (see
/// [`SamplingConfig::release_weight`]); returns `(runs released, states weighted)`. A
/// run the episode ends in (the final stop, a timeout) has no release.
pub fn weight_releases(
    w: &mut [f64],
    speed: &[f32],
    episode: &[i64],
    expert_a1: &[f32],
    still: f32,
    cap: usize,
    weight: f64,
) -> (usize, usize) {
    let (mut n_runs, mut n_states) = (0, 0);
    for (i, j) in standstill_runs(speed, episode, still) {
        let left = j < speed.len() && episode[j] == episode[i];
        if cap == 0 || j - i <= cap || !left {
            continue;
        }
        let mut k = j;
        while k > i && expert_a1[k - 1] > 0.0 {
            k -= 1;
        }
        if k < j {
            w[k..j].fill(weight);
            n_runs += 1;
            n_states += j - k;
        }
    }
    (n_runs, n_states)
}

/// The standstill runs (rows in episode order): the maximal ranges `i..j` of one
/// episode's consecutive states with `|v| < still`.
fn standstill_runs<'a>(speed: &'a [f32], episode: &'a [i64], still: f32) -> impl Iterator<Item = (usize, usize)> + 'a {
    let mut i = 0;
    std::iter::from_fn(move || {
        while i < speed.len() && speed[i].abs() >= still {
            i += 1;
        }
        if i == speed.len() {
            return None;
        }
        let start = i;
        while i < speed.len() && episode[i] == episode[start] && speed[i].abs() < still {
            i += 1;
        }
        Some((start, i))
    })
}

/// Scales the weights of the standstill states (`|v| < still`) whose expert action sets
/// off (`a*_1 > 0`) so that they make at least `share` of the standstill weight (no
/// change when they already do, when there are none, or when `share <= 0`).
pub fn balance_setoff(w: &mut [f64], speed: &[f32], expert_a1: &[f32], still: f32, share: f64) {
    if share <= 0.0 {
        return;
    }
    let share = share.min(0.999);
    let (all, go) = standstill_weight(w, speed, expert_a1, still);
    if go <= 0.0 || go / all >= share {
        return;
    }
    let f = share * (all - go) / ((1.0 - share) * go);
    for i in 0..w.len() {
        if speed[i].abs() < still && expert_a1[i] > 0.0 {
            w[i] *= f;
        }
    }
}

/// `(weight of the standstill states, weight of those whose expert action sets off)`.
fn standstill_weight(w: &[f64], speed: &[f32], expert_a1: &[f32], still: f32) -> (f64, f64) {
    let (mut all, mut go) = (0.0, 0.0);
    for ((x, v), a1) in w.iter().zip(speed).zip(expert_a1) {
        if v.abs() < still {
            all += x;
            if *a1 > 0.0 {
                go += x;
            }
        }
    }
    (all, go)
}

/// Multiplies by `weight` the weights of the transitions whose target lies within
/// `radius_m` (`pose` rows `(dx, dy, dyaw)`, the target in the EV frame); returns how
/// many (see [`SamplingConfig::near_target_m`]).
pub fn weight_near_target(w: &mut [f64], pose: &[f32], radius_m: f64, weight: f64) -> usize {
    let r2 = radius_m * radius_m;
    let mut n = 0;
    for (wi, p) in w.iter_mut().zip(pose.chunks_exact(3)) {
        if f64::from(p[0]).powi(2) + f64::from(p[1]).powi(2) < r2 {
            *wi *= weight;
            n += 1;
        }
    }
    n
}

/// Multiplies by `weight` the weights of every transition of the episodes (`episode`,
/// rows in episode order) whose expert gear `gear` (the proposal's `a3`: `>= 0`
/// forward) changes within the episode; returns `(episodes, transitions)` weighted
/// (see [`SamplingConfig::cusp_episode_weight`]).
pub fn weight_cusp_episodes(w: &mut [f64], episode: &[i64], gear: &[f32], weight: f64) -> (usize, usize) {
    let (mut n_ep, mut n_tr) = (0, 0);
    let mut i = 0;
    while i < episode.len() {
        let mut j = i;
        while j < episode.len() && episode[j] == episode[i] {
            j += 1;
        }
        let forward = gear[i] >= 0.0;
        if gear[i..j].iter().any(|g| (*g >= 0.0) != forward) {
            w[i..j].iter_mut().for_each(|x| *x *= weight);
            n_ep += 1;
            n_tr += j - i;
        }
        i = j;
    }
    (n_ep, n_tr)
}

/// What [`weight_holds`] counts as a hold, and its weight.
#[derive(Clone, Copy, Debug)]
pub struct HoldSpec {
    /// Speed below which a state counts as standing, m/s.
    pub still: f32,
    /// A stop must begin farther than this from the target, metres.
    pub far_m: f64,
    /// Transitions before the standstill run that are weighted too.
    pub lead_ticks: usize,
    /// The factor.
    pub weight: f64,
}

/// Multiplies by `h.weight` the weights of every hold (rows in episode order; `pose`
/// rows `(dx, dy, dyaw)`, the target in the EV frame): a standstill run (`|v| <
/// h.still`) that begins farther than `h.far_m` from the target after a moving state of
/// its episode, together with the `h.lead_ticks` transitions of the episode before it.
/// Returns `(holds, transitions)` weighted (see [`SamplingConfig::hold_weight`]).
pub fn weight_holds(w: &mut [f64], speed: &[f32], episode: &[i64], pose: &[f32], h: &HoldSpec) -> (usize, usize) {
    let (mut n_holds, mut n_tr) = (0, 0);
    for (i, j) in hold_runs(speed, episode, pose, h.still, h.far_m) {
        let mut from = i.saturating_sub(h.lead_ticks);
        while episode[from] != episode[i] {
            from += 1;
        }
        w[from..j].iter_mut().for_each(|x| *x *= h.weight);
        n_holds += 1;
        n_tr += j - from;
    }
    (n_holds, n_tr)
}

/// The holds (rows in episode order; `pose` rows `(dx, dy, dyaw)`, the target in the EV
/// frame): the standstill runs `i..j` (`|v| < still`) that begin farther than `far_m`
/// from the target after a moving state of their episode. What [`weight_holds`] weighs
/// and [`crate::dataset::KeepHolds`] keeps.
pub fn hold_runs<'a>(
    speed: &'a [f32],
    episode: &'a [i64],
    pose: &'a [f32],
    still: f32,
    far_m: f64,
) -> impl Iterator<Item = (usize, usize)> + 'a {
    let far2 = far_m * far_m;
    standstill_runs(speed, episode, still).filter(move |&(i, _)| {
        // Runs are maximal: one that does not begin its episode follows a moving state.
        let moved = i > 0 && episode[i - 1] == episode[i];
        let (dx, dy) = (f64::from(pose[3 * i]), f64::from(pose[3 * i + 1]));
        moved && dx * dx + dy * dy > far2
    })
}

/// Draws transition indices: uniformly, or in proportion to per-transition weights.
#[derive(Clone, Debug)]
pub struct Sampler {
    /// Cumulative weights (`None`: uniform).
    cdf: Option<Vec<f64>>,
}

impl Sampler {
    /// Every transition equally likely.
    pub fn uniform() -> Self {
        Self { cdf: None }
    }

    /// Transition `i` drawn with probability `weights[i] / sum(weights)`.
    pub fn weighted(weights: &[f64]) -> Self {
        let mut acc = 0.0;
        let cdf = weights
            .iter()
            .map(|w| {
                acc += w.max(0.0);
                acc
            })
            .collect();
        Self { cdf: Some(cdf) }
    }

    /// `batch` indices in `0..n` with replacement.
    pub fn indices<R: Rng>(&self, rng: &mut R, n: usize, batch: usize) -> Vec<i64> {
        match &self.cdf {
            Some(c) if c.len() == n && c.last().is_some_and(|t| *t > 0.0) => {
                let total = c[n - 1];
                (0..batch)
                    .map(|_| {
                        let u = rng.random::<f64>() * total;
                        c.partition_point(|x| *x <= u).min(n - 1) as i64
                    })
                    .collect()
            }
            _ => (0..batch).map(|_| rng.random_range(0..n as i64)).collect(),
        }
    }
}

#[cfg(test)]
mod sampler_tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn long_standstill_runs_weigh_as_much_as_cap_ticks() {
        // Episode 0: 2 moving, 30 still, 1 moving; episode 1: 5 still (under the cap),
        // then 12 still split from episode 0's run by the episode boundary.
        let mut v = vec![1.0, 1.0];
        v.extend([0.0; 30]);
        v.push(1.0);
        v.extend([0.01; 5]);
        v.push(2.0);
        v.extend([0.0; 12]);
        let mut ep = vec![0; 33];
        ep.extend([1; 18]);
        let w = still_run_weights(&v, &ep, 0.05, 10);
        assert_eq!(w.len(), v.len());
        assert_eq!(&w[0..2], &[1.0, 1.0]);
        assert!((w[2..32].iter().sum::<f64>() - 10.0).abs() < 1e-9);
        assert!(w[2..32].iter().all(|x| (*x - 1.0 / 3.0).abs() < 1e-12));
        assert_eq!(w[32], 1.0);
        assert!(w[33..38].iter().all(|x| *x == 1.0), "a run under the cap keeps weight 1");
        assert!((w[39..51].iter().sum::<f64>() - 10.0).abs() < 1e-9);
        // A run does not continue across episodes.
        let w2 = still_run_weights(&[0.0; 12], &[0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1], 0.05, 10);
        assert!(w2.iter().all(|x| *x == 1.0));
        // cap 0: uniform.
        assert!(still_run_weights(&v, &ep, 0.05, 0).iter().all(|x| *x == 1.0));
    }

    #[test]
    fn the_release_of_a_long_standstill_keeps_its_weight() {
        // Episode 0: 10 still (a correction at row 3, the release at rows 8, 9), then
        // moving; a 2-tick stop under the cap that sets off; a final stop of 6 that the
        // episode ends in, its last expert action > 0. Episode 1: 6 still, then moving,
        // without a set-off label.
        let mut v = vec![0.0_f32; 10];
        v.extend([1.0, 0.0, 0.0, 1.0]);
        v.extend([0.0; 6]);
        v.extend([0.0; 6]);
        v.push(1.0);
        let mut ep = vec![0_i64; 20];
        ep.extend([1; 7]);
        let mut a1 = vec![-1.0_f32; v.len()];
        for i in [3, 8, 9, 11, 12, 19] {
            a1[i] = 0.5;
        }
        let mut w = still_run_weights(&v, &ep, 0.25, 3);
        let before = w.clone();
        assert_eq!(weight_releases(&mut w, &v, &ep, &a1, 0.25, 3, 1.0), (1, 2));
        let changed: Vec<usize> = (0..w.len()).filter(|&i| w[i] != before[i]).collect();
        assert_eq!(changed, [8, 9], "only the long run's trailing set-off: {w:?}");
        assert_eq!(&w[8..10], &[1.0, 1.0]);
        assert!((w[3] - 0.3).abs() < 1e-12, "a set-off label inside the wait keeps the share");
        // The cap off: no run is capped, nothing changes.
        let mut w = still_run_weights(&v, &ep, 0.25, 0);
        assert_eq!(weight_releases(&mut w, &v, &ep, &a1, 0.25, 0, 1.0), (0, 0));
    }

    #[test]
    fn holds_far_from_the_target_after_moving_are_weighted_with_their_braking() {
        // Episode 0: stands at its start (not a hold), drives, brakes, stops 10 m from the
        // target (a hold), drives on, stops 1 m from it (the final stop, not a hold).
        // Episode 1: drives and stops 10 m away at its first row (its own start index).
        let speed = [0.0, 0.0, 2.0, 2.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0];
        let episode = [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1];
        let far = [10.0_f32, 0.0, 0.0];
        let near = [1.0_f32, 0.0, 0.0];
        let pose: Vec<f32> = (0..speed.len()).flat_map(|i| if i == 11 || i == 12 { near } else { far }).collect();
        let mut w = vec![1.0; speed.len()];
        let h = HoldSpec { still: 0.25, far_m: 8.0, lead_ticks: 2, weight: 5.0 };
        assert_eq!(weight_holds(&mut w, &speed, &episode, &pose, &h), (2, 7));
        // The hold at rows 6..9 with rows 4, 5 before it; episode 1's stop at row 14 with
        // row 13 (the lead stops at the episode's first row).
        let raised: Vec<usize> = (0..w.len()).filter(|&i| w[i] == 5.0).collect();
        assert_eq!(raised, [4, 5, 6, 7, 8, 13, 14]);
        // Nearer than far_m: nothing.
        let mut w = vec![1.0; speed.len()];
        let h = HoldSpec { far_m: 20.0, ..h };
        assert_eq!(weight_holds(&mut w, &speed, &episode, &pose, &h), (0, 0));
        assert!(w.iter().all(|x| *x == 1.0));
    }

    #[test]
    fn set_off_states_are_raised_to_their_share_of_the_standstill_weight() {
        // 6 standstill states (1 sets off), 2 moving ones.
        let v = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0];
        let a1 = [0.6, -1.0, -1.0, -1.0, -1.0, -1.0, 0.6, -0.2];
        let mut w = vec![1.0; 8];
        balance_setoff(&mut w, &v, &a1, 0.25, 0.5);
        assert!((w[0] - 5.0).abs() < 1e-9, "{w:?}");
        assert!(w[1..].iter().all(|x| *x == 1.0), "only standstill set-off states change: {w:?}");
        let share = w[0] / w[..6].iter().sum::<f64>();
        assert!((share - 0.5).abs() < 1e-9);
        // Already above the share, or off: unchanged.
        let mut w2 = vec![1.0; 8];
        balance_setoff(&mut w2, &v, &a1, 0.25, 0.1);
        assert!(w2.iter().all(|x| *x == 1.0));
        balance_setoff(&mut w2, &v, &a1, 0.25, 0.0);
        assert!(w2.iter().all(|x| *x == 1.0));
    }

    #[test]
    fn transitions_near_the_target_weigh_more() {
        // Targets 10 m ahead, 3 m ahead and 1 m to the side, 8 m away diagonally (> 5).
        let pose = [10.0, 0.0, 0.0, 3.0, 0.0, 0.1, 0.0, 1.0, 0.0, 6.0, 6.0, 0.0];
        let mut w = vec![1.0, 0.5, 1.0, 1.0];
        assert_eq!(weight_near_target(&mut w, &pose, 5.0, 4.0), 2);
        assert_eq!(w, vec![1.0, 2.0, 4.0, 1.0]);
    }

    #[test]
    fn cusp_episodes_are_weighted_whole() {
        // Episode 0 forward only, 1 forward-reverse-forward, 2 reverse only, 3 one
        // tick forward then reverse.
        let episode = [0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3];
        let gear = [1.0, 1.0, 0.0, 1.0, -1.0, -1.0, 1.0, -1.0, -1.0, 1.0, -0.5];
        let mut w = vec![1.0; 11];
        w[4] = 0.5;
        assert_eq!(weight_cusp_episodes(&mut w, &episode, &gear, 3.0), (2, 6));
        assert_eq!(w, [1.0, 1.0, 1.0, 3.0, 1.5, 3.0, 3.0, 1.0, 1.0, 3.0, 3.0]);
    }

    #[test]
    fn weighted_draws_follow_the_weights() {
        let s = Sampler::weighted(&[1.0, 0.0, 3.0, 1.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let idx = s.indices(&mut rng, 4, 40_000);
        let count = |k: i64| idx.iter().filter(|i| **i == k).count() as f64 / 40_000.0;
        assert_eq!(count(1), 0.0, "a zero weight is never drawn");
        assert!((count(0) - 0.2).abs() < 0.01, "{}", count(0));
        assert!((count(2) - 0.6).abs() < 0.01, "{}", count(2));
        assert!((count(3) - 0.2).abs() < 0.01, "{}", count(3));
        let u = Sampler::uniform();
        let idx = u.indices(&mut rng, 4, 4000);
        assert!(idx.iter().all(|i| (0..4).contains(i)));
        assert!((0..4).all(|k| idx.contains(&k)), "uniform draws reach every row");
    }
}
