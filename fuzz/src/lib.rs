//! seg-fuzz: mutational fuzzing of SEG-Parking's decoders and parsers on stable Rust
//! (see the crate README for why not cargo-fuzz, the targets and the figures).
//!
//! - [`engine`]: the seeded RNG, the mutations (byte-level; token-level for text), the
//!   outcome features that grow the working corpus, the corpus.
//! - [`targets`]: what the bytes are fed to (CDR of each message type, the MCAP readers,
//!   the launch file loader, `--set` parsing, checkpoint loading), with their seeds,
//!   dictionaries and oracles.
//! - [`runner`]: seeds, then mutants; panics caught (`catch_unwind`, a quiet hook),
//!   hangs caught by a watchdog thread, allocations over the limit caught by
//!   [`alloc::CountingAlloc`]; failing inputs saved under the crash folder; the summary.
//! - [`alloc`]: the counting global allocator (the one module with `unsafe`).

pub mod alloc;
pub mod engine;
pub mod runner;
pub mod targets;

pub use engine::{InputKind, Outcome};
pub use runner::{RunOptions, TargetReport, run_targets, summary_table};
pub use targets::{Env, Target};

use std::path::PathBuf;

/// The workspace root this crate was built in (the seeds are found below it).
pub fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}
