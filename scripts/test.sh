#!/usr/bin/env bash
# Sets up a fresh machine (scripts/setup.sh) and runs every check CI runs: formatting
# (`cargo fmt --check`, rustfmt.toml), lints (clippy, warnings are errors) and all tests.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
echo "[test] cargo fmt --check (run \`cargo fmt\` to fix)"
cargo fmt --all --check
echo "[test] clippy (warnings are errors)"
cargo clippy --workspace --all-targets -- -D warnings
echo "[test] cargo test (every suite, however many fail)"
cargo test --workspace --no-fail-fast
