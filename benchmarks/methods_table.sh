#!/usr/bin/env bash
# The reduced-budget reproduction of docs/results (issues 5 and 6): FetchReach-v4, FetchPush-v4,
# PandaPush-v3, PandaStack-v3 x every method (sherpa, sherpa+pr, herpa, rlingua, sac_her,
# td3_her, heuristic) x seeds, at 5,000 env steps per run, as Hydra multiruns through
# recipes/sweep.py. Finished runs (summary.json present) return at once, so re-running continues
# a stopped sweep (and only the missing runs are trained).
#   bash benchmarks/methods_table.sh [OUT_DIR] [SEEDS]      e.g. bash benchmarks/methods_table.sh runs/table 0,1
# Budgets: 5,000 env steps each (eval every 500 on FetchReach, every 1,000 on the others);
# 20 eval episodes per point. Then the tables and curves: python recipes/report.py OUT_DIR --out OUT_DIR/report
set -euo pipefail
OUT=${1:-runs/table}
SEEDS=${2:-0,1}
METHODS=${METHODS:-sherpa,sherpa+pr,herpa,rlingua,sac_her,td3_her,heuristic}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
run() {  # task frames eval_every
  python recipes/sweep.py "tasks=[$1]" "methods=[$METHODS]" "seeds=[$SEEDS]" \
    "collector.total_frames=$2" "eval.every_frames=$3" progress_bar=false logger.backend=csv \
    "hydra.sweep.dir=$OUT"
}
run FetchReach-v4 5000 500
run FetchPush-v4 5000 1000
run PandaPush-v3 5000 1000
run PandaStack-v3 5000 1000
python recipes/report.py "$OUT" --out "$OUT/report"
