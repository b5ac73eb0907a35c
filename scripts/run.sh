#!/usr/bin/env bash
# Sets up a fresh machine (scripts/setup.sh) and runs the main job, small by default.
# Output goes to runs/main/ (override with OUT=...).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${OUT:-runs/main}
mkdir -p "$OUT"
cargo build --release -p seg-sim
BIN=${CARGO_TARGET_DIR:-target}/release
for t in i ii iii; do
  "$BIN/seg-sim" render --type "$t" --slot 15 --seed 1 --out "$OUT/scenario-$t.png"
done
echo "[run] pictures in $OUT/"
