//! Harness of the end-to-end tests and the graph benchmark: find the node binaries,
//! start a graph of real processes on loopback, and probe it from a zenoh session of
//! the test's own.
//!
//! Binaries: `env!("CARGO_BIN_EXE_...")` exists only inside the package that owns the
//! binary, so [`node_binaries`] takes them from the profile directory beside the running
//! executable (`target/<profile>/deps/<test>` -> `target/<profile>/seg-sim`). It never
//! builds them: a `cargo build -p ...` of a subset of packages resolves features
//! differently and rebuilds zenoh and most dependencies while the tests' clocks run.
//! The workspace build makes them (`cargo build --workspace --all-targets`, which
//! `scripts/setup.sh` runs; `cargo test --workspace` builds them too, for each package's
//! own integration tests). A missing binary is an error naming the command that builds
//! it. After editing a node, `cargo test -p seg-e2e-tests` alone runs the binaries of
//! the last workspace build: run `cargo test --workspace` (or build first).

pub mod memory;
pub mod recorded;

use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Paths of the node executables.
#[derive(Clone, Debug)]
pub struct Binaries {
    pub sim: PathBuf,
    pub lidar: PathBuf,
    pub expert: PathBuf,
    pub launch: PathBuf,
    pub bag: PathBuf,
    pub policy: PathBuf,
}

/// The sim's run summary, written where its `summary_path` param says.
pub fn read_run_summary(path: &Path) -> anyhow::Result<seg_eval::summary::RunSummary> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// A binary of the workspace build, beside the running executable (see the crate docs);
/// an error naming the command that builds it when it is missing.
pub fn workspace_binary(name: &str) -> anyhow::Result<PathBuf> {
    Ok(seg_common::bins::sibling_binary(name)?)
}

/// The node binaries of the workspace build ([`workspace_binary`]).
pub fn node_binaries() -> anyhow::Result<Binaries> {
    Ok(Binaries {
        sim: workspace_binary("seg-sim")?,
        lidar: workspace_binary("seg-lidar")?,
        expert: workspace_binary("seg-expert")?,
        launch: workspace_binary("seg-launch")?,
        bag: workspace_binary("seg-bag")?,
        policy: workspace_binary("seg-policy")?,
    })
}

/// A child process that is killed (SIGKILL) when dropped, with its stderr in a file.
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    /// Starts `program args...`, stdout and stderr into `{dir}/{name}.log`.
    pub fn spawn(name: &str, program: &Path, args: &[String], dir: &Path) -> anyhow::Result<Proc> {
        Self::spawn_in(name, program, args, dir, None)
    }

    /// [`Self::spawn`] with the working directory `cwd` (default: the test's).
    pub fn spawn_in(
        name: &str,
        program: &Path,
        args: &[String],
        dir: &Path,
        cwd: Option<&Path>,
    ) -> anyhow::Result<Proc> {
        let log = dir.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let mut cmd = Command::new(program);
        if let Some(cwd) = cwd {
            cmd.current_dir(cwd);
        }
        let child = cmd
            .args(args)
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        Ok(Proc { name: name.to_owned(), child, log })
    }

    /// Waits for the exit at most `timeout`; `None` if still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> anyhow::Result<Option<std::process::ExitStatus>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait()? {
                return Ok(Some(s));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends SIGINT (clean shutdown) and waits at most `timeout` for the exit.
    pub fn interrupt(&mut self, timeout: Duration) -> anyhow::Result<Option<std::process::ExitStatus>> {
        let _ = Command::new("kill").args(["-INT", &self.child.id().to_string()]).status();
        self.wait_timeout(timeout)
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A graph of sim + lidar + ego expert + ov expert processes on loopback: the sim
/// listens on `endpoint`, the others connect to it (gossip meshes them).
#[derive(Debug)]
pub struct Graph {
    pub endpoint: String,
    pub namespace: String,
    pub sim: Proc,
    pub others: Vec<Proc>,
}

/// What to start.
#[derive(Clone, Debug)]
pub struct GraphSpec {
    pub namespace: String,
    /// `--set` overrides of the sim (`recorder=` is added: no recorder in these graphs).
    pub sim_sets: Vec<String>,
    /// The ego expert's epsilon.
    pub epsilon: f64,
    /// Start the lidar and the two experts (false: the sim alone).
    pub with_nodes: bool,
}

impl Graph {
    /// Starts the graph; logs go to `dir`.
    pub fn start(bins: &Binaries, spec: &GraphSpec, dir: &Path) -> anyhow::Result<Graph> {
        let endpoint = seg_node::free_tcp_endpoint()?;
        let ns = spec.namespace.clone();
        let common = |listen: bool| -> Vec<String> {
            let mut a = vec!["node".to_owned(), "--namespace".to_owned(), ns.clone()];
            if listen {
                a.extend(["--listen".to_owned(), endpoint.clone()]);
            } else {
                a.extend([
                    "--listen".to_owned(),
                    "tcp/127.0.0.1:0".to_owned(),
                    "--connect".to_owned(),
                    endpoint.clone(),
                ]);
            }
            a
        };
        let mut sim_args = common(true);
        for s in std::iter::once("recorder=").chain(spec.sim_sets.iter().map(String::as_str)) {
            sim_args.extend(["--set".to_owned(), s.to_owned()]);
        }
        let sim = Proc::spawn("sim", &bins.sim, &sim_args, dir)?;
        let mut others = Vec::new();
        if spec.with_nodes {
            others.push(Proc::spawn("lidar", &bins.lidar, &common(false), dir)?);
            let mut ego = common(false);
            ego.extend([
                "--agent".to_owned(),
                "ego".to_owned(),
                "--set".to_owned(),
                format!("epsilon={}", spec.epsilon),
            ]);
            others.push(Proc::spawn("ego_expert", &bins.expert, &ego, dir)?);
            let mut ov = common(false);
            ov.extend(["--agent".to_owned(), "ov".to_owned()]);
            others.push(Proc::spawn("ov_expert", &bins.expert, &ov, dir)?);
        }
        Ok(Graph { endpoint, namespace: ns, sim, others })
    }

    /// Args for a probe session of the test connected to this graph.
    pub fn probe_args(&self) -> seg_node::CommonArgs {
        seg_node::CommonArgs::with_endpoints(
            &self.namespace,
            &["tcp/127.0.0.1:0".to_owned()],
            std::slice::from_ref(&self.endpoint),
        )
    }

    /// Waits for the sim to exit (at most `timeout`), then stops the others with SIGINT.
    /// Returns the sim's exit status.
    pub fn finish(&mut self, timeout: Duration) -> anyhow::Result<std::process::ExitStatus> {
        let status = self.sim.wait_timeout(timeout)?;
        for p in &mut self.others {
            let _ = p.interrupt(Duration::from_secs(10));
        }
        match status {
            Some(s) => Ok(s),
            None => bail!("the sim did not finish within {timeout:?}; its log:\n{}", self.sim.log_text()),
        }
    }
}

/// A fresh temporary directory for one test's logs and files.
pub fn temp_dir(name: &str) -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("seg-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
