#!/usr/bin/env bash
# Sets up everything the SEG-Parking stack needs on a fresh machine, idempotently:
#   - a project Python venv (.venv) with the third-party checkers used by the tests
#     (rosbags: an independent ROS 2 CDR implementation; mcap + mcap-ros2-support),
#     eclipse-zenoh for the Python node of examples/python,
#     and torch, whose libtorch the learning crates (seg-nets, seg-train) link
#   - a build of the workspace (dev profile: what the tests and the tools use).
# Re-running it is cheap: pip skips what is installed, cargo what is built.
set -euo pipefail
cd "$(dirname "$0")/.."

# Bold only on a terminal (a log file or CI gets plain text), and never with NO_COLOR.
if [ -t 1 ] && [ -z "${NO_COLOR:-}" ]; then
  say() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }
else
  say() { printf '[setup] %s\n' "$*"; }
fi

PY=${PYTHON:-python3}
# torch: exactly the version tch 0.24 is built for (from PyPI; pip's cache, ~/.cache/pip or
# $PIP_CACHE_DIR, keeps re-installs cheap). Also the PyTorch reference of the trainer's benchmark.
# rerun-sdk: the rerun viewer (`rerun`, same version as the Rust SDK of seg-viewer) and the
# Python reader the viewer's tests check saved .rrd files with.
# eclipse-zenoh: the transport of the Python node (examples/python, tests/tests/python_node.rs),
# the version of the Rust crate.
PIP_PKGS=(rosbags==0.11.9 mcap==1.6.0 mcap-ros2-support==0.6.0 torch==2.11.0 rerun-sdk==0.36.3 eclipse-zenoh==1.10.2)

if [ ! -x .venv/bin/python ]; then
  say "creating Python venv in .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.seg-requirements
want=$(printf '%s\n' "${PIP_PKGS[@]}")
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  say "installing Python packages: ${PIP_PKGS[*]}"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check "${PIP_PKGS[@]}"
  printf '%s\n' "$want" > "$stamp"
fi

# .cargo/config.toml points LIBTORCH at .venv/libtorch: link it to the installed torch
# package's folder (include/ and lib/), whatever the venv's Python version.
torch_dir=$(.venv/bin/python -c 'import os, torch; print(os.path.dirname(torch.__file__))')
if [ "$(readlink .venv/libtorch 2>/dev/null || true)" != "$torch_dir" ]; then
  say "linking .venv/libtorch -> $torch_dir"
  ln -sfn "$torch_dir" .venv/libtorch
fi

say "building the workspace"
cargo build --workspace --all-targets
say "done"
