#!/usr/bin/env bash
# Issue 42, item 3: does MINT-RVAE's realism buy intent? The paper's recipe (multimodal
# Transformer, Table I) trained on one scene and tested on the other, both directions, seeds 42,
# 1 and 2, each run training three models on the same split: no rebalancing, MINT-RVAE as the
# paper draws it (the decoder's means) and MINT-RVAE drawn through the observation model
# (`rvae-drawn`, docs/results.md). One thread a run, PARALLEL at a time. Then
# scripts/rvae_gain_table.py OUT prints the gains with their sd.
#
#   bash scripts/rvae_gain.sh [OUT]     (default results/rvae-gain; ~1 h on two cores)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/rvae-gain}
BECKON=${BECKON:-${CARGO_TARGET_DIR:-target}/release/beckon}
DATA=${DATA:-../shared/data/mint-rvae/Env1_2}
jobs=()
for seed in ${SEEDS:-42 1 2}; do
  for dir in "env1 env2" "env2 env1"; do
    set -- $dir
    jobs+=("eval cross-scene --data $DATA --train-scenes $1 --test-scenes $2 --recipe paper --augment none,rvae,rvae-drawn --threads 1 --seed $seed --out $OUT/s$seed/$1-$2")
  done
done
# shellcheck source=scripts/jobs.sh
source "$(dirname "$0")/jobs.sh"
run_jobs "${jobs[@]}"
echo "done: python3 scripts/rvae_gain_table.py $OUT"
