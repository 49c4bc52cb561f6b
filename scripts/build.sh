#!/usr/bin/env bash
# Installs the Debian packages (scripts/setup.sh), then configures and builds orthonav into build/.
# Usage: scripts/build.sh [extra cmake args]. JOBS=<n> limits build parallelism (default: all cores).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@" >/dev/null
cmake --build build -j "${JOBS:-$(nproc)}"
