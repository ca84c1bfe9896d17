#!/usr/bin/env bash
# The default model's candidates, each under every protocol the rule in models/README.md reads:
# cross-subject 5-fold (with offline trials, calibration and every stress test in one report)
# and cross-scene in both directions, for seeds 42, 1 and 2. Two runs at a time, one thread
# each. Then scripts/candidates_table.py OUT prints the table.
#
#   bash scripts/candidates.sh [OUT]      (default results/candidates; ~2 h on two cores)
#   ONLY_ABLATIONS=1 bash scripts/candidates.sh [OUT]   (the ablations alone)
#   NO_ABLATIONS=1 ...   (the candidates alone)
#   ADAPTATION=1 ...   (also the adaptation protocol at k = 0, 4 in both directions; ~1.6x longer)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/candidates}
BECKON=${BECKON:-${CARGO_TARGET_DIR:-target}/release/beckon}
DATA=${DATA:-../shared/data/mint-rvae/Env1_2}
mkdir -p "$OUT"

# name=flags, in the order they run (the long Transformer runs first)
# The candidates of the rule declared in models/README.md ("The next default", issue 31);
# TRANSFORMER_FEATURES=F adds the Transformer on the best GRU candidate's features once known.
CANDIDATES=(
  "gru-multimodal-geometry=--arch gru --features multimodal-geometry"
  "gru-pose-geometry=--arch gru --features pose-geometry"
  "gru-pose-trajectory=--arch gru --features pose-trajectory"
  "gru-multimodal-trajectory=--arch gru --features multimodal-trajectory"
)
if [ -n "${TRANSFORMER_FEATURES:-}" ]; then
  CANDIDATES=("transformer-$TRANSFORMER_FEATURES=--arch transformer --features $TRANSFORMER_FEATURES" "${CANDIDATES[@]}")
fi
# Measured beside them, not a candidate: today's default.
ABLATIONS=(
  "gru-pose=--arch gru --features pose"
)
[ "${ONLY_ABLATIONS:-}" = 1 ] && CANDIDATES=()
[ "${NO_ABLATIONS:-}" = 1 ] && ABLATIONS=()
COMMON="--validation-share 0.2 --tune-rule --calibrate --threads 1"

jobs=()
for seed in 42 1 2; do
  for c in "${CANDIDATES[@]}" "${ABLATIONS[@]}"; do
    name=${c%%=*}
    flags="${c#*=} $COMMON --seed $seed"
    jobs+=("eval cross-subject --data $DATA $flags --stress all --out $OUT/$name/s$seed/cross-subject")
    jobs+=("eval cross-scene --data $DATA --train-scenes env1 --test-scenes env2 $flags --out $OUT/$name/s$seed/env1-env2")
    jobs+=("eval cross-scene --data $DATA --train-scenes env2 --test-scenes env1 $flags --out $OUT/$name/s$seed/env2-env1")
    if [ "${ADAPTATION:-}" = 1 ]; then
      jobs+=("eval adaptation --data $DATA --source-scenes env1 --target-scenes env2 --k 0,4 --seeds $seed $flags --out $OUT/$name/s$seed/adapt-env1-env2")
      jobs+=("eval adaptation --data $DATA --source-scenes env2 --target-scenes env1 --k 0,4 --seeds $seed $flags --out $OUT/$name/s$seed/adapt-env2-env1")
    fi
  done
done

# shellcheck source=scripts/jobs.sh
source "$(dirname "$0")/jobs.sh"
run_jobs "${jobs[@]}"
echo "done: python3 scripts/candidates_table.py $OUT"
