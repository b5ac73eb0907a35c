#!/usr/bin/env bash
# Sets up everything the SEG-Parking stack needs on a fresh machine, idempotently:
#   - a project Python venv (.venv) with the third-party checkers used by the tests
#     (rosbags: an independent ROS 2 CDR implementation; mcap + mcap-ros2-support)
#   - a build of the workspace (dev profile: what the tests and the tools use).
# Re-running it is cheap: pip skips what is installed, cargo what is built.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }

PY=${PYTHON:-python3}
PIP_PKGS=(rosbags==0.11.9 mcap==1.6.0 mcap-ros2-support==0.6.0)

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

say "building the workspace"
cargo build --workspace --all-targets
say "done"
