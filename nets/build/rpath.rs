// Shared by the build scripts of the crates that link libtorch (seg-nets, seg-train):
// `include!`d, not a crate, so that no extra build dependency is needed.
//
// torch-sys links libtorch dynamically and sets no rpath on the final binaries, so a
// test or binary would need LD_LIBRARY_PATH to start. This emits an rpath to the torch
// lib folder for this package's own binaries, tests, benches and examples
// (`cargo:rustc-link-arg` applies to the package that emits it; each crate that links
// libtorch therefore has a build.rs that includes this file).
//
// The folder is found the same way torch-sys finds it: `$LIBTORCH/lib` (set by
// .cargo/config.toml to the venv's torch package), else `$LIBTORCH_LIB/lib`, else, with
// LIBTORCH_USE_PYTORCH, from the Python that torch-sys would run. It also checks the
// torch version when the folder is a PyPI torch package (torch-sys skips its own check
// then, since a pip wheel has no `build-version` file).

/// The torch version that tch 0.24 is built for.
const TORCH_VERSION: &str = "2.11.0";

fn torch_lib_dir() -> Result<std::path::PathBuf, String> {
    use std::path::PathBuf;
    for var in ["LIBTORCH", "LIBTORCH_LIB", "LIBTORCH_USE_PYTORCH", "VIRTUAL_ENV"] {
        println!("cargo:rerun-if-env-changed={var}");
    }
    if let Ok(dir) = std::env::var("LIBTORCH") {
        return Ok(PathBuf::from(dir));
    }
    if let Ok(dir) = std::env::var("LIBTORCH_LIB") {
        return Ok(PathBuf::from(dir));
    }
    if std::env::var_os("LIBTORCH_USE_PYTORCH").is_some() {
        let python = if std::env::var_os("VIRTUAL_ENV").is_some() { "python" } else { "python3" };
        let out = std::process::Command::new(python)
            .args(["-c", "import os, torch; print(os.path.dirname(torch.__file__))"])
            .output()
            .map_err(|e| format!("running {python} to find torch: {e}"))?;
        if !out.status.success() {
            return Err(format!("{python} could not import torch: {}", String::from_utf8_lossy(&out.stderr)));
        }
        return Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()));
    }
    Err("no libtorch: set LIBTORCH (the workspace's .cargo/config.toml points it at .venv/libtorch, \
         which scripts/setup.sh creates) or LIBTORCH_USE_PYTORCH=1"
        .to_owned())
}

fn emit_torch_rpath() -> Result<(), String> {
    let root = torch_lib_dir()?;
    let version_py = root.join("version.py");
    println!("cargo:rerun-if-changed={}", version_py.display());
    if let Ok(text) = std::fs::read_to_string(&version_py) {
        let found = text
            .lines()
            .find_map(|l| l.strip_prefix("__version__ = "))
            .map(|v| v.trim().trim_matches('\'').trim_matches('"').to_owned());
        if let Some(v) = found {
            let base = v.split('+').next().unwrap_or(&v);
            if base != TORCH_VERSION && std::env::var_os("LIBTORCH_BYPASS_VERSION_CHECK").is_none() {
                return Err(format!(
                    "{} is torch {v}, tch 0.24 needs torch {TORCH_VERSION}: run scripts/setup.sh \
                     (pip install torch=={TORCH_VERSION})",
                    root.display()
                ));
            }
        }
    } else if !root.join("lib").exists() {
        return Err(format!(
            "libtorch not found at {} (missing lib/): run scripts/setup.sh, which installs \
             torch=={TORCH_VERSION} into .venv and links .venv/libtorch",
            root.display()
        ));
    }
    let lib = root.join("lib");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    Ok(())
}
