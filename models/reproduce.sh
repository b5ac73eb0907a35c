#!/usr/bin/env bash
# Re-trains the committed checkpoints from scratch into runs/models/ (the same commands
# that made models/best and models/paper/cql; see models/README.md). After
# scripts/setup.sh. About 35 min on a 2-core machine (best: the main job, 13 min, and
# its certification, 1 min; paper: collection 1 min, training 19 min, evaluation 1 min).
#
#   models/reproduce.sh            # both
#   models/reproduce.sh best       # one of: best, paper
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${CARGO_TARGET_DIR:-target}/debug
OUT=runs/models
mkdir -p "$OUT"
which=${1:-all}
# The reward's constants every model uses (the paper leaves them open).
REWARD=(--set reward.eps_action=0.15 --set reward.c_unsafe=5)
# The adaptations of the paper's method (study/src/lib.rs, ADAPTATIONS).
ADAPT=(--set bc.target=proposal --set bc.lr=1e-3 --set executor=error-diffusion
       --set sampling.near_target_m=8 --set sampling.near_target_weight=4
       --set rl.actor_init=bc-head)
RL_ADAPT=(--set rl.actor_warmup_steps=1000 --set cql.bc_alpha=2.5)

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
  rm -rf "$OUT/best" && mkdir -p "$OUT/best"
  cp "$OUT/main/train/$best/selected/"* "$OUT/best/"
  cp "$OUT/main/train/$best/"{config.toml,metrics.csv,curves.png,summary.json} "$OUT/best/"
  "$BIN/seg-train" eval --ckpt "$OUT/best" --out "$OUT/best/eval"
fi
if [ "$which" = all ] || [ "$which" = paper ]; then
  # The paper's data: 50 per (type, slot) on S15/S16, seed 1 (launch/collect.toml as shipped).
  [ -f "$OUT/c300/collect.mcap" ] || "$BIN/seg-launch" launch/collect.toml --run-dir "$OUT/c300"
  [ -f "$OUT/c300.safetensors" ] || "$BIN/seg-train" dataset "$OUT/c300/collect.mcap" --out "$OUT/c300.safetensors" "${REWARD[@]}"
  # (Trained before the critic warm-up and CQL's BC term existed: without RL_ADAPT.)
  "$BIN/seg-train" fit --algo cql --data "$OUT/c300.safetensors" --out "$OUT/paper-cql" \
    --epochs-bc 20 --epochs-rl 80 --threads 2 "${ADAPT[@]}"
  "$BIN/seg-train" eval --ckpt "$OUT/paper-cql" --out "$OUT/paper-cql/eval"
fi
