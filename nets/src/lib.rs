//! SEG-Parking networks on libtorch (tch), shared by the trainer (`seg-train`) and the
//! policy node: the state encoder `phi` (paper §IV-B, DESIGN.md §7), the deterministic
//! and Gaussian tanh policy heads, critic ensembles as one vectorised module, the grid
//! projection `Pi` on tensors, input normalisation, and checkpoints (safetensors +
//! JSON metadata).
//!
//! Data flow: raw [`Obs`] (metres, radians) -> [`NormTensors::apply`] -> [`Features`]
//! -> [`Encoder::forward`] -> `z`; the heads take `z ++ m`. [`Policy`] bundles all of
//! it for inference.

#![warn(missing_docs)]

pub mod actor;
pub mod checkpoint;
pub mod config;
pub mod critic;
pub mod encoder;
pub mod error;
pub mod grid;
pub mod layers;
pub mod normalise;
pub mod policy;

pub use actor::{Actor, PolicyHead, Sample};
pub use checkpoint::{Checkpoint, CheckpointMeta, DatasetRef, EnsembleCombine};
pub use config::{ACTION_DIM, MOTION_DIM, NetConfig, POSE_DIM};
pub use critic::CriticEnsemble;
pub use encoder::Encoder;
pub use error::NetError;
pub use grid::GridProjector;
pub use normalise::{Features, NormTensors, Normaliser, Obs};
pub use policy::{Part, Policy, ensemble_size, member_parts};

/// The torch version these bindings are built for (tch 0.24).
pub const TORCH_VERSION: &str = "2.11.0";
