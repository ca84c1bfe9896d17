#!/usr/bin/env bash
# Issue 42, item 3: does MINT-RVAE's realism buy intent? The paper's recipe (multimodal
# Transformer, Table I) trained on one scene and tested on the other, both directions, seeds 42,
# 1 and 2, each run training three models on the same split: no rebalancing, MINT-RVAE as the
# paper draws it (the decoder's means) and MINT-RVAE drawn through the observation model
# (`rvae-drawn`, docs/history.md). One thread a run, PARALLEL at a time. Then
# scripts/rvae_gain_table.py OUT prints the gains with their sd.
#
#   bash scripts/rvae_gain.sh [OUT]     (default results/rvae-gain; ~1 h on two cores)
#   PROTOCOLS=cross-subject SEEDS=42 ... (cross-subject 5-fold instead: ~2 h a seed at one thread,
#                                         the five folds' RVAEs most of it)
#   AUGMENT=none,rvae ...                (fewer models a run)
#   EXTRA="--rvae-step-latent 8" ...     (more flags for every run: here the decoder with step latents)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/rvae-gain}
BECKON=${BECKON:-${CARGO_TARGET_DIR:-target}/release/beckon}
DATA=${DATA:-../shared/data/mint-rvae/Env1_2}
COMMON="--recipe paper --augment ${AUGMENT:-none,rvae,rvae-drawn} --threads 1 ${EXTRA:-}"
jobs=()
for seed in ${SEEDS:-42 1 2}; do
  for protocol in ${PROTOCOLS:-env1-env2 env2-env1}; do
    case $protocol in
      cross-subject) jobs+=("eval cross-subject --data $DATA $COMMON --seed $seed --out $OUT/s$seed/cross-subject") ;;
      env*-env*) jobs+=("eval cross-scene --data $DATA --train-scenes ${protocol%-*} --test-scenes ${protocol#*-} $COMMON --seed $seed --out $OUT/s$seed/$protocol") ;;
      *) echo "unknown protocol $protocol (cross-subject, env1-env2, env2-env1)" >&2; exit 2 ;;
    esac
  done
done
# shellcheck source=scripts/jobs.sh
source "$(dirname "$0")/jobs.sh"
run_jobs "${jobs[@]}"
echo "done: python3 scripts/rvae_gain_table.py $OUT"
