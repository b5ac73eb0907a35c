//! Shared helpers of the trainer's integration tests.
#![allow(dead_code)]

use seg_nets::{NetConfig, Normaliser};
use seg_train::config::TrainConfig;
use seg_train::data::Dataset;
use seg_train::synthetic::{SynthConfig, generate};
use std::path::{Path, PathBuf};

/// A small configuration: tiny networks, small batches. Also sets libtorch to one
/// intra-op thread: tests run in parallel threads already, and oversubscribed OpenMP
/// threads on a loaded machine are many times slower.
pub fn tiny_cfg(k: usize, l: usize) -> TrainConfig {
    tch::set_num_threads(1);
    TrainConfig { batch_size: 32, net: NetConfig::tiny(k, l), ..TrainConfig::default() }
}

/// A synthetic data set in memory.
pub fn synth(cfg: &SynthConfig) -> Dataset {
    let (meta, arrays) = generate(cfg);
    Dataset::from_arrays(Path::new("<synthetic>"), meta, &arrays).expect("valid synthetic data")
}

/// Normalisation statistics of a data set.
pub fn normaliser(ds: &Dataset) -> Normaliser {
    Normaliser::fit(&ds.frames, &ds.diff_sample(1024), &ds.pose, &ds.motion).expect("statistics")
}

/// A fresh, empty temporary folder.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("seg-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}
