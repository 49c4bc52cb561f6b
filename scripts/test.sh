#!/usr/bin/env bash
# Quick start 2: set up, build and run every test (ctest). This is exactly what CI runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j "${JOBS:-$(nproc)}" "$@"
