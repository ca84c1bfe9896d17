#!/usr/bin/env bash
# Issue 39's comparison: one recipe (the default's GRU on pose-trajectory, validation 0.2, rule
# tuned, calibrated) trained three ways, each scored as cameras at 30, 15, 10 and 5 fps deliver
# the release (28 fps) to it, for seeds 42, 1 and 2:
#   per-frame   trained as cameras at 30/15/10/5 fps deliver the data; stepped once per
#               perceived frame (the new default)
#   clock-10    trained the same way, stepped on a 10 Hz clock, held frames repeating
#   as-recorded trained on the recording's own frames, stepped on a clock at its 28 fps
#               (the shipped recipe before issue 39, at the real rate)
#   clock-10-deployment  clock-10 with the rule ranked by its deployment cost (models/README.md,
#               "The rule's ranking for a robot")
#   clock-10-lead  clock-10-deployment trained on labels whose onsets come 0.5 s earlier
#               (models/README.md, "Anticipation")
#   clock-15, clock-20  clock-10-deployment on a 15 or 20 Hz clock (models/README.md, "The
#               model's clock: 15 or 20 steps a second")
#   clock-10-first  clock-10-deployment with a probability from each track's first step
#               (--first-probability first-step; issue 52)
#   clock-5-first, clock-2.8-first  clock-10-first on a 5 or 2.8 Hz clock: 15 steps span
#               2.8 s or 5.0 s of history instead of 1.4 s (issue 52's context in seconds)
#   clock-10-op  clock-10 with the rule chosen at the operating point (--rule-ranking
#               operating-point; issue 52)
#   clock-10-es  clock-10-deployment keeping the epoch of least validation loss (--patience 10)
#   clock-10-h64, clock-10-wd  clock-10-deployment with a GRU-64 or weight decay 1e-3 (issue 52's
#               regularisation)
#   clock-10-gate, clock-10-wd-gate  clock-10-deployment and clock-10-wd with the approach gates
#               among the rule's candidates (--tune-gate; issue 52's passers-by)
#   clock-10-mirror, clock-10-wd-gate-mirror  clock-10-deployment and clock-10-wd-gate with half
#               the training tracks mirrored left to right (--mirror-share 0.5; issue 52)
# Cross-subject 5-fold and cross-scene both directions, for each. Two runs at a time, one
# thread each. Then scripts/rates_table.py OUT prints the tables.
#
#   bash scripts/rates.sh [OUT]     (default results/rates; several hours on two cores)
#   SEEDS="42" ONLY="per-frame" ... (a subset; NO_SCENES=1: no cross-scene; NO_SUBJECTS=1: only
#                                    cross-scene)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/rates}
BECKON=${BECKON:-${CARGO_TARGET_DIR:-target}/release/beckon}
DATA=${DATA:-../shared/data/mint-rvae/Env1_2}
mkdir -p "$OUT"
CONFIGS=(
  "per-frame=--camera-rates 30,15,10,5 --stepping per-frame"
  "as-recorded=--no-camera-rates --stepping clock --clock-hz 28"
  "clock-10=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10"
  "clock-10-deployment=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment"
  "clock-10-lead=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --label-lead-s 0.5"
  "clock-15=--camera-rates 30,15,10,5 --stepping clock --clock-hz 15 --rule-ranking deployment"
  "clock-20=--camera-rates 30,15,10,5 --stepping clock --clock-hz 20 --rule-ranking deployment"
  "clock-10-first=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --first-probability first-step"
  "clock-5-first=--camera-rates 30,15,10,5 --stepping clock --clock-hz 5 --rule-ranking deployment --first-probability first-step"
  "clock-2.8-first=--camera-rates 30,15,10,5 --stepping clock --clock-hz 2.8 --rule-ranking deployment --first-probability first-step"
  "clock-10-op=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking operating-point"
  "clock-10-es=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --patience 10"
  "clock-10-h64=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --hidden 64"
  "clock-10-wd=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --weight-decay 1e-3"
  "clock-10-gate=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --tune-gate"
  "clock-10-wd-gate=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --weight-decay 1e-3 --tune-gate"
  "clock-10-mirror=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --mirror-share 0.5"
  "clock-10-wd-gate-mirror=--camera-rates 30,15,10,5 --stepping clock --clock-hz 10 --rule-ranking deployment --weight-decay 1e-3 --tune-gate --mirror-share 0.5"
)
COMMON="--recipe default --threads 1 --stress camera-30fps,camera-15fps,camera-10fps,camera-5fps"
jobs=()
for seed in ${SEEDS:-42 1 2}; do
  for c in "${CONFIGS[@]}"; do
    name=${c%%=*}
    if [ -n "${ONLY:-}" ] && [[ " $ONLY " != *" $name "* ]]; then continue; fi
    flags="${c#*=} $COMMON --seed $seed"
    if [ -z "${NO_SUBJECTS:-}" ]; then
      jobs+=("eval cross-subject --data $DATA $flags --out $OUT/$name/s$seed/cross-subject")
    fi
    if [ -z "${NO_SCENES:-}" ]; then
      jobs+=("eval cross-scene --data $DATA --train-scenes env1 --test-scenes env2 $flags --out $OUT/$name/s$seed/env1-env2")
      jobs+=("eval cross-scene --data $DATA --train-scenes env2 --test-scenes env1 $flags --out $OUT/$name/s$seed/env2-env1")
    fi
  done
done
# shellcheck source=scripts/jobs.sh
source "$(dirname "$0")/jobs.sh"
run_jobs "${jobs[@]}"
echo "done: python3 scripts/rates_table.py $OUT"
