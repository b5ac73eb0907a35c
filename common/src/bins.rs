//! Where the stack's binaries are: every program that starts another one of the
//! workspace (the launcher its nodes, the study `seg-launch`, `seg-bag play --rerun`
//! `seg-viewer`, the tests everything) looks beside itself with these.

use std::path::{Path, PathBuf};

/// The profile directory (`target/debug`, `target/release`, or wherever the binaries
/// are installed) of the running executable: its own folder, or the parent of cargo's
/// `deps/` (tests) and `examples/` (examples).
pub fn profile_dir() -> std::io::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    Ok(profile_dir_of(&exe))
}

/// [`profile_dir`] for an executable at `exe`.
pub fn profile_dir_of(exe: &Path) -> PathBuf {
    let mut dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    if dir.ends_with("deps") || dir.ends_with("examples") {
        dir.pop();
    }
    dir
}

/// A binary of the workspace that is not where it should be.
#[derive(Debug, thiserror::Error)]
pub enum BinaryError {
    /// The running executable's path is unknown.
    #[error("cannot locate the running executable: {0}")]
    CurrentExe(#[from] std::io::Error),
    /// The binary is not in the profile directory.
    #[error(
        "{} is missing; build the workspace first: `cargo build --workspace --all-targets{release}` \
         (scripts/setup.sh runs it)",
        path.display()
    )]
    Missing {
        /// Where it was looked for.
        path: PathBuf,
        /// ` --release` for a release profile directory, else empty.
        release: &'static str,
    },
}

/// The workspace binary `name` in [`profile_dir`]; an error naming the command that
/// builds it when it is missing.
pub fn sibling_binary(name: &str) -> Result<PathBuf, BinaryError> {
    let dir = profile_dir()?;
    let path = dir.join(name);
    if path.is_file() {
        return Ok(path);
    }
    let release = if dir.file_name().is_some_and(|n| n == "release") { " --release" } else { "" };
    Err(BinaryError::Missing { path, release })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tests_and_examples_find_the_profile_dir() {
        let t = Path::new("/w/target/debug");
        assert_eq!(profile_dir_of(&t.join("seg-sim")), t);
        assert_eq!(profile_dir_of(&t.join("deps/graph-0123")), t);
        assert_eq!(profile_dir_of(&t.join("examples/probe_policy")), t);
    }

    #[test]
    fn a_missing_binary_names_the_build_command() {
        let e = sibling_binary("seg-no-such-binary").unwrap_err().to_string();
        assert!(e.contains("seg-no-such-binary") && e.contains("cargo build --workspace"), "{e}");
        // The test binary itself is found (it is in deps/, whose parent is searched:
        // so look for the deps folder's own entry by its file name instead).
        let exe = std::env::current_exe().unwrap();
        assert!(profile_dir().unwrap().join("deps").join(exe.file_name().unwrap()).is_file());
    }
}
