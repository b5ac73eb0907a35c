#!/usr/bin/env bash
# The main job. Sets up a fresh machine (scripts/setup.sh: the venv with libtorch, and a
# dev-profile build of the workspace), then runs the study at the small preset,
# `seg-study --quick`: collect a data set through the node graph
# (launch/collect.toml, the noisy expert on every slot but the held-out S11/S12), build
# it, train CQL (BC-pretrained encoder, then CQL), SAC, SAC-N, BC and TD3-BC (the
# baselines with fewer steps), evaluate each in- and out-of-distribution on held-out
# seeds with 95 % intervals, draw the two qualitative episodes, and write the report
# with the paper's numbers beside ours. Resumable: a second run skips the finished
# stages (delete $OUT to start over). Ends printing the report's path and its tables.
#
#   OUT=runs/NAME scripts/run.sh          # another output folder (default runs/main)
#   CONFIG=FILE scripts/run.sh            # override preset keys (TOML: [collect] [dataset] [train] [eval])
#
# The paper-protocol study (300 episodes on S15/S16, 20 + 80 epochs, 120 episodes per cell):
#   "${CARGO_TARGET_DIR:-target}/debug/seg-study" --out runs/paper
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${OUT:-runs/main}
# The dev profile that setup.sh has just built (`cargo build --workspace`: the study and
# every node of its graph; dependencies, libtorch included, optimised, the workspace at
# opt-level 1). No `cargo build -p ...` here: a subset of packages resolves features
# differently and rebuilds dependencies for nothing.
BIN=${CARGO_TARGET_DIR:-target}/debug
args=(--quick --out "$OUT")
if [ -n "${CONFIG:-}" ]; then args+=(--config "$CONFIG"); fi
start=$(date +%s)
"$BIN/seg-study" "${args[@]}"
echo "[run] study done in $(( $(date +%s) - start )) s"
echo "[run] report: $OUT/report.md"
# Both tables and the expert's (the report from its first table to the training curves).
sed -n '/^## In-distribution/,/^## Training curves/p' "$OUT/report.md" | sed '$d'
echo "[run] report: $OUT/report.md"
