#!/usr/bin/env bash
# Perception speed, side by side: Beckon's whole perception step (letterbox + YOLO-pose + decode
# + face + emotion) on ONNX Runtime and on tract, against Python onnxruntime running the same
# ONNX file model-only, at 320 / 480 / 640, one thread. The Python side runs in a venv this
# script makes (~/.cache/beckon/bench-venv) with the same onnxruntime version Beckon loads.
# Usage: bash scripts/bench_perception.sh [IMAGE]   (after `beckon models install`; builds with
# --features tract)
set -euo pipefail
cd "$(dirname "$0")/.."
image="${1:-../shared/media/astronaut.png}"
models="${BECKON_MODELS:-${XDG_CACHE_HOME:-$HOME/.cache}/beckon/models}"
venv="${XDG_CACHE_HOME:-$HOME/.cache}/beckon/bench-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv" || { echo "bench: python3 -m venv failed (apt-get install python3-venv)" >&2; exit 1; }
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check onnxruntime==1.32.0 numpy
fi
# tract is a cargo feature, off in the default build.
cargo build --release --locked --quiet --features tract
for size in 320 480 640; do
  py=$("$venv/bin/python" - "$models/yolo11n-pose-$size.onnx" "$size" <<'PY'
import sys, time
import numpy as np, onnxruntime as ort
path, s = sys.argv[1], int(sys.argv[2])
o = ort.SessionOptions(); o.intra_op_num_threads = 1; o.inter_op_num_threads = 1
sess = ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])
x = np.random.default_rng(0).random((1, 3, s, s), dtype=np.float32)
for _ in range(5): sess.run(None, {"images": x})
t = []
for _ in range(50):
    a = time.perf_counter(); sess.run(None, {"images": x}); t.append((time.perf_counter() - a) * 1e3)
print(f"{np.median(t):.1f}")
PY
)
  ours=$(./target/release/beckon bench perceive "$image" --models "$models" --size "$size" --runs 50 --json)
  tract=$(./target/release/beckon bench perceive "$image" --models "$models" --size "$size" --runs 10 --engine tract --json)
  med() { python3 -c 'import json,sys; print(round(json.loads(sys.argv[1])["stages_ms"]["total"]["median"], 1))' "$1"; }
  o=$(med "$ours"); t=$(med "$tract")
  ratio=$(python3 -c "print(round($o / $py, 2))")
  echo "size $size: python onnxruntime model-only $py ms | beckon whole step: onnxruntime $o ms (ratio $ratio), tract $t ms"
done
