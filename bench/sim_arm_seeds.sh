#!/usr/bin/env bash
# sim-arm over seeds (docs/results.md): 1200 points each, grid137 every 100, two runs at a time (one torch
# thread each), then the multi-seed summary. Resumable: an existing run file is resumed, a finished one kept.
#   bash bench/sim_arm_seeds.sh [SEEDS...]                       (default 0 1 2 3 4: the automatic defaults)
#   BUDGET=600 TAG=sim-arm-auto-600 bash bench/sim_arm_seeds.sh 0 1 2 3 4   (shorter runs)
#   CONFIG=examples/sim-arm-thesis.toml TAG=sim-arm-thesis-1200 bash bench/sim_arm_seeds.sh 0 1 2 3 4
#   EXTRA="--set method.bound_floor=0.05" TAG=floor bash bench/sim_arm_seeds.sh 0 1   (more options for explore)
# About 25-30 min per pair of runs on 2 cores.
set -euo pipefail
BIN=${BIN:-.venv/bin}
OUT=${OUT:-docs/results/runs}
CONFIG=${CONFIG:-examples/sim-arm.toml}
TAG=${TAG:-sim-arm-auto-1200}
BUDGET=${BUDGET:-}     # points per run; empty: the config's budget
read -r -a extra <<< "${EXTRA:-}"   # more `aiml explore` options, e.g. "--set method.bound_floor=0.05"
mkdir -p "$OUT"
seeds=("${@:-0 1 2 3 4}")
seeds=(${seeds[@]})
run_one() {
  local seed=$1 file="$OUT/$TAG-s$1.h5"
  local budget=()
  [ -n "$BUDGET" ] && budget=(--budget "$BUDGET")
  if [ -f "$file" ]; then "$BIN/aiml" resume "$file" "${budget[@]}" --quiet; else
    "$BIN/aiml" explore --config "$CONFIG" --seed "$seed" "${budget[@]}" --set run.torch_threads=1 \
      --set plant.workers=1 "${extra[@]}" --out "$file" --quiet; fi
  "$BIN/aiml" evaluate "$file" --targets grid137 --json > /dev/null
}
for ((i = 0; i < ${#seeds[@]}; i += 2)); do
  run_one "${seeds[i]}" &
  if [ $((i + 1)) -lt ${#seeds[@]} ]; then run_one "${seeds[i + 1]}" & fi
  wait
done
"$BIN/aiml" summarize "$OUT"/$TAG-s*.h5 --coverage 0.02,0.003 --out docs/results/$TAG.json \
  --plot docs/results/$TAG.png
