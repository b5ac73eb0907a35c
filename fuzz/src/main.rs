//! `seg-fuzz`: runs the fuzz targets (see `seg-fuzz --help` and the crate README).

use clap::{Parser, Subcommand};
use seg_fuzz::alloc::CountingAlloc;
use seg_fuzz::runner::{self, RunOptions};
use seg_fuzz::{Env, Outcome, targets};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Counts every allocation: the per-input limit (`--max-alloc-mb`).
#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Mutational fuzzing of SEG-Parking's decoders and parsers (stable Rust, no
/// libFuzzer).
///
/// Each target is seeded from the project's own files (msgs/fixtures, recordings/,
/// launch/, models/) and then fed mutants of its working corpus: byte-level mutations
/// (bit flips, interesting bytes and LE u16/u32/u64 values, inserted, deleted and
/// duplicated runs, truncation, splicing) and, for text targets, token-level ones
/// (dictionary tokens and key names, interesting numbers, line edits). An input whose
/// outcome (an error kind, `ok`, ...) is new joins the corpus.
///
/// A panic or an oracle violation saves the input in the crash folder as
/// <target>/<hash> and the run goes on (exit 1 at the end). An input that uses more CPU
/// time than --timeout-ms (or waits 10 times as long), exit 3, or has more than
/// --max-alloc-mb allocated at once, exit 4, is saved and ends the run.
#[derive(Debug, Parser)]
#[command(name = "seg-fuzz", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// What one input may use (`run` and `repro`).
#[derive(Debug, clap::Args)]
struct Limits {
    /// Most CPU time one input may use, milliseconds (waiting 10 times as long is a hang too).
    #[arg(long, default_value_t = 1000)]
    timeout_ms: u64,
    /// Most memory one input may have allocated at once, MiB.
    #[arg(long, default_value_t = 1024)]
    max_alloc_mb: usize,
}

impl Limits {
    fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    fn max_alloc(&self) -> usize {
        self.max_alloc_mb << 20
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Lists the targets.
    List {
        /// Also the engine's own test targets (selftest-*).
        #[arg(long)]
        all: bool,
    },
    /// Fuzzes targets: all of them without names; a name or a prefix with `*` (`cdr-*`).
    Run {
        /// Targets to run (default: every target but the selftests).
        targets: Vec<String>,
        /// Mutated inputs per target (the seeds come on top).
        #[arg(long, default_value_t = 100_000)]
        inputs: u64,
        /// Seed of the mutations (a run is reproducible, hangs aside).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Where failing inputs are saved (DIR/<target>/<short hash>).
        #[arg(long, default_value_os_t = seg_fuzz::workspace_root().join("fuzz/crashes"))]
        crash_dir: PathBuf,
        #[command(flatten)]
        limits: Limits,
        /// Largest working corpus per target.
        #[arg(long, default_value_t = 2000)]
        max_corpus: usize,
        /// Also seed from DIR/<target>/*, and save new corpus entries there.
        #[arg(long)]
        corpus_dir: Option<PathBuf>,
        /// Stop each target after this many seconds, whatever --inputs says.
        #[arg(long)]
        max_secs: Option<f64>,
        /// Seconds between progress lines (0: none).
        #[arg(long, default_value_t = 10.0)]
        progress_secs: f64,
        /// The workspace root holding the seed files.
        #[arg(long, default_value_os_t = seg_fuzz::workspace_root())]
        root: PathBuf,
    },
    /// Runs one target on saved inputs (crash files) and says what each does.
    Repro {
        /// The target.
        target: String,
        /// Input files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[command(flatten)]
        limits: Limits,
        /// Print each input's outcome features (normalised texts).
        #[arg(long)]
        show: bool,
    },
}

fn list(all: bool) {
    for t in targets::all().into_iter().filter(|t| all || !t.hidden) {
        println!("{:<22} {}", t.name, t.about);
    }
}

fn select(names: &[String]) -> Result<Vec<&'static targets::Target>, String> {
    if names.is_empty() {
        return Ok(targets::all().into_iter().filter(|t| !t.hidden).collect());
    }
    let mut out: Vec<&'static targets::Target> = Vec::new();
    for n in names {
        let found = targets::find(n);
        if found.is_empty() {
            return Err(format!("no target {n:?} (see `seg-fuzz list --all`)"));
        }
        for t in found {
            if !out.iter().any(|o| o.name == t.name) {
                out.push(t);
            }
        }
    }
    Ok(out)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::List { all } => {
            list(all);
            0
        }
        Command::Run {
            targets: names,
            inputs,
            seed,
            crash_dir,
            limits,
            max_corpus,
            corpus_dir,
            max_secs,
            progress_secs,
            root,
        } => {
            let opts = RunOptions {
                inputs,
                seed,
                crash_dir,
                timeout: limits.timeout(),
                max_alloc: limits.max_alloc(),
                max_corpus,
                corpus_dir,
                max_time: max_secs.map(Duration::from_secs_f64),
                progress: (progress_secs > 0.0).then(|| Duration::from_secs_f64(progress_secs)),
                verbose: true,
            };
            run(&names, &Env { root }, &opts)
        }
        Command::Repro { target, files, limits, show } => repro(&target, &files, &limits, show),
    };
    targets::remove_scratch_dir();
    ExitCode::from(u8::try_from(code).unwrap_or(1))
}

fn run(names: &[String], env: &Env, opts: &RunOptions) -> i32 {
    let selected = match select(names) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("seg-fuzz: {e}");
            return 2;
        }
    };
    eprintln!(
        "[fuzz] {} targets, {} inputs each, seed {}, timeout {} ms, allocation limit {}, crashes to {}",
        selected.len(),
        opts.inputs,
        opts.seed,
        opts.timeout.as_millis(),
        runner::human_bytes(opts.max_alloc),
        opts.crash_dir.display()
    );
    match runner::run_targets(&selected, env, opts) {
        Ok(reports) => {
            print!("{}", runner::summary_table(&reports));
            if reports.iter().any(|r| !r.failures.is_empty()) { runner::EXIT_FAILURES } else { 0 }
        }
        Err(e) => {
            eprintln!("seg-fuzz: {e}");
            2
        }
    }
}

fn repro(name: &str, files: &[PathBuf], limits: &Limits, show: bool) -> i32 {
    let Some(target) = targets::find(name).into_iter().find(|t| t.name == name) else {
        eprintln!("seg-fuzz: no target {name:?} (see `seg-fuzz list --all`)");
        return 2;
    };
    let opts = RunOptions {
        timeout: limits.timeout(),
        max_alloc: limits.max_alloc(),
        crash_dir: std::env::temp_dir().join("seg-fuzz-repro"),
        ..RunOptions::default()
    };
    let mut failed = false;
    for f in files {
        let input = match std::fs::read(f) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("seg-fuzz: {}: {e}", f.display());
                return 2;
            }
        };
        let outcome = if show { Outcome::showing() } else { Outcome::default() };
        match runner::run_one(target, &input, &opts, outcome) {
            Ok(outcome) => {
                println!("{}: ok ({} outcome features)", f.display(), outcome.features().len());
                for t in outcome.texts() {
                    println!("  {t}");
                }
            }
            Err((kind, message)) => {
                failed = true;
                println!("{}: FAILED ({kind:?}): {message}", f.display());
            }
        }
    }
    i32::from(failed)
}
