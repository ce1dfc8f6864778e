#!/usr/bin/env bash
# The thesis's sim-arm experiment over seeds (docs/results.md): 1200 points each, grid137 every 100,
# two runs at a time (one torch thread each), then the multi-seed summary and the report of seed 0.
#   bash bench/sim_arm_seeds.sh [SEEDS...]      (default 0 1 2 3 4; ~25 min per pair of runs on 2 cores)
set -euo pipefail
BIN=${BIN:-.venv/bin}
OUT=${OUT:-docs/results/runs}
mkdir -p "$OUT"
seeds=("${@:-0 1 2 3 4}")
seeds=(${seeds[@]})
run_one() {
  local seed=$1 file="$OUT/sim-arm-1200-s$1.h5"
  if [ -f "$file" ]; then "$BIN/aiml" resume "$file" --quiet; else
    "$BIN/aiml" explore --config examples/sim-arm.toml --seed "$seed" --set run.torch_threads=1 \
      --set plant.workers=1 --out "$file" --quiet; fi
  "$BIN/aiml" evaluate "$file" --targets grid137 --json > /dev/null
}
for ((i = 0; i < ${#seeds[@]}; i += 2)); do
  run_one "${seeds[i]}" &
  if [ $((i + 1)) -lt ${#seeds[@]} ]; then run_one "${seeds[i + 1]}" & fi
  wait
done
"$BIN/aiml" summarize "$OUT"/sim-arm-1200-s*.h5 --coverage 0.02,0.003 --out docs/results/sim_arm_seeds.json --plot docs/results/sim_arm_seeds.png
