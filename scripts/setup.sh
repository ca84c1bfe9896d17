#!/usr/bin/env bash
# Installs what Beckon's build and tests need on a fresh machine; a second run is a no-op.
# Today that is only the Rust toolchain, which every machine of this kind has.
set -euo pipefail
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo is missing; install Rust (rustup) first" >&2
  exit 1
fi
