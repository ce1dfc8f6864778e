#!/usr/bin/env bash
# The thesis's extensions on sim-arm and planar-arm (issue 10, docs/results.md): about 90 min on 2 cores.
# Resumable: existing run files are resumed (or kept when finished), experiments rerun.
#   1. GP-classifier reachable set against X_c: planar-arm and sim-arm, 2 seeds x 300 points
#   2. a 1200-point sim-arm run with the defaults (seed 0) and `aiml experiment hybrid` on it
#   3. an 800-point co-contraction run and `aiml experiment cocontraction` on it
set -euo pipefail
BIN=${BIN:-.venv/bin}
OUT=${OUT:-docs/results/runs}
mkdir -p "$OUT"
"$BIN/python" bench/gp_classifier_compare.py --plant planar-arm --out "$OUT/gpc-planar"
"$BIN/python" bench/gp_classifier_compare.py --plant sim-arm --set plant.workers=1 --out "$OUT/gpc-sim"
explore_or_resume() {  # FILE BUDGET [explore options...]
  local file=$1 budget=$2; shift 2
  if [ -f "$file" ]; then "$BIN/aiml" resume "$file" --budget "$budget" --quiet || true; else
    "$BIN/aiml" explore --budget "$budget" --set run.torch_threads=1 --set plant.workers=1 --out "$file" --quiet "$@"; fi
}
explore_or_resume "$OUT/sim-arm-auto-1200-s0.h5" 1200 --config examples/sim-arm.toml --seed 0
"$BIN/aiml" experiment hybrid "$OUT/sim-arm-auto-1200-s0.h5" --out docs/results/sim-arm-1200-hybrid --json
explore_or_resume "$OUT/sim-arm-cocontraction-800-s0.h5" 800 --plant sim-arm --inverse mlp-cocontraction --seed 0
"$BIN/aiml" experiment cocontraction "$OUT/sim-arm-cocontraction-800-s0.h5" --levels 0,0.05,0.1,0.15,0.2 \
  --out docs/results/sim-arm-cocontraction-800 --json
