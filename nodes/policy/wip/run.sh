#!/usr/bin/env bash
# Sets up a fresh machine (scripts/setup.sh) and runs the main job: the paper's study at
# the small preset, `seg-train reproduce --quick` — collect a data set through the node
# graph (launch/collect.toml), build it, train CQL, SAC, SAC-N, BC and TD3-BC, evaluate
# each in- and out-of-distribution (held-out seeds), and write the report with the
# paper's numbers beside ours. Resumable: a second run skips the finished stages.
# Output: runs/main/ (OUT=...); the report is $OUT/report.md. The paper-size study:
#   target/release/seg-train reproduce --out runs/paper        (hours on two cores)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${OUT:-runs/main}
# Release binaries of the study: the trainer and every node of the collection graph.
cargo build --release -p seg-train -p seg-policy -p seg-launch -p seg-sim -p seg-lidar -p seg-expert -p seg-bag
BIN=${CARGO_TARGET_DIR:-target}/release
start=$(date +%s)
"$BIN/seg-train" reproduce --quick --out "$OUT"
echo "[run] study done in $(( $(date +%s) - start )) s"
echo "[run] report: $OUT/report.md"
sed -n '/^## In-distribution/,/^## Training curves/p' "$OUT/report.md" | sed '$d'
