#!/usr/bin/env bash
# Latency of the robot path (issue 40): a Cyclone DDS camera publishes 640 x 480 frames at
# 30 fps, best effort, raw bgr8 and JPEG; `beckon run --source ros2:TOPIC --ros2 --size 640`
# reads them live and a Cyclone listener hears the outputs. Each run prints, from the image's
# stamp to the listener's receipt of that frame's output, p50 and p99, and how many images
# perception was too busy for. The harness is crates/beckon/tests/ros2_camera.rs's (a loopback
# network namespace: needs root and scripts/setup.sh --tests); the publisher and the listener
# share the machine's cores with Beckon.
#
#   bash scripts/bench_ros2_camera.sh [RUNS]    (default 3)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$HOME/.cache/beckon/target}
for run in $(seq "${1:-3}"); do
  cargo test --release --locked -q -p beckon --test ros2_camera -- --test-threads 1 --nocapture a_live 2>&1 |
    grep -oE "(latency,|raw:|compressed:).*" | sed "s/^/run $run: /"
done
