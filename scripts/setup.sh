#!/usr/bin/env bash
# Installs what Beckon's build and tests need on a fresh machine; a second run is a no-op.
# - the Rust toolchain (every machine of this kind has it; we only check);
# - a TrueType font for the plots (Debian's fonts-dejavu-core).
set -euo pipefail
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo is missing; install Rust (rustup) first" >&2
  exit 1
fi
font=/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf
if [ ! -f "$font" ] && [ -z "${BECKON_FONT:-}" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq fonts-dejavu-core
  else
    echo "setup: $font is missing: apt-get install fonts-dejavu-core, or set BECKON_FONT to a .ttf" >&2
    exit 1
  fi
fi

# FFmpeg (Debian's 5.1) for video decoding, and what ffmpeg-sys-next's bindgen needs to build.
apt_packages="libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libswresample-dev libavfilter-dev libavdevice-dev pkg-config clang libclang-dev"
missing=""
for p in $apt_packages; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing
  else
    echo "setup: missing Debian packages:$missing (apt-get install them as root)" >&2
    exit 1
  fi
fi

# ONNX Runtime for perception: the library inside the onnxruntime wheel from PyPI (no build-time
# download; `ort` loads it at run time). Kept in the cache folder Beckon reads by default.
ort_version=1.32.0
cache="${XDG_CACHE_HOME:-$HOME/.cache}/beckon/onnxruntime-$ort_version"
lib="$cache/libonnxruntime.so.$ort_version"
if [ ! -s "$lib" ]; then
  case "$(uname -m)" in
    x86_64) wheel_sha=5a34fc4dfeb5a7b4a74c95dcba1e773d722abda720b474edf1b0c419dc6d163d ;;
    *) wheel_sha="" ;;
  esac
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  python3 -m pip download --quiet --no-deps --only-binary=:all: "onnxruntime==$ort_version" -d "$tmp"
  whl=$(ls "$tmp"/onnxruntime-*.whl)
  if [ -n "$wheel_sha" ]; then
    echo "$wheel_sha  $whl" | sha256sum -c --quiet - || { echo "setup: $whl: checksum mismatch" >&2; exit 1; }
  else
    echo "setup: no pinned checksum for $(uname -m); using the wheel pip verified" >&2
  fi
  mkdir -p "$cache"
  python3 - "$whl" "$lib" <<'PY'
import os, sys, zipfile
whl, lib = sys.argv[1], sys.argv[2]
name = "onnxruntime/capi/" + os.path.basename(lib)
with zipfile.ZipFile(whl) as z, open(lib + ".part", "wb") as out:
    out.write(z.read(name))
os.replace(lib + ".part", lib)
PY
fi
