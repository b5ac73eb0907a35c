#!/usr/bin/env bash
# Re-trains the committed checkpoints from scratch into runs/models/ (the same commands
# that made models/best and models/paper/cql; see models/README.md). After
# scripts/setup.sh. About 55 min on a 2-core machine (collection 2 + 1 min, training
# 4 x 6 + 19 min, validation 4 x 0.3 min, evaluation 2 x 1.2 min).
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
WIDE="[1,2,3,4,5,6,7,8,9,10,13,14,15,16,17,18,19,20,21,22,23,24,25,26,27,28,29,30,31,32]"

if [ "$which" = all ] || [ "$which" = best ]; then
  # 900 episodes: 10 per (type, slot) on every slot but the held-out S11/S12, seed 7.
  [ -f "$OUT/wide10/collect.mcap" ] || "$BIN/seg-launch" launch/collect.toml --run-dir "$OUT/wide10" \
    --set sim.episodes_per_cell=10 --set sim.seed=7 --set "sim.slots=$WIDE"
  [ -f "$OUT/wide10.safetensors" ] || "$BIN/seg-train" dataset "$OUT/wide10/collect.mcap" --out "$OUT/wide10.safetensors" "${REWARD[@]}"
  # BC, 40 epochs, seeds 0..3; each evaluated on validation episodes (base seed 777, 24 per
  # (type, slot)); the best mean validation TSR is certified (models/README.md, "Selection").
  for seed in 0 1 2 3; do
    [ -f "$OUT/best-s$seed/checkpoint.safetensors" ] || "$BIN/seg-train" fit --algo bc --data "$OUT/wide10.safetensors" \
      --out "$OUT/best-s$seed" --epochs-bc 40 --epochs-rl 0 --threads 2 --seed "$seed" "${ADAPT[@]}" --set bc.loss=squared-error
    "$BIN/seg-train" eval --ckpt "$OUT/best-s$seed" --seed 777 --episodes-per-cell 24 --out "$OUT/best-s$seed/validation" --quiet
  done
  best=$(python3 - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
def tsr(seed):
    rows = [r for split in ("id", "ood") for r in json.load(open(f"{out}/best-s{seed}/validation/eval-{split}.json"))["rows"]]
    return sum(r["tsr"] for r in rows) / len(rows)
print(max(range(4), key=tsr))
PY
)
  echo "[reproduce] best validation TSR: seed $best"
  rm -rf "$OUT/best" && cp -r "$OUT/best-s$best" "$OUT/best"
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
