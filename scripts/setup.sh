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
