#!/usr/bin/env bash
# Quick start 1: set up, build and run the main job on the embedded default (the bundled flight).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
exec build/bin/orthonav demo "$@"
