#!/usr/bin/env bash
# Installs every Debian 12 package that orthonav's build, tests and benchmarks need.
# Idempotent and non-interactive; safe to run on every build.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config git gdal-bin
  gstreamer1.0-plugins-base   # videotestsrc/videoconvert: the camera tests' GStreamer source
  clang libclang-rt-14-dev   # libFuzzer + sanitizers for the MAVLink parser fuzz test
)
# The libraries (their -dev packages), shared with the arm64 cross-build.
while read -r p; do [[ -n "$p" && "$p" != \#* ]] && PACKAGES+=("$p"); done < "$(dirname "$0")/deb_libraries.txt"

# The MAVLink tables are generated with python3; the link tests' peer (node-mavlink) needs Node.js.
command -v python3 >/dev/null 2>&1 || PACKAGES+=(python3)
command -v node >/dev/null 2>&1 || PACKAGES+=(nodejs npm)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if ((${#missing[@]})); then
  SUDO=""
  [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  echo "setup: installing ${missing[*]}"
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -q
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
else
  echo "setup: all packages present"
fi
