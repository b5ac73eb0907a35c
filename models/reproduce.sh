#!/usr/bin/env bash
# Re-trains the committed checkpoints from scratch into runs/models/ (the same commands
# that made models/best and models/paper/cql; see models/README.md). After
# scripts/setup.sh. About 57 min on a 2-core machine (best: the main job, 13 min, four
# more seeds of its CQL, 6 min each, the ensemble of the five and its certification,
# 2 min; paper: the paper preset's CQL chosen for generalisation, 16 min, and its
# certification, 1 min).
#
#   models/reproduce.sh            # both
#   models/reproduce.sh best       # one of: best, paper
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${CARGO_TARGET_DIR:-target}/debug
OUT=runs/models
mkdir -p "$OUT"
which=${1:-all}
if [ "$which" = all ] || [ "$which" = best ]; then
  # The main job (the study's --quick preset, study/README.md): 900 episodes, 10 per (type,
  # slot) on every slot but the held-out S11/S12, seed 7; stage 1 once, chosen on
  # validation episodes; every method's stage 2 from it, each chosen on validation
  # episodes (base seed 777, disjoint from the data's and the certification's). Of the
  # methods, the best mean validation TSR (CQL's snapshot) is kept and then certified.
  "$BIN/seg-study" --quick --out "$OUT/main"
  best=$(python3 - "$OUT/main" <<'PY'
import json, sys
out = sys.argv[1]
def val(m):
    sel = json.load(open(f"{out}/train/{m}/selected/selection.json"))
    return sel["candidates"][sel["best"]]["mean_tsr"]
print(max(["cql", "sac", "sac-n", "bc", "td3-bc"], key=val))
PY
)
  echo "[reproduce] best mean validation TSR: $best"
  rm -rf "$OUT/best" && mkdir -p "$OUT/best/member0"
  cp "$OUT/main/train/$best/selected/"* "$OUT/best/member0/"
  cp "$OUT/main/train/$best/"{config.toml,metrics.csv,curves.png,summary.json} "$OUT/best/member0/"
  # Four more seeds of the same CQL (the preset, CQL only, `seed=N` in train.sets),
  # each chosen on validation episodes as the main job's; no choice among the seeds.
  members=("$OUT/best/member0")
  for seed in 1 2 3 4; do
    "$BIN/seg-study" --quick --config "study/configs/seed$seed.toml" --out "$OUT/seed$seed"
    members+=("$OUT/seed$seed/train/cql/selected")
  done
  "$BIN/seg-train" ensemble --out "$OUT/best" "${members[@]}"
  "$BIN/seg-train" eval --ckpt "$OUT/best" --out "$OUT/best/eval"
fi
if [ "$which" = all ] || [ "$which" = paper ]; then
  # The paper's protocol (study/configs/paper-generalise.toml over the study's default
  # preset, study/README.md): 300 episodes on S15/S16 (the noisy expert, epsilon 0.2,
  # seed 1: launch/collect.toml as shipped), stage 1 20 epochs, CQL 80 epochs, each
  # snapshot chosen on validation episodes of S13-S16 (stage 1 of epochs 10..20, CQL of
  # 60..80). Its CQL is models/paper/cql. The five-method study (the paper's ordering)
  # is `seg-study --out DIR` (35 min, docs/runs/2026-12-22-paper-study-2).
  "$BIN/seg-study" --config study/configs/paper-generalise.toml --out "$OUT/paper-generalise"
  rm -rf "$OUT/paper-cql" && mkdir -p "$OUT/paper-cql"
  cp "$OUT/paper-generalise/train/cql/selected/"* "$OUT/paper-cql/"
  cp "$OUT/paper-generalise/train/cql/"{config.toml,metrics.csv,curves.png,summary.json} "$OUT/paper-cql/"
  "$BIN/seg-train" eval --ckpt "$OUT/paper-cql" --out "$OUT/paper-cql/eval"
fi
