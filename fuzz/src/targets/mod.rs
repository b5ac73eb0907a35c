//! The fuzz targets: what each feeds the bytes to, its seeds, its dictionary and its
//! oracle. [`all`] lists them; [`find`] selects by name or `prefix*`.

pub mod cdr;
pub mod checkpoint;
pub mod launch;
pub mod mcap;
pub mod selftest;
pub mod set;

use crate::engine::{InputKind, Mutator, Outcome};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where the seeds come from.
#[derive(Debug, Clone)]
pub struct Env {
    /// The workspace root (msgs/fixtures, recordings/, launch/, models/ below it).
    pub root: PathBuf,
}

impl Default for Env {
    fn default() -> Self {
        Self { root: crate::workspace_root() }
    }
}

impl Env {
    /// A file below the root, read whole.
    pub fn read(&self, rel: &str) -> Result<Vec<u8>, String> {
        let p = self.root.join(rel);
        std::fs::read(&p).map_err(|e| format!("seed {}: {e}", p.display()))
    }

    /// A text file below the root.
    pub fn read_text(&self, rel: &str) -> Result<String, String> {
        String::from_utf8(self.read(rel)?).map_err(|e| format!("seed {rel}: {e}"))
    }
}

/// One target's input function: must not panic; `Err` is an oracle violation (a
/// result that is wrong even though nothing panicked).
pub type RunFn = fn(&[u8], &mut Outcome) -> Result<(), String>;
/// A structure-aware mutator: `(mutator, parent, other corpus entry, out)`.
pub type MutateFn = fn(&mut Mutator<'_>, &[u8], &[u8], &mut Vec<u8>);

/// A fuzz target.
#[derive(Debug)]
pub struct Target {
    /// Its name (`cdr-laser-scan`, `bag-reader`, ...).
    pub name: &'static str,
    /// What it feeds the input to, its seeds and its oracle, in one line.
    pub about: &'static str,
    /// Binary or text mutations.
    pub kind: InputKind,
    /// Only run when named (the engine's own tests).
    pub hidden: bool,
    /// Longest mutant (at least twice the longest seed).
    pub max_len: usize,
    /// The seeds.
    pub seeds: fn(&Env) -> Result<Vec<Vec<u8>>, String>,
    /// Tokens for the mutations.
    pub dict: fn(&Env) -> Vec<Vec<u8>>,
    /// The input function.
    pub run: RunFn,
    /// A structure-aware mutator instead of the generic one.
    pub mutate: Option<MutateFn>,
}

/// A dictionary of nothing.
pub fn no_dict(_: &Env) -> Vec<Vec<u8>> {
    Vec::new()
}

/// Every target, the hidden ones last.
pub fn all() -> Vec<&'static Target> {
    let mut v: Vec<&'static Target> = Vec::new();
    v.extend(cdr::TARGETS.iter());
    v.extend(mcap::TARGETS.iter());
    v.extend(launch::TARGETS.iter());
    v.extend(set::TARGETS.iter());
    v.extend(checkpoint::TARGETS.iter());
    v.extend(selftest::TARGETS.iter());
    v
}

/// The targets a pattern names: an exact name, or a prefix followed by `*` (`cdr-*`).
/// Hidden targets only match by their exact name.
pub fn find(pattern: &str) -> Vec<&'static Target> {
    all()
        .into_iter()
        .filter(|t| match pattern.strip_suffix('*') {
            Some(prefix) => !t.hidden && t.name.starts_with(prefix),
            None => t.name == pattern,
        })
        .collect()
}

/// The folder for the files of the targets whose code under test reads paths: in
/// `/dev/shm` where it exists (no disk writes), else the temp folder; one per process.
pub fn scratch_dir() -> Result<&'static Path, String> {
    SCRATCH
        .get_or_init(|| {
            let base = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
            let dir = base.join(format!("seg-fuzz-{}", std::process::id()));
            std::fs::create_dir_all(&dir).map_err(|e| format!("scratch folder {}: {e}", dir.display()))?;
            Ok(dir)
        })
        .as_ref()
        .map(PathBuf::as_path)
        .map_err(Clone::clone)
}

/// Removes the scratch folder, if there is one (at the end of a run; the next write
/// makes it again).
pub fn remove_scratch_dir() {
    if let Some(Ok(dir)) = SCRATCH.get() {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// The scratch folder, once made.
static SCRATCH: OnceLock<Result<PathBuf, String>> = OnceLock::new();

/// `name` in the scratch folder, per thread (tests run targets on several threads).
pub fn scratch_path(name: &str) -> Result<PathBuf, String> {
    let thread = format!("{:?}", std::thread::current().id()).replace(|c: char| !c.is_ascii_alphanumeric(), "");
    Ok(scratch_dir()?.join(format!("{thread}-{name}")))
}

/// Writes `data` to `name` in the scratch folder (made again if a finished run removed
/// it); returns the path.
pub fn scratch_file(name: &str, data: &[u8]) -> Result<PathBuf, String> {
    let p = scratch_path(name)?;
    let mut written = std::fs::write(&p, data);
    if written.as_ref().is_err_and(|e| e.kind() == std::io::ErrorKind::NotFound) {
        let _ = std::fs::create_dir_all(scratch_dir()?);
        written = std::fs::write(&p, data);
    }
    written.map_err(|e| format!("scratch file {}: {e}", p.display()))?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_patterns_select() {
        let names: Vec<&str> = all().iter().map(|t| t.name).collect();
        let mut sorted = names.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len());
        assert_eq!(find("cdr-*").len(), 16);
        assert_eq!(find("bag-reader").len(), 1);
        assert!(find("selftest-*").is_empty(), "hidden targets only by name");
        assert_eq!(find("selftest-panic").len(), 1);
    }
}
