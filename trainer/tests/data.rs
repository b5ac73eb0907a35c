//! The data set file contract: write -> load round trip, batches gather the right
//! frames, and bad files are rejected with errors that name the path and the problem.

// Test helpers outside #[test] fns panic on failure too (clippy.toml allows unwrap in tests only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::temp_dir;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use seg_train::data::{self, Dataset};
use seg_train::synthetic::{SynthConfig, generate};
use tch::Kind;

#[test]
fn write_then_load_round_trips_and_batches_gather_the_stacks() {
    let dir = temp_dir("data-roundtrip");
    let cfg = SynthConfig { episodes: 3, steps_per_episode: 10, k: 4, l: 12, ..SynthConfig::default() };
    let (meta, arrays) = generate(&cfg);
    let path = dir.join("d.safetensors");
    data::write(&path, &meta, &arrays).unwrap();
    let ds = Dataset::load(&path).unwrap();
    assert_eq!(ds.meta, meta);
    assert_eq!(ds.len(), 30);
    assert!(ds.file_hash.starts_with("sha256:") && ds.file_hash.len() == 7 + 64);
    assert_eq!(Vec::<f32>::try_from(ds.frames.reshape([-1])).unwrap(), arrays.frames);
    assert_eq!(Vec::<i64>::try_from(ds.obs_idx.reshape([-1])).unwrap(), arrays.obs_idx);
    assert_eq!(
        Vec::<i64>::try_from(&ds.task_type).unwrap(),
        arrays.task_type.iter().map(|&t| i64::from(t)).collect::<Vec<_>>()
    );
    // The first state of an episode repeats its first scan (padding, DESIGN.md §3).
    assert_eq!(Vec::<i64>::try_from(ds.obs_idx.get(0)).unwrap(), vec![0, 0, 0, 0]);
    assert_eq!(Vec::<i64>::try_from(ds.next_obs_idx.get(0)).unwrap(), vec![0, 0, 0, 1]);
    // A batch's stacks are the frames at the indices.
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let b = ds.sample_batch(&mut rng, 7);
    assert_eq!(b.obs().unwrap().scans_m.size(), vec![7, 4, 12]);
    let idx = tch::Tensor::from_slice(&[5i64, 17]);
    let b = ds.batch(&idx);
    let want = ds.frames.index_select(0, &ds.obs_idx.get(17).reshape([-1]));
    assert!(b.obs().unwrap().scans_m.get(1).equal(&want));
    assert!(b.reward.equal(&ds.reward.index_select(0, &idx)));
    assert_eq!(b.next_obs().unwrap().scans_m.size(), vec![2, 4, 12]);
    // Terminal flags are 0/1 and only at episode ends.
    assert!(f64::try_from(ds.done.sum(Kind::Float)).unwrap() >= 1.0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_files_are_rejected_with_the_path_and_the_problem() {
    let dir = temp_dir("data-bad");
    let cfg = SynthConfig { episodes: 2, steps_per_episode: 5, k: 3, l: 6, ..SynthConfig::default() };
    let (meta, arrays) = generate(&cfg);
    let p = dir.join("x.safetensors");
    // Lengths that disagree with the metadata are refused at write time.
    let mut short = arrays.clone();
    short.reward.pop();
    let e = data::write(&p, &meta, &short).unwrap_err().to_string();
    assert!(e.contains("reward") && e.contains("x.safetensors"), "{e}");
    // Frame indices out of range.
    let mut bad = arrays.clone();
    bad.obs_idx[3] = 10_000;
    data::write(&p, &meta, &bad).unwrap();
    let e = Dataset::load(&p).unwrap_err().to_string();
    assert!(e.contains("obs_idx") && e.contains("x.safetensors"), "{e}");
    // A grid index past the grid.
    let mut bad = arrays.clone();
    bad.action_index[0] = 242;
    data::write(&p, &meta, &bad).unwrap();
    assert!(Dataset::load(&p).unwrap_err().to_string().contains("action_index"));
    // done other than 0/1, NaN rewards.
    let mut bad = arrays.clone();
    bad.done[0] = 0.5;
    data::write(&p, &meta, &bad).unwrap();
    assert!(Dataset::load(&p).unwrap_err().to_string().contains("done"));
    let mut bad = arrays.clone();
    bad.reward[1] = f32::NAN;
    data::write(&p, &meta, &bad).unwrap();
    assert!(Dataset::load(&p).unwrap_err().to_string().contains("reward"));
    // Metadata K that disagrees with the tensors.
    let mut m = meta.clone();
    m.k = 4;
    let e = data::write(&p, &m, &arrays).unwrap_err().to_string();
    assert!(e.contains("obs_idx"), "{e}");
    // Not a data set; no file.
    std::fs::write(&p, b"nope").unwrap();
    assert!(Dataset::load(&p).unwrap_err().to_string().contains("not a safetensors file"));
    let e = Dataset::load(&dir.join("missing.safetensors")).unwrap_err().to_string();
    assert!(e.contains("missing.safetensors"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
