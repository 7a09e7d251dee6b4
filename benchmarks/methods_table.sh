#!/usr/bin/env bash
# Issue 5's Table-I-style comparison: FetchReach-v4, FetchPush-v4, PandaPush-v3 x every method x
# seeds, at reduced budgets (CPU), as Hydra multiruns of recipes/sherpa_sac.py. Finished runs
# (summary.json present) return at once, so re-running continues a stopped sweep.
#   bash benchmarks/methods_table.sh [OUT_DIR] [SEEDS]      e.g. bash benchmarks/methods_table.sh runs/table 0,1
# Budgets: 5,000 env steps each (eval every 500 on FetchReach, every 1,000 on the push tasks);
# 20 eval episodes per point. Then the tables and curves: python recipes/report.py OUT_DIR --out OUT_DIR/report
set -euo pipefail
OUT=${1:-runs/table}
SEEDS=${2:-0,1}
METHODS=sherpa,herpa,rlingua,sac_her,td3_her,heuristic
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
run() {  # task frames eval_every
  python recipes/sherpa_sac.py --multirun "seed=$SEEDS" "method=$METHODS" "env.task=$1" \
    "collector.total_frames=$2" "eval.every_frames=$3" progress_bar=false logger.backend=csv \
    "hydra.sweep.dir=$OUT"
}
run FetchReach-v4 5000 500
run FetchPush-v4 5000 1000
run PandaPush-v3 5000 1000
python recipes/report.py "$OUT" --out "$OUT/report"
