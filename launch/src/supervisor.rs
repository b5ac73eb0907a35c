//! Running a graph: the run directory, the node processes, their logs, respawns and
//! shutdown.
//!
//! Stopping: when the graph is done (every `ends_graph` node exited 0) or failed (a
//! required node failed for good), the nodes are stopped one at a time in reverse start
//! order, each with SIGINT and, if it is still there `grace_period_s` later, SIGKILL;
//! the next one is signalled once the previous one is gone. The nodes started first
//! (the recorder) thus keep receiving until every other node has exited. On SIGINT or
//! SIGTERM to seg-launch every node gets SIGINT at once (a second one: SIGKILL at once).
//!
//! Every node runs in its own process group (so a terminal's Ctrl-C reaches only the
//! launcher, which forwards it, and a node's own children are signalled with it) and
//! with a parent-death signal of SIGKILL (so nothing survives a launcher that is itself
//! killed).
//!
//! One current-thread tokio runtime, on the thread that calls [`Supervisor::run`],
//! drives everything: per node run, one task waits for the exit (`tokio::process`) and
//! two copy its stdout and stderr; exits and interrupts come through one channel, and
//! the main loop `select!`s on it and on the next timer (a grace period, a respawn
//! delay). All state lives in the [`Supervisor`]; there are no helper threads.

use std::collections::{BTreeMap, VecDeque};
use std::fmt::{self, Write as _};
use std::io;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;
use tokio::runtime::Runtime;
use tokio::sync::mpsc::{self, UnboundedReceiver, UnboundedSender};
use tokio::task::JoinHandle;

use crate::graph::Graph;
use crate::output::{self, Console, NodeLog, Stream};
use crate::zenoh;

/// How long to wait for processes to be reaped after SIGKILL before giving up on them.
const REAP_TIMEOUT: Duration = Duration::from_secs(5);
/// How long to wait, at the end, for the last output lines of the nodes.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(2);

/// A problem preparing the run directory; nothing has been started.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// A file or directory could not be written.
    #[error("cannot {what} {}: {source}", path.display())]
    Io {
        /// What was being done.
        what: &'static str,
        /// On which path.
        path: PathBuf,
        /// Why it failed.
        source: io::Error,
    },
    /// No loopback port could be allocated.
    #[error("cannot allocate loopback ports for zenoh: {0}")]
    Ports(io::Error),
    /// The supervisor's event loop (a tokio runtime) could not be created.
    #[error("cannot create the supervisor's event loop: {0}")]
    Runtime(io::Error),
    /// A TOML file could not be rendered.
    #[error("cannot write {what} as TOML: {source}")]
    Toml {
        /// Which file.
        what: String,
        /// Why.
        source: toml::ser::Error,
    },
}

/// One node, ready to start: its full command line and the files it needs.
#[derive(Debug, Clone)]
pub struct NodePlan {
    /// Node name.
    pub name: String,
    /// The program to run.
    pub program: PathBuf,
    /// Its arguments: the graph's `args`, then the common node flags.
    pub args: Vec<String>,
    /// Extra environment.
    pub env: BTreeMap<String, String>,
    /// `{run_dir}/logs/{node}.log`.
    pub log_path: PathBuf,
    /// `{run_dir}/params/{node}.toml`.
    pub params_path: PathBuf,
    /// `{run_dir}/zenoh/{node}.json5`.
    pub zenoh_path: PathBuf,
    /// The zenoh endpoint this node listens on (peer mode).
    pub listen: Option<String>,
    /// Text of the params file.
    pub params_text: String,
    /// Text of the zenoh config file.
    pub zenoh_text: String,
}

/// A resolved graph with its ports chosen and every command line built.
#[derive(Debug, Clone)]
pub struct LaunchPlan {
    /// The graph.
    pub graph: Graph,
    /// One entry per node, in file order (`graph.start_order` gives the start order).
    pub nodes: Vec<NodePlan>,
}

impl LaunchPlan {
    /// Chooses the zenoh ports and builds every node's command line.
    pub fn new(graph: Graph) -> Result<Self, SetupError> {
        let ports = zenoh::allocate_ports(&graph).map_err(SetupError::Ports)?;
        let run_dir = graph.graph.run_dir.clone();
        let mut nodes = Vec::with_capacity(graph.nodes.len());
        for (i, node) in graph.nodes.iter().enumerate() {
            let params_path = run_dir.join("params").join(format!("{}.toml", node.name));
            let zenoh_path = run_dir.join("zenoh").join(format!("{}.json5", node.name));
            let mut args = node.args.clone();
            if node.pass_common_args {
                args.extend([
                    "--namespace".to_owned(),
                    node.namespace.clone(),
                    "--zenoh-config".to_owned(),
                    zenoh_path.display().to_string(),
                    "--params".to_owned(),
                    params_path.display().to_string(),
                ]);
                for (from, to) in &node.remaps {
                    args.extend(["--remap".to_owned(), format!("{from}={to}")]);
                }
            }
            let params_text = toml::to_string(&node.params)
                .map_err(|source| SetupError::Toml { what: format!("the params of node `{}`", node.name), source })?;
            nodes.push(NodePlan {
                name: node.name.clone(),
                program: PathBuf::from(&node.executable),
                args,
                env: node.env.clone(),
                log_path: run_dir.join("logs").join(format!("{}.log", node.name)),
                params_path,
                zenoh_path,
                listen: ports.get(i).copied().flatten().map(zenoh::loopback_endpoint),
                params_text,
                zenoh_text: zenoh::node_config_text(&graph, i, &ports),
            });
        }
        Ok(Self { graph, nodes })
    }

    /// Creates the run directory (`logs/`, `params/`, `zenoh/`) and writes
    /// `graph.toml`, every params file and every zenoh config.
    pub fn write_files(&self) -> Result<(), SetupError> {
        let run_dir = &self.graph.graph.run_dir;
        if run_dir.join("graph.toml").exists() {
            tracing::warn!(
                "{} holds an earlier run: its logs, params and zenoh configs are overwritten",
                run_dir.display()
            );
        }
        // Several worlds: `{run_dir}` of world k's nodes is `w{k}` in the run directory.
        let worlds: std::collections::BTreeSet<u32> = self.graph.nodes.iter().filter_map(|n| n.world).collect();
        let world_dirs = worlds.into_iter().map(|k| format!("w{k}"));
        for sub in ["logs", "params", "zenoh"].into_iter().map(str::to_owned).chain(world_dirs) {
            let dir = run_dir.join(sub);
            std::fs::create_dir_all(&dir).map_err(|source| SetupError::Io { what: "create", path: dir, source })?;
        }
        let graph_toml =
            self.graph.to_toml().map_err(|source| SetupError::Toml { what: "graph.toml".into(), source })?;
        let header = "# The effective graph of this run (after --set and defaults), written by seg-launch.\n\
                      # It is itself a graph file: `seg-launch graph.toml` runs it again.\n\n";
        write(&run_dir.join("graph.toml"), &format!("{header}{graph_toml}"))?;
        for n in &self.nodes {
            write(&n.params_path, &n.params_text)?;
            write(&n.zenoh_path, &n.zenoh_text)?;
        }
        Ok(())
    }

    /// A node's command line as a shell would need it typed.
    pub fn command_line(&self, index: usize) -> String {
        let Some(n) = self.nodes.get(index) else {
            return String::new();
        };
        let mut parts: Vec<String> = n.env.iter().map(|(k, v)| format!("{k}={}", shell_quote(v))).collect();
        parts.push(shell_quote(&n.program.display().to_string()));
        parts.extend(n.args.iter().map(|a| shell_quote(a)));
        parts.join(" ")
    }

    /// What `--dry-run` prints: the run directory and every command in start order.
    pub fn describe(&self) -> String {
        let mut s = format!("graph `{}`: run dir {}\n", self.graph.graph.name, self.graph.graph.run_dir.display());
        for &i in &self.graph.start_order {
            let n = &self.nodes[i];
            let node = &self.graph.nodes[i];
            let mut flags = Vec::new();
            if node.required {
                flags.push("required".to_owned());
            }
            if node.ends_graph {
                flags.push("ends_graph".to_owned());
            }
            if node.respawn.max_retries > 0 {
                flags.push(format!("respawn {}x after {} s", node.respawn.max_retries, node.respawn.delay_s));
            }
            if let Some(l) = &n.listen {
                flags.push(format!("zenoh listen {l}"));
            }
            let _ = writeln!(s, "[{}] ({})\n  {}", n.name, flags.join(", "), self.command_line(i));
        }
        s
    }
}

fn write(path: &Path, text: &str) -> Result<(), SetupError> {
    std::fs::write(path, text).map_err(|source| SetupError::Io { what: "write", path: path.to_path_buf(), source })
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// How a node process ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ExitKind {
    /// It exited with this code.
    Code(i32),
    /// A signal ended it.
    Signal(i32),
    /// It could not be started.
    SpawnFailed(String),
    /// Waiting for it failed (should not happen).
    WaitFailed(String),
}

impl ExitKind {
    /// Exit code 0.
    pub fn success(&self) -> bool {
        *self == Self::Code(0)
    }

    fn from_status(status: ExitStatus) -> Self {
        match (status.code(), status.signal()) {
            (Some(c), _) => Self::Code(c),
            (None, Some(s)) => Self::Signal(s),
            (None, None) => Self::WaitFailed(format!("{status}")),
        }
    }

    /// Whether this is how a node ends when asked to stop: exit 0, or the SIGINT or
    /// SIGTERM itself.
    fn clean_stop(&self) -> bool {
        match self {
            Self::Code(0) => true,
            Self::Signal(s) => *s == Signal::SIGINT as i32 || *s == Signal::SIGTERM as i32,
            _ => false,
        }
    }
}

impl fmt::Display for ExitKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Code(c) => write!(f, "exit code {c}"),
            Self::Signal(s) => write!(f, "killed by {}", signal_name(*s)),
            Self::SpawnFailed(e) => write!(f, "could not start: {e}"),
            Self::WaitFailed(e) => write!(f, "lost: {e}"),
        }
    }
}

/// `SIGINT` for 2, `signal 99` for unknown numbers.
pub fn signal_name(s: i32) -> String {
    Signal::try_from(s).map_or_else(|_| format!("signal {s}"), |sig| sig.as_str().to_owned())
}

/// Why the graph stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Done: a node with `ends_graph` exited 0 (named), or every node exited by itself.
    Completed {
        /// The `ends_graph` node that ended it, if any.
        ended_by: Option<String>,
    },
    /// A required node failed for good (after its restarts), or did not shut down
    /// cleanly after the graph was done.
    Failed {
        /// The node.
        node: String,
        /// How it ended.
        status: ExitKind,
        /// Restarts it had.
        restarts: u32,
        /// Whether it failed while the graph was shutting down after completing.
        during_shutdown: bool,
    },
    /// seg-launch got SIGINT or SIGTERM.
    Interrupted {
        /// The signal number.
        signal: i32,
    },
}

impl Outcome {
    /// The exit code of seg-launch: 0 done, 1 a required node failed, 130 interrupted.
    pub fn exit_code(&self) -> i32 {
        match self {
            Self::Completed { .. } => 0,
            Self::Failed { .. } => 1,
            Self::Interrupted { .. } => 130,
        }
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Completed { ended_by: Some(n) } => write!(f, "done: `{n}` ended the graph"),
            Self::Completed { ended_by: None } => write!(f, "done: every node exited"),
            Self::Failed { node, status, restarts, during_shutdown } => {
                if *during_shutdown {
                    write!(f, "failed: required node `{node}` did not shut down cleanly: {status}")
                } else {
                    write!(f, "failed: required node `{node}` failed: {status}")?;
                    if *restarts > 0 {
                        write!(f, " (after {restarts} restarts)")?;
                    }
                    Ok(())
                }
            }
            Self::Interrupted { signal } => write!(f, "interrupted by {}", signal_name(*signal)),
        }
    }
}

/// What happened to one node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeReport {
    /// Node name.
    pub name: String,
    /// How its last run ended; `None` if it was never started.
    pub status: Option<ExitKind>,
    /// How many times it was restarted.
    pub restarts: u32,
    /// Whether the launcher asked it to stop (SIGINT).
    pub stopped: bool,
    /// Whether it had to be killed (SIGKILL) after the grace period.
    pub killed: bool,
    /// Whether it was still not reaped when the launcher gave up waiting.
    pub lost: bool,
    /// Its log file.
    pub log: PathBuf,
    /// Pids of every run of it (for tests and post-mortems).
    pub pids: Vec<u32>,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunReport {
    /// Graph name.
    pub graph: String,
    /// Why it stopped.
    pub outcome: Outcome,
    /// Every node, in file order.
    pub nodes: Vec<NodeReport>,
}

impl RunReport {
    /// The exit code of seg-launch for this run.
    pub fn exit_code(&self) -> i32 {
        self.outcome.exit_code()
    }
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "graph `{}` {}", self.graph, self.outcome)?;
        let width = self.nodes.iter().map(|n| n.name.len()).max().unwrap_or(4).max(4);
        let rows: Vec<(String, String)> = self
            .nodes
            .iter()
            .map(|n| {
                let mut status = n.status.as_ref().map_or_else(|| "not started".to_owned(), ToString::to_string);
                if n.killed {
                    status.push_str(" (SIGKILL after the grace period)");
                } else if n.stopped {
                    status.push_str(" (stopped)");
                }
                if n.lost {
                    status.push_str(" (not reaped)");
                }
                (n.name.clone(), status)
            })
            .collect();
        let swidth = rows.iter().map(|r| r.1.len()).max().unwrap_or(6).max(6);
        writeln!(f, "  {:width$}  {:swidth$}  restarts  log", "node", "status")?;
        for (n, (name, status)) in self.nodes.iter().zip(&rows) {
            writeln!(f, "  {name:width$}  {status:swidth$}  {:<8}  {}", n.restarts, n.log.display())?;
        }
        Ok(())
    }
}

enum Event {
    Exited { index: usize, generation: u64, status: ExitKind },
    Interrupt(i32),
}

/// A handle that stops a running [`Supervisor`] as SIGINT/SIGTERM would (the binary
/// connects its signal handlers to it).
#[derive(Debug, Clone)]
pub struct StopHandle(UnboundedSender<Event>);

impl fmt::Debug for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Exited { index, status, .. } => write!(f, "Exited({index}, {status})"),
            Self::Interrupt(s) => write!(f, "Interrupt({s})"),
        }
    }
}

impl StopHandle {
    /// Stops the graph: SIGINT to every node, SIGKILL after the grace period, outcome
    /// [`Outcome::Interrupted`]. A second call during the grace period kills at once.
    pub fn interrupt(&self, signal: i32) {
        // The supervisor may be gone already; then there is nothing to stop.
        let _ = self.0.send(Event::Interrupt(signal));
    }
}

#[derive(Debug)]
struct Slot {
    generation: u64,
    /// Process (group) id while running.
    pid: Option<Pid>,
    pids: Vec<u32>,
    restarts: u32,
    last: Option<ExitKind>,
    respawn_at: Option<Instant>,
    /// SIGINT sent; SIGKILL at `kill_at`.
    stopped: bool,
    kill_at: Option<Instant>,
    /// SIGKILL sent; given up on at `give_up_at`.
    killed: bool,
    give_up_at: Option<Instant>,
    /// Not reaped even after SIGKILL (e.g. stuck in the kernel); no longer waited for.
    lost: bool,
    log: Arc<NodeLog>,
    readers: Vec<JoinHandle<()>>,
}

impl Slot {
    fn running(&self) -> bool {
        self.pid.is_some() && !self.lost
    }
}

/// How the nodes are being stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopMode {
    /// The graph is done or failed: one node at a time in reverse start order, each
    /// after the previous one exited, so the nodes started first (the recorder) see
    /// everything the others publish until they are gone.
    Ordered,
    /// seg-launch was interrupted: SIGINT to every node at once.
    AllAtOnce,
}

/// Runs one [`LaunchPlan`] to its end.
#[derive(Debug)]
pub struct Supervisor {
    plan: LaunchPlan,
    console: Arc<Console>,
    /// Taken by [`Supervisor::run`].
    runtime: Option<Runtime>,
    tx: UnboundedSender<Event>,
    rx: UnboundedReceiver<Event>,
    slots: Vec<Slot>,
    outcome: Option<Outcome>,
    /// `Some` once stopping.
    mode: Option<StopMode>,
    /// Nodes still to be stopped, in stop order (ordered mode).
    stop_queue: VecDeque<usize>,
}

impl Supervisor {
    /// Opens every node's log file (the run directory must exist: see
    /// [`LaunchPlan::write_files`]).
    pub fn new(plan: LaunchPlan, console: Arc<Console>) -> Result<Self, SetupError> {
        let runtime =
            tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(SetupError::Runtime)?;
        let (tx, rx) = mpsc::unbounded_channel();
        let width = plan.nodes.iter().map(|n| n.name.len() + 2).max().unwrap_or(0);
        let slots = plan
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let log = NodeLog::create(&n.log_path, console.prefix(&n.name, i, width))
                    .map_err(|source| SetupError::Io { what: "create", path: n.log_path.clone(), source })?;
                Ok(Slot {
                    generation: 0,
                    pid: None,
                    pids: Vec::new(),
                    restarts: 0,
                    last: None,
                    respawn_at: None,
                    stopped: false,
                    kill_at: None,
                    killed: false,
                    give_up_at: None,
                    lost: false,
                    log: Arc::new(log),
                    readers: Vec::new(),
                })
            })
            .collect::<Result<Vec<_>, SetupError>>()?;
        Ok(Self {
            plan,
            console,
            runtime: Some(runtime),
            tx,
            rx,
            slots,
            outcome: None,
            mode: None,
            stop_queue: VecDeque::new(),
        })
    }

    /// A handle to interrupt the run from another thread or a signal handler.
    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.tx.clone())
    }

    /// Starts the nodes in order and supervises them until the graph ends. Must be
    /// called on a thread that outlives the nodes (their parent-death signal is tied
    /// to it), e.g. the main thread.
    pub fn run(mut self) -> RunReport {
        let Some(runtime) = self.runtime.take() else {
            unreachable!("`run` takes the supervisor by value and is the only taker of its runtime")
        };
        let report = runtime.block_on(async {
            self.supervise().await;
            self.finish().await
        });
        // The tasks still there (output of a node's orphaned children, the wait of a
        // node given up on) are dropped; the nodes' process groups were killed.
        runtime.shutdown_timeout(Duration::ZERO);
        report
    }

    async fn supervise(&mut self) {
        let order = self.plan.graph.start_order.clone();
        for index in order {
            // Let the tasks of the nodes started so far report (an immediate failure
            // stops the start-up), then handle what came in.
            tokio::task::yield_now().await;
            while let Ok(event) = self.rx.try_recv() {
                self.handle(event);
            }
            if self.outcome.is_some() {
                break;
            }
            self.spawn(index);
        }
        while !self.finished() {
            let wake = self.next_deadline().unwrap_or_else(|| Instant::now() + Duration::from_hours(1));
            let event = tokio::select! {
                event = self.rx.recv() => event,
                () = tokio::time::sleep_until(wake.into()) => None,
            };
            if let Some(event) = event {
                self.handle(event);
            }
            self.on_timers(Instant::now());
        }
    }

    fn finished(&self) -> bool {
        let running = self.slots.iter().any(Slot::running);
        let pending = self.slots.iter().any(|s| s.respawn_at.is_some());
        !running && (self.outcome.is_some() || !pending)
    }

    fn next_deadline(&self) -> Option<Instant> {
        self.slots
            .iter()
            .flat_map(|s| {
                let respawn = s.respawn_at;
                let kill = s.kill_at.filter(|_| s.running() && !s.killed);
                let give_up = s.give_up_at.filter(|_| s.running());
                [respawn, kill, give_up]
            })
            .flatten()
            .min()
    }

    fn on_timers(&mut self, now: Instant) {
        for (slot, node) in self.slots.iter_mut().zip(&self.plan.nodes) {
            if !slot.running() {
                continue;
            }
            if !slot.killed && slot.kill_at.is_some_and(|t| t <= now) {
                kill(slot, &node.name, "the grace period is over", now);
            } else if slot.give_up_at.is_some_and(|t| t <= now) {
                tracing::error!("`{}` was not reaped after SIGKILL; giving up on it", node.name);
                slot.log.note("not reaped after SIGKILL; seg-launch gives up on it");
                slot.lost = true;
            }
        }
        if self.outcome.is_none() {
            let due: Vec<usize> =
                (0..self.slots.len()).filter(|&i| self.slots[i].respawn_at.is_some_and(|t| t <= now)).collect();
            for i in due {
                self.slots[i].respawn_at = None;
                self.spawn(i);
            }
        }
        self.advance_stop(now);
    }

    fn handle(&mut self, event: Event) {
        match event {
            Event::Exited { index, generation, status } => {
                if self.slots[index].generation == generation {
                    self.on_exit(index, status);
                }
            }
            Event::Interrupt(signal) => {
                let name = signal_name(signal);
                match self.mode {
                    None => {
                        tracing::warn!("got {name}: stopping every node");
                        self.begin_stop(Outcome::Interrupted { signal }, StopMode::AllAtOnce);
                    }
                    Some(StopMode::Ordered) => {
                        tracing::warn!("got {name}: stopping every node at once");
                        self.outcome = Some(Outcome::Interrupted { signal });
                        self.mode = Some(StopMode::AllAtOnce);
                        self.advance_stop(Instant::now());
                    }
                    Some(StopMode::AllAtOnce) => {
                        let now = Instant::now();
                        for (slot, node) in self.slots.iter_mut().zip(&self.plan.nodes) {
                            if slot.running() && !slot.killed {
                                kill(slot, &node.name, &format!("got {name} again"), now);
                            }
                        }
                    }
                }
            }
        }
    }

    fn spawn(&mut self, index: usize) {
        let node = &self.plan.nodes[index];
        let slot = &mut self.slots[index];
        slot.generation += 1;
        let generation = slot.generation;
        if slot.restarts > 0 {
            slot.log
                .note(&format!("restart {} of {}", slot.restarts, self.plan.graph.nodes[index].respawn.max_retries));
        }
        let mut cmd = Command::new(&node.program);
        cmd.args(&node.args)
            .envs(&node.env)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0);
        die_with_parent(&mut cmd);
        let mut child = match tokio::process::Command::from(cmd).spawn() {
            Ok(child) => child,
            Err(e) => {
                tracing::error!("cannot start `{}` ({}): {e}", node.name, node.program.display());
                self.on_exit(index, ExitKind::SpawnFailed(e.to_string()));
                return;
            }
        };
        let Some(pid) = child.id() else {
            // Only a child already reaped has no id; this one was not polled yet.
            self.on_exit(index, ExitKind::WaitFailed("no process id right after the start".to_owned()));
            return;
        };
        tracing::info!("started `{}` (pid {pid})", node.name);
        slot.log.note(&format!("started pid {pid}: {}", self.plan.command_line(index)));
        slot.pid = Some(Pid::from_raw(pid as i32));
        slot.pids.push(pid);
        slot.stopped = false;
        slot.killed = false;
        slot.kill_at = None;
        slot.give_up_at = None;
        slot.readers.retain(|h| !h.is_finished());
        if let Some(out) = child.stdout.take() {
            let (log, console) = (slot.log.clone(), self.console.clone());
            slot.readers.push(tokio::spawn(async move {
                output::pump(out, Stream::Stdout, &log, &console).await;
            }));
        }
        if let Some(err) = child.stderr.take() {
            let (log, console) = (slot.log.clone(), self.console.clone());
            slot.readers.push(tokio::spawn(async move {
                output::pump(err, Stream::Stderr, &log, &console).await;
            }));
        }
        let tx = self.tx.clone();
        tokio::spawn(async move {
            let status = match child.wait().await {
                Ok(s) => ExitKind::from_status(s),
                Err(e) => ExitKind::WaitFailed(e.to_string()),
            };
            // The supervisor may have given up on this node already.
            let _ = tx.send(Event::Exited { index, generation, status });
        });
    }

    fn on_exit(&mut self, index: usize, status: ExitKind) {
        let node = &self.plan.graph.nodes[index];
        let slot = &mut self.slots[index];
        if let Some(pid) = slot.pid.take() {
            // Whatever the node left behind in its process group goes with it.
            signal_group(pid, Signal::SIGKILL);
        }
        slot.lost = false;
        slot.log.note(&format!("exited: {status}"));
        slot.last = Some(status.clone());
        if let Some(outcome) = &self.outcome {
            let clean = status.clean_stop() && !slot.killed;
            if matches!(outcome, Outcome::Completed { .. }) && node.required && !clean {
                tracing::error!("required node `{}` did not shut down cleanly: {status}", node.name);
                self.outcome = Some(Outcome::Failed {
                    node: node.name.clone(),
                    status,
                    restarts: slot.restarts,
                    during_shutdown: true,
                });
            } else {
                tracing::info!("`{}` stopped: {status}", node.name);
            }
            self.advance_stop(Instant::now());
            return;
        }
        if status.success() {
            tracing::info!("`{}` exited: {status}", node.name);
            if node.ends_graph {
                let name = node.name.clone();
                // Several worlds: done when every world's episode source has finished.
                let all_done = self
                    .plan
                    .graph
                    .nodes
                    .iter()
                    .zip(&self.slots)
                    .filter(|(n, _)| n.ends_graph)
                    .all(|(_, s)| s.pid.is_none() && s.last.as_ref().is_some_and(ExitKind::success));
                if all_done {
                    self.begin_stop(Outcome::Completed { ended_by: Some(name) }, StopMode::Ordered);
                } else {
                    tracing::info!("`{name}` is done; waiting for the other `ends_graph` nodes");
                }
            }
            return;
        }
        if slot.restarts < node.respawn.max_retries {
            slot.restarts += 1;
            tracing::warn!(
                "`{}` failed: {status}; restart {} of {} in {} s",
                node.name,
                slot.restarts,
                node.respawn.max_retries,
                node.respawn.delay_s
            );
            slot.respawn_at = Some(Instant::now() + Duration::from_secs_f64(node.respawn.delay_s));
            return;
        }
        if node.required {
            tracing::error!("required node `{}` failed: {status}", node.name);
            let outcome =
                Outcome::Failed { node: node.name.clone(), status, restarts: slot.restarts, during_shutdown: false };
            self.begin_stop(outcome, StopMode::Ordered);
        } else {
            tracing::warn!("`{}` failed: {status}; it is not required, the graph goes on", node.name);
        }
    }

    fn begin_stop(&mut self, outcome: Outcome, mode: StopMode) {
        let grace = self.plan.graph.graph.grace_period_s;
        let running = self.slots.iter().filter(|s| s.running()).count();
        let how = match mode {
            StopMode::Ordered => "one by one in reverse start order",
            StopMode::AllAtOnce => "all at once",
        };
        tracing::info!("{outcome}; stopping {running} running node(s) {how}: SIGINT, SIGKILL after {grace} s");
        self.outcome = Some(outcome);
        self.mode = Some(mode);
        self.stop_queue = self.plan.graph.start_order.iter().rev().copied().collect();
        for slot in &mut self.slots {
            slot.respawn_at = None;
        }
        self.advance_stop(Instant::now());
    }

    /// Sends the SIGINTs that are due: every running node (all at once), or the next
    /// running node of the queue once the one before it is gone (ordered).
    fn advance_stop(&mut self, now: Instant) {
        let Some(mode) = self.mode else {
            return;
        };
        let grace = Duration::from_secs_f64(self.plan.graph.graph.grace_period_s);
        match mode {
            StopMode::AllAtOnce => {
                for slot in &mut self.slots {
                    if slot.running() && !slot.stopped {
                        interrupt(slot, now + grace);
                    }
                }
            }
            StopMode::Ordered => {
                while let Some(&i) = self.stop_queue.front() {
                    let slot = &mut self.slots[i];
                    if !slot.running() {
                        self.stop_queue.pop_front();
                        continue;
                    }
                    if !slot.stopped {
                        interrupt(slot, now + grace);
                    }
                    break;
                }
            }
        }
    }

    async fn finish(&mut self) -> RunReport {
        let outcome = self.outcome.clone().unwrap_or(Outcome::Completed { ended_by: None });
        // Let the stream readers copy the last lines before the report is printed. A
        // stream still open at the deadline (a child of the node holds it) is left; a
        // panicking reader only loses its own output.
        let deadline = tokio::time::Instant::now() + DRAIN_TIMEOUT;
        for slot in &mut self.slots {
            for reader in std::mem::take(&mut slot.readers) {
                let _ = tokio::time::timeout_at(deadline, reader).await;
            }
        }
        let nodes = self
            .slots
            .iter()
            .zip(&self.plan.nodes)
            .map(|(s, n)| NodeReport {
                name: n.name.clone(),
                status: s.last.clone(),
                restarts: s.restarts,
                stopped: s.stopped,
                killed: s.killed,
                lost: s.lost,
                log: n.log_path.clone(),
                pids: s.pids.clone(),
            })
            .collect();
        RunReport { graph: self.plan.graph.graph.name.clone(), outcome, nodes }
    }
}

fn interrupt(slot: &mut Slot, kill_at: Instant) {
    if let Some(pid) = slot.pid {
        slot.stopped = true;
        slot.kill_at = Some(kill_at);
        slot.log.note("sending SIGINT");
        signal_group(pid, Signal::SIGINT);
    }
}

fn kill(slot: &mut Slot, name: &str, why: &str, now: Instant) {
    if let Some(pid) = slot.pid {
        tracing::warn!("{why}: killing `{name}` (SIGKILL)");
        slot.killed = true;
        slot.give_up_at = Some(now + REAP_TIMEOUT);
        slot.log.note(&format!("{why}: sending SIGKILL"));
        signal_group(pid, Signal::SIGKILL);
    }
}

impl Drop for Supervisor {
    /// No node outlives its supervisor, even on a panic.
    fn drop(&mut self) {
        for slot in &self.slots {
            if let Some(pid) = slot.pid {
                signal_group(pid, Signal::SIGKILL);
            }
        }
    }
}

fn signal_group(pid: Pid, signal: Signal) {
    match killpg(pid, signal) {
        Ok(()) | Err(Errno::ESRCH) => {}
        Err(e) => tracing::warn!("cannot send {signal} to process group {pid}: {e}"),
    }
}

/// Asks the kernel to SIGKILL the child when the thread that started it (the
/// supervisor's) ends, so that no node survives a launcher killed with SIGKILL.
#[allow(unsafe_code)] // The launcher's only unsafe block: `pre_exec` is unsafe by contract.
fn die_with_parent(cmd: &mut Command) {
    let parent = nix::unistd::getpid();
    // SAFETY: the closure runs in the forked child before exec. It makes two
    // async-signal-safe system calls (prctl, getppid), allocates nothing, and touches no
    // lock or state shared with other threads of the parent.
    unsafe {
        cmd.pre_exec(move || {
            nix::sys::prctl::set_pdeathsig(Signal::SIGKILL).map_err(|e| io::Error::from_raw_os_error(e as i32))?;
            // The launcher died between fork and prctl: do not run orphaned.
            if nix::unistd::getppid() != parent {
                return Err(io::Error::from_raw_os_error(Errno::ESRCH as i32));
            }
            Ok(())
        });
    }
}
