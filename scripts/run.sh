#!/usr/bin/env bash
# Sets up a fresh machine (scripts/setup.sh) and runs the main job, small by default:
# pictures of the three task types, then the expert's metrics tables (noise-free on all
# slots, and with the dataset's behaviour noise on S15/S16). Output: runs/main/ (OUT=...).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${OUT:-runs/main}
EPISODES=${EPISODES:-2}
mkdir -p "$OUT"
cargo build --release -p seg-sim
BIN=${CARGO_TARGET_DIR:-target}/release
for t in i ii iii; do
  "$BIN/seg-sim" render --type "$t" --slot 15 --seed 1 --out "$OUT/scenario-$t.png"
done
echo "[run] noise-free expert, all 32 slots, $EPISODES episodes per cell"
"$BIN/seg-sim" rollout --types i,ii,iii --slots 1-32 --episodes-per-cell "$EPISODES" --epsilon 0 --seed 1 \
  2>"$OUT/rollout-noise-free.log" | tee "$OUT/expert-noise-free.md"
echo "[run] expert with the paper's behaviour noise (epsilon 0.2), S15/S16"
"$BIN/seg-sim" rollout --types i,ii,iii --slots 15,16 --episodes-per-cell "$((EPISODES * 5))" --epsilon 0.2 --seed 1 \
  --render-dir "$OUT/episodes" 2>"$OUT/rollout-noisy.log" | tee "$OUT/expert-epsilon-0.2.md"
echo "[run] done: tables and pictures in $OUT/"
