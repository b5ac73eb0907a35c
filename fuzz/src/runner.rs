//! Running targets: seeds first, then mutants; panics caught and their inputs saved, a
//! watchdog for hangs, the allocation limit, progress lines and the summary table.
//!
//! Failures and what happens to the run:
//!
//! - a **panic** (caught with `catch_unwind`; a quiet panic hook records its message
//!   and place) or an **oracle violation** (the target returns `Err`): the input is
//!   saved as `CRASH_DIR/<target>/<short hash>`, the failure is reported and counted,
//!   and the run goes on (each distinct message is saved up to 3 times);
//! - a **hang** (one input uses more CPU time than the timeout, or waits [`WAIT_FACTOR`]
//!   times as long): the watchdog thread saves the input, reports it and exits the
//!   process with [`EXIT_HANG`];
//! - an **allocation over the limit** (the bytes an input has live at once would exceed
//!   it; needs [`crate::alloc::CountingAlloc`] as the global allocator): the request is
//!   refused before it reaches the system allocator, the input is saved and reported,
//!   and the process exits with [`EXIT_ALLOC`].

use crate::alloc;
use crate::engine::{Corpus, Mutator, Outcome, Rng, short_hash};
use crate::targets::{Env, Target};
use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::io::Write as _;
use std::panic::{AssertUnwindSafe, PanicHookInfo};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

/// Exit code: at least one input panicked or broke an oracle.
pub const EXIT_FAILURES: i32 = 1;
/// Exit code: an input ran longer than the timeout.
pub const EXIT_HANG: i32 = 3;
/// Exit code: an input allocated more than the limit.
pub const EXIT_ALLOC: i32 = 4;

/// How a run goes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Mutated inputs per target (the seeds come on top).
    pub inputs: u64,
    /// Seed of the per-target RNGs.
    pub seed: u64,
    /// Where failing inputs are saved (`DIR/<target>/<short hash>`).
    pub crash_dir: PathBuf,
    /// Longest an input may run.
    pub timeout: Duration,
    /// Most bytes an input may have allocated at once.
    pub max_alloc: usize,
    /// Largest working corpus per target.
    pub max_corpus: usize,
    /// Extra seeds are read from, and new corpus entries written to, `DIR/<target>/`.
    pub corpus_dir: Option<PathBuf>,
    /// Stop a target after this long, whatever `inputs` says.
    pub max_time: Option<Duration>,
    /// How often a progress line is printed (`None`: never).
    pub progress: Option<Duration>,
    /// Print each failure as it is found (on stderr).
    pub verbose: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            inputs: 10_000,
            seed: 0,
            crash_dir: crate::workspace_root().join("fuzz/crashes"),
            timeout: Duration::from_secs(1),
            max_alloc: 1 << 30,
            max_corpus: 2000,
            corpus_dir: None,
            max_time: None,
            progress: None,
            verbose: true,
        }
    }
}

/// What kind of failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailureKind {
    /// The target panicked.
    Panic,
    /// The target's oracle found a wrong result.
    Oracle,
}

/// One distinct failure of a target.
#[derive(Debug, Clone)]
pub struct Failure {
    /// Panic or oracle.
    pub kind: FailureKind,
    /// The panic message with its place, or the oracle's message.
    pub message: String,
    /// Where the (first) input was saved.
    pub saved: Option<PathBuf>,
    /// Inputs that failed this way.
    pub count: u64,
}

/// What one target's run did.
#[derive(Debug, Clone)]
pub struct TargetReport {
    /// The target.
    pub name: &'static str,
    /// Inputs run (seeds included).
    pub inputs: u64,
    /// Seconds spent running them.
    pub secs: f64,
    /// Working corpus at the end.
    pub corpus: usize,
    /// Distinct outcome features seen.
    pub outcomes: usize,
    /// Largest allocation peak of one input (bytes; 0 without the counting allocator).
    pub peak_alloc: usize,
    /// Slowest input, seconds.
    pub slowest_s: f64,
    /// Distinct failures.
    pub failures: Vec<Failure>,
}

impl TargetReport {
    /// Inputs per second.
    pub fn rate(&self) -> f64 {
        if self.secs > 0.0 { self.inputs as f64 / self.secs } else { 0.0 }
    }

    /// Failing inputs.
    pub fn failed_inputs(&self) -> u64 {
        self.failures.iter().map(|f| f.count).sum()
    }
}

/// The input running now, for the watchdog and the allocation limit.
struct Current {
    target: &'static str,
    crash_dir: PathBuf,
    input: Vec<u8>,
}

static CURRENT: Mutex<Option<Current>> = Mutex::new(None);
/// Nanoseconds since [`epoch`] when the current input started (0: none running).
static STARTED: AtomicU64 = AtomicU64::new(0);
/// One run at a time per process (the allocator and the watchdog are global).
static RUN_LOCK: Mutex<()> = Mutex::new(());

fn epoch() -> Instant {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    *EPOCH.get_or_init(Instant::now)
}

fn now_ns() -> u64 {
    epoch().elapsed().as_nanos() as u64 + 1
}

thread_local! {
    /// Set while a target runs on this thread: panics are recorded, not printed.
    static CAPTURING: Cell<bool> = const { Cell::new(false) };
    /// The first panic message (and place) of the target running on this thread.
    static CAPTURED: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Installs (once) the panic hook: quiet while a target runs on this thread (the
/// message and place are recorded for the report), the previous hook otherwise.
fn install_panic_hook() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info: &PanicHookInfo<'_>| {
            if !CAPTURING.with(Cell::get) {
                previous(info);
                return;
            }
            let msg = info
                .payload()
                .downcast_ref::<&str>()
                .map(ToString::to_string)
                .or_else(|| info.payload().downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(non-string panic payload)".to_owned());
            let place = info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
            CAPTURED.with(|c| {
                c.borrow_mut().get_or_insert(format!("{msg}{place}"));
            });
        }));
    });
}

/// Runs `target` on one input, catching a panic. `Err` is the failure.
pub fn run_input(target: &Target, input: &[u8], outcome: &mut Outcome) -> Result<(), (FailureKind, String)> {
    install_panic_hook();
    CAPTURED.with(|c| c.borrow_mut().take());
    CAPTURING.with(|c| c.set(true));
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| (target.run)(input, outcome)));
    CAPTURING.with(|c| c.set(false));
    let captured = CAPTURED.with(|c| c.borrow_mut().take());
    match result {
        Ok(Ok(())) => Ok(()),
        Ok(Err(message)) => Err((FailureKind::Oracle, message)),
        Err(_) => Err((FailureKind::Panic, captured.unwrap_or_else(|| "panic".to_owned()))),
    }
}

/// Saves a failing input as `dir/<target>/<short hash>`.
pub fn save_input(dir: &Path, target: &str, input: &[u8]) -> std::io::Result<PathBuf> {
    let dir = dir.join(target);
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(short_hash(input));
    std::fs::write(&path, input)?;
    Ok(path)
}

/// Saves the running input and exits: the end of a refused allocation (called from the
/// allocator, on the thread running the input).
fn fatal(what: &str, code: i32, context: &str) -> ! {
    let current = match CURRENT.try_lock() {
        Ok(mut c) => c.take(),
        Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner().take(),
        Err(std::sync::TryLockError::WouldBlock) => None,
    };
    fatal_with(current.as_ref(), what, code, context)
}

/// Saves `current`'s input, reports and exits.
fn fatal_with(current: Option<&Current>, what: &str, code: i32, context: &str) -> ! {
    let mut err = std::io::stderr().lock();
    match current {
        Some(c) => {
            let saved = match save_input(&c.crash_dir, c.target, &c.input) {
                Ok(p) => p.display().to_string(),
                Err(e) => format!("(could not save it: {e})"),
            };
            let _ = writeln!(
                err,
                "[fuzz] {}: FAILURE: {what}; input of {} bytes saved as {saved}",
                c.target,
                c.input.len()
            );
            if !context.is_empty() {
                let _ = writeln!(err, "{context}");
            }
            let _ = writeln!(err, "[fuzz] reproduce with: seg-fuzz repro {} {saved}", c.target);
        }
        None => {
            let _ = writeln!(err, "[fuzz] FAILURE: {what} (the input could not be saved)\n{context}");
        }
    }
    let _ = err.flush();
    crate::targets::remove_scratch_dir();
    std::process::exit(code);
}

/// The allocation limit's report (called by the allocator when it refuses a request).
fn on_alloc_limit(requested: usize, had: usize) {
    let trace = std::backtrace::Backtrace::force_capture().to_string();
    fatal(
        &format!(
            "allocation over the limit: a request for {} with {} already live for this input",
            human_bytes(requested),
            human_bytes(had)
        ),
        EXIT_ALLOC,
        &project_frames(&trace),
    );
}

/// The frames of a backtrace that are the project's (or the parsers' it calls), with
/// their places: where a refused allocation was asked for.
fn project_frames(trace: &str) -> String {
    const OURS: &[&str] = &["seg_", "mcap::", "safetensors::", "toml::", "toml_", "serde_json::", "tch::"];
    let mut out = String::from("[fuzz] allocated at:");
    let mut keep = false;
    let mut kept = 0;
    for line in trace.lines() {
        let t = line.trim_start();
        if t.starts_with("at ") {
            if keep {
                out.push_str("\n[fuzz]       ");
                out.push_str(t);
            }
            continue;
        }
        let name = t.split_once(": ").map_or(t, |(_, n)| n);
        keep = OURS.iter().any(|o| name.contains(o)) && !name.contains("seg_fuzz::runner") && kept < 16;
        if keep {
            kept += 1;
            out.push_str("\n[fuzz]   ");
            out.push_str(name);
        }
    }
    out
}

/// Bytes in words (`2.0 GiB`).
pub fn human_bytes(n: usize) -> String {
    let n = n as f64;
    if n >= (1u64 << 30) as f64 {
        format!("{:.1} GiB", n / (1u64 << 30) as f64)
    } else if n >= (1 << 20) as f64 {
        format!("{:.1} MiB", n / (1 << 20) as f64)
    } else if n >= 1024.0 {
        format!("{:.1} KiB", n / 1024.0)
    } else {
        format!("{n} B")
    }
}

/// How many timeouts an input may spend asleep (off the CPU and not waiting for it: a
/// sleep, a lock, a deadlock) before it is a hang.
pub const WAIT_FACTOR: u64 = 10;

/// What the scheduler says of one thread, ns: time on the CPU, and time runnable but
/// waiting for a CPU (the run queue). `None` where neither `/proc/.../schedstat` nor
/// `/proc/.../stat` can be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Sched {
    cpu_ns: u64,
    queued_ns: u64,
}

/// The scheduler's figures of a thread whose `/proc/<pid>/task/<tid>` is `dir`:
/// `schedstat` (ns, with the run-queue wait) where the kernel has it, else `stat`'s
/// user and system time (ticks of 10 ms; no run-queue figure, counted as 0).
fn thread_sched(dir: &Path) -> Option<Sched> {
    if let Ok(text) = std::fs::read_to_string(dir.join("schedstat")) {
        let mut f = text.split_whitespace().map(str::parse::<u64>);
        if let (Some(Ok(cpu_ns)), Some(Ok(queued_ns))) = (f.next(), f.next()) {
            return Some(Sched { cpu_ns, queued_ns });
        }
    }
    let text = std::fs::read_to_string(dir.join("stat")).ok()?;
    let fields: Vec<&str> = text[text.rfind(')')? + 1..].split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Sched { cpu_ns: ticks * 10_000_000, queued_ns: 0 })
}

/// The `/proc` folder of the calling thread (`None` without `/proc`).
fn own_thread_dir() -> Option<PathBuf> {
    let link = std::fs::read_link("/proc/thread-self").ok()?;
    let p = Path::new("/proc").join(link);
    thread_sched(&p).map(|_| p)
}

/// Whether an input that has run `wall_ns` is a hang, given the scheduler's figures of
/// its thread at its start and now (`None`: no `/proc`): more CPU time than `limit_ns`,
/// or more than [`WAIT_FACTOR`] x `limit_ns` asleep. Time waiting in the run queue is
/// neither: a fuzz run at `nice 19` beside a build waits there for seconds (a false
/// hang of a 0.2 s input, 2026-12-25, before the run-queue time was taken out).
fn is_hang(wall_ns: u64, limit_ns: u64, start: Option<Sched>, now: Option<Sched>) -> bool {
    let Some((a, b)) = start.zip(now) else { return wall_ns > limit_ns };
    let cpu = b.cpu_ns.saturating_sub(a.cpu_ns);
    let queued = b.queued_ns.saturating_sub(a.queued_ns);
    let asleep = wall_ns.saturating_sub(cpu).saturating_sub(queued);
    cpu > limit_ns || asleep > WAIT_FACTOR * limit_ns
}

/// The watchdog: a thread that checks the running input every few milliseconds. An
/// input is a hang when it has used more CPU time than the timeout, or slept
/// [`WAIT_FACTOR`] times the timeout (a sleep or a deadlock uses no CPU); time waiting
/// for a CPU counts as neither, so that a fuzz run at `nice 19` on a busy machine does
/// not call a slow schedule a hang ([`is_hang`]). Without `/proc`, wall time over the
/// timeout is a hang.
struct Watchdog {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    /// Watches the inputs run by the calling thread.
    fn start(timeout: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let tick = (timeout / 8).clamp(Duration::from_millis(1), Duration::from_millis(50));
        let limit = timeout.as_nanos() as u64;
        let dir = own_thread_dir();
        let handle = std::thread::Builder::new()
            .name("seg-fuzz-watchdog".into())
            .spawn(move || {
                let sched = || dir.as_deref().and_then(thread_sched);
                let (mut seen, mut at_start) = (0u64, None);
                while !flag.load(Ordering::Relaxed) {
                    std::thread::sleep(tick);
                    let started = STARTED.load(Ordering::SeqCst);
                    if started == 0 {
                        continue;
                    }
                    if started != seen {
                        // First sight of this input: at most one tick after it started.
                        (seen, at_start) = (started, sched());
                    }
                    let wall = now_ns().saturating_sub(started);
                    if wall <= limit {
                        continue;
                    }
                    // Seen up to one tick late: count that tick as used.
                    let now = sched();
                    let start =
                        at_start.map(|a| Sched { cpu_ns: a.cpu_ns.saturating_sub(tick.as_nanos() as u64), ..a });
                    if !is_hang(wall, limit, start, now) {
                        continue;
                    }
                    let used = start.zip(now).map(|(a, b)| b.cpu_ns.saturating_sub(a.cpu_ns));
                    // The input may finish while we look: only one still running under
                    // the lock is reported.
                    let guard = CURRENT.lock().unwrap_or_else(PoisonError::into_inner);
                    if STARTED.load(Ordering::SeqCst) == started {
                        alloc::disarm();
                        let how = match used {
                            Some(u) => format!("{:.2} s of CPU in {:.2} s", u as f64 * 1e-9, wall as f64 * 1e-9),
                            None => format!("{:.2} s", wall as f64 * 1e-9),
                        };
                        fatal_with(
                            guard.as_ref(),
                            &format!("hang: one input ran longer than {} ms ({how})", limit / 1_000_000),
                            EXIT_HANG,
                            "",
                        );
                    }
                }
            })
            .ok();
        Self { stop, handle }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Runs one input under the watchdog and the allocation limit; returns the failure (if
/// any), the input's seconds and its allocation peak.
fn guarded(
    target: &'static Target,
    input: &[u8],
    outcome: &mut Outcome,
    opts: &RunOptions,
) -> (Result<(), (FailureKind, String)>, f64, usize) {
    {
        let mut c = CURRENT.lock().unwrap_or_else(PoisonError::into_inner);
        match c.as_mut() {
            Some(c) if c.target == target.name => {
                c.input.clear();
                c.input.extend_from_slice(input);
            }
            _ => {
                *c = Some(Current { target: target.name, crash_dir: opts.crash_dir.clone(), input: input.to_vec() });
            }
        }
    }
    let start = now_ns();
    STARTED.store(start, Ordering::SeqCst);
    alloc::arm();
    let result = run_input(target, input, outcome);
    let peak = alloc::disarm();
    let end = now_ns();
    STARTED.store(0, Ordering::SeqCst);
    (result, (end - start) as f64 * 1e-9, peak)
}

/// Runs `f` as the process's one fuzz session: the allocation limit configured, the
/// watchdog running; afterwards no input is current and the scratch folder is gone.
fn session<T>(opts: &RunOptions, f: impl FnOnce() -> T) -> T {
    let _one_run = RUN_LOCK.lock().unwrap_or_else(PoisonError::into_inner);
    epoch();
    if alloc::is_installed() {
        alloc::configure(opts.max_alloc, on_alloc_limit);
    } else if opts.verbose {
        eprintln!("[fuzz] note: the counting allocator is not installed; no allocation limit");
    }
    let watchdog = Watchdog::start(opts.timeout);
    let result = f();
    drop(watchdog);
    *CURRENT.lock().unwrap_or_else(PoisonError::into_inner) = None;
    crate::targets::remove_scratch_dir();
    result
}

/// Runs `targets` one after the other; the reports in the same order. Hangs and
/// allocations over the limit end the process (see the module docs).
pub fn run_targets(targets: &[&'static Target], env: &Env, opts: &RunOptions) -> Result<Vec<TargetReport>, String> {
    session(opts, || targets.iter().map(|t| run_target(t, env, opts)).collect())
}

/// Runs one input under the watchdog and the allocation limit (for `seg-fuzz repro` and
/// the regression tests); a hang or an allocation over the limit ends the process as in
/// a run.
pub fn run_one(
    target: &'static Target,
    input: &[u8],
    opts: &RunOptions,
    mut outcome: Outcome,
) -> Result<Outcome, (FailureKind, String)> {
    session(opts, || guarded(target, input, &mut outcome, opts).0).map(|()| outcome)
}

/// Failing inputs saved per distinct failure message.
const SAVED_PER_FAILURE: u64 = 3;
/// A target stops after this many distinct failures (something is badly broken).
const MAX_DISTINCT_FAILURES: usize = 50;

fn run_target(target: &'static Target, env: &Env, opts: &RunOptions) -> Result<TargetReport, String> {
    let mut seeds = (target.seeds)(env).map_err(|e| format!("{}: seeds: {e}", target.name))?;
    if let Some(dir) = &opts.corpus_dir {
        seeds.extend(read_dir_inputs(&dir.join(target.name))?);
    }
    if seeds.is_empty() {
        seeds.push(Vec::new());
    }
    let mut dict: Vec<Vec<u8>> = (target.dict)(env);
    dict.retain(|t| !t.is_empty());
    let max_len = target.max_len.max(seeds.iter().map(Vec::len).max().unwrap_or(0) * 2);
    let mut rng = Rng::for_target(opts.seed, target.name);
    let mut corpus = Corpus::new(opts.max_corpus.max(seeds.len()));
    let mut failures: Vec<Failure> = Vec::new();
    let mut by_message: HashMap<String, usize> = HashMap::new();
    let mut report = TargetReport {
        name: target.name,
        inputs: 0,
        secs: 0.0,
        corpus: 0,
        outcomes: 0,
        peak_alloc: 0,
        slowest_s: 0.0,
        failures: Vec::new(),
    };
    let started = Instant::now();
    let mut last_progress = Instant::now();
    let mut record = |input: &[u8], failure: (FailureKind, String), failures: &mut Vec<Failure>| {
        let (kind, message) = failure;
        let key = crate::engine::normalise(&message);
        let i = *by_message.entry(key).or_insert_with(|| {
            failures.push(Failure { kind, message: message.clone(), saved: None, count: 0 });
            failures.len() - 1
        });
        let f = &mut failures[i];
        f.count += 1;
        if f.count <= SAVED_PER_FAILURE {
            let saved = save_input(&opts.crash_dir, target.name, input);
            if opts.verbose {
                let at = match &saved {
                    Ok(p) => p.display().to_string(),
                    Err(e) => format!("(not saved: {e})"),
                };
                eprintln!(
                    "[fuzz] {}: FAILURE ({kind:?}): {message}\n[fuzz]   input of {} bytes saved as {at}",
                    target.name,
                    input.len()
                );
            }
            if f.saved.is_none() {
                f.saved = saved.ok();
            }
        }
    };

    for seed in seeds {
        let mut outcome = Outcome::default();
        let (result, secs, peak) = guarded(target, &seed, &mut outcome, opts);
        report.inputs += 1;
        report.slowest_s = report.slowest_s.max(secs);
        report.peak_alloc = report.peak_alloc.max(peak);
        if let Err(f) = result {
            record(&seed, f, &mut failures);
        }
        corpus.add_seed(seed, &outcome);
    }

    let mut buf = Vec::new();
    let mut outcome = Outcome::default();
    for i in 0..opts.inputs {
        let parent = rng.below(corpus.len());
        let other = rng.below(corpus.len());
        {
            let mut m = Mutator { rng: &mut rng, dict: &dict, max_len };
            match target.mutate {
                Some(custom) => custom(&mut m, corpus.get(parent), corpus.get(other), &mut buf),
                None => m.mutate(corpus.get(parent), corpus.get(other), target.kind, &mut buf),
            }
        }
        outcome.clear();
        let (result, secs, peak) = guarded(target, &buf, &mut outcome, opts);
        report.inputs += 1;
        report.slowest_s = report.slowest_s.max(secs);
        report.peak_alloc = report.peak_alloc.max(peak);
        match result {
            Err(f) => record(&buf, f, &mut failures),
            Ok(()) => {
                if corpus.offer(&buf, &outcome)
                    && let Some(dir) = &opts.corpus_dir
                {
                    let _ = save_input(dir, target.name, &buf);
                }
            }
        }
        if failures.len() >= MAX_DISTINCT_FAILURES {
            eprintln!("[fuzz] {}: {MAX_DISTINCT_FAILURES} distinct failures, stopping this target", target.name);
            break;
        }
        if i % 256 == 255 {
            if opts.max_time.is_some_and(|t| started.elapsed() >= t) {
                break;
            }
            if let Some(every) = opts.progress
                && last_progress.elapsed() >= every
            {
                last_progress = Instant::now();
                let secs = started.elapsed().as_secs_f64();
                eprintln!(
                    "[fuzz] {}: {} / {} inputs, {:.0} inputs/s, corpus {}, outcomes {}, failures {}",
                    target.name,
                    report.inputs,
                    opts.inputs,
                    report.inputs as f64 / secs,
                    corpus.len(),
                    corpus.outcomes(),
                    failures.iter().map(|f| f.count).sum::<u64>()
                );
            }
        }
    }
    report.secs = started.elapsed().as_secs_f64();
    report.corpus = corpus.len();
    report.outcomes = corpus.outcomes();
    report.failures = failures;
    Ok(report)
}

/// Every file of `dir` (none if it does not exist), in name order.
pub fn read_dir_inputs(dir: &Path) -> Result<Vec<Vec<u8>>, String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.is_file()).collect();
    paths.sort();
    paths.iter().map(|p| std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))).collect()
}

/// The summary table.
pub fn summary_table(reports: &[TargetReport]) -> String {
    use std::fmt::Write as _;
    let w = reports.iter().map(|r| r.name.len()).max().unwrap_or(6).max(6);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<w$}  {:>10}  {:>9}  {:>7}  {:>8}  {:>10}  {:>9}  {:>8}",
        "target", "inputs", "inputs/s", "corpus", "outcomes", "peak alloc", "slowest", "failures"
    );
    for r in reports {
        let _ = writeln!(
            s,
            "{:<w$}  {:>10}  {:>9.0}  {:>7}  {:>8}  {:>10}  {:>7.1}ms  {:>8}",
            r.name,
            r.inputs,
            r.rate(),
            r.corpus,
            r.outcomes,
            human_bytes(r.peak_alloc),
            r.slowest_s * 1e3,
            r.failed_inputs()
        );
    }
    for r in reports {
        for f in &r.failures {
            let _ = writeln!(
                s,
                "FAILED {} ({:?}, {} inputs): {}{}",
                r.name,
                f.kind,
                f.count,
                f.message,
                f.saved.as_ref().map(|p| format!("\n  saved: {}", p.display())).unwrap_or_default()
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn run_queue_time_is_not_a_hang_but_cpu_and_sleep_are() {
        let at = |cpu_ns, queued_ns| Some(Sched { cpu_ns, queued_ns });
        let start = at(5 * S, 2 * S);
        // The saved false hang: 0.2 s of CPU in 10.05 s, the rest in the run queue.
        assert!(!is_hang(10_050_000_000, S, start, at(5 * S + S / 5, 2 * S + 9_850_000_000)));
        assert!(is_hang(1_200_000_000, S, start, at(5 * S + 1_100_000_000, 2 * S)), "CPU over the limit");
        assert!(is_hang(10_600_000_000, S, start, at(5 * S + S / 10, 2 * S)), "asleep 10.5 s");
        assert!(!is_hang(9 * S, S, start, at(5 * S + S / 10, 2 * S)), "asleep 8.9 s: not yet");
        assert!(is_hang(S + 1, S, None, None) && !is_hang(S, S, None, None), "without /proc: wall time");
    }

    #[test]
    fn the_scheduler_counts_this_threads_cpu_time() {
        let Some(dir) = own_thread_dir() else {
            eprintln!("no /proc/thread-self here: nothing to check");
            return;
        };
        let a = thread_sched(&dir).expect("readable");
        let t = std::time::Instant::now();
        let mut x = 0u64;
        while t.elapsed() < Duration::from_millis(60) {
            x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1));
        }
        let b = thread_sched(&dir).expect("readable");
        // On the CPU or queued for it for the whole busy loop (stat's ticks: 10 ms).
        let busy = (b.cpu_ns - a.cpu_ns) + (b.queued_ns - a.queued_ns);
        assert!(busy >= 40_000_000, "{a:?} -> {b:?}");
    }
}
