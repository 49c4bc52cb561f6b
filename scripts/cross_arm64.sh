#!/usr/bin/env bash
# The arm64 (Jetson) build from this x86-64 machine: Debian's aarch64 cross compiler, a sysroot of
# the same Debian 12 -dev packages for arm64 (downloaded by a private apt, unpacked, nothing installed
# on this machine), then the unit tests run under qemu-user. A release step, not part of CI (timings
# in docs/architecture.md). Usage: scripts/cross_arm64.sh [TEST_REGEX]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${ORTHONAV_ARM64_DIR:-$PWD/build-arm64}
SYSROOT=$ROOT/sysroot
APTDIR=$ROOT/apt
TESTS=${1:-'^test_(geo|eskf_jacobians|eskf_filter|eskf_delayed|eskf_output|eskf_integrity|heading_offset|mavlink_codec|config_file|thermal|lifecycle|api|localize|score|sim_imu|sim_determinism|dem|vision_vo|vo_check)\.'}
t0=$(date +%s)

# 1. Host tools: the cross compiler and qemu-user.
need=()
for p in crossbuild-essential-arm64 qemu-user-static cmake ninja-build pkg-config python3; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
if ((${#need[@]})); then
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${need[@]}"
fi

# 2. The sysroot: arm64 packages resolved and downloaded by an apt of our own (its own lists, an
#    empty dpkg status, arm64 only), unpacked with dpkg-deb. The host's apt and dpkg are untouched.
if [[ ! -f $SYSROOT/.complete ]]; then
  mkdir -p "$APTDIR"/{etc/apt/sources.list.d,etc/apt/preferences.d,var/lib/apt/lists/partial,var/cache/apt/archives/partial,var/lib/dpkg}
  : > "$APTDIR/var/lib/dpkg/status"
  cp /etc/apt/sources.list.d/*.sources "$APTDIR/etc/apt/sources.list.d/" 2>/dev/null || true
  [[ -f /etc/apt/sources.list ]] && cp /etc/apt/sources.list "$APTDIR/etc/apt/"
  APT=(apt-get -q -o Dir="$APTDIR" -o Dir::State::status="$APTDIR/var/lib/dpkg/status"
       -o Dir::Etc::trusted=/etc/apt/trusted.gpg -o Dir::Etc::trustedparts=/etc/apt/trusted.gpg.d
       -o APT::Architecture=arm64 -o APT::Architectures::=arm64 -o Debug::NoLocking=1)
  "${APT[@]}" update
  mapfile -t LIBS < <(grep -v '^#' scripts/deb_libraries.txt | grep -v '^$')
  "${APT[@]}" install -y --download-only --no-install-recommends libc6-dev libstdc++-12-dev "${LIBS[@]}"
  rm -rf "$SYSROOT"
  mkdir -p "$SYSROOT/usr/lib" "$SYSROOT/usr/bin" "$SYSROOT/usr/sbin"
  # Debian 12 is merged-/usr: /lib is usr/lib. Keep those links while unpacking.
  for d in lib bin sbin; do ln -s usr/$d "$SYSROOT/$d"; done
  for deb in "$APTDIR"/var/cache/apt/archives/*.deb; do
    dpkg-deb --fsys-tarfile "$deb" | tar -x --keep-directory-symlink -C "$SYSROOT"
  done
  # Links that packages make in their maintainer scripts (alternatives) or as absolute paths.
  lib=$SYSROOT/usr/lib/aarch64-linux-gnu
  for a in blas lapack; do
    for f in "$lib/$a"/lib$a.so*; do [[ -e $f ]] && ln -sf "$a/$(basename "$f")" "$lib/$(basename "$f")"; done
  done
  find "$SYSROOT" -type l -lname '/*' | while read -r l; do
    ln -sf "$SYSROOT$(readlink "$l")" "$l"
  done
  touch "$SYSROOT/.complete"
fi
t1=$(date +%s)

# 3. Configure and build with the cross toolchain.
cmake -S . -B "$ROOT/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake \
  -DORTHONAV_SYSROOT="$SYSROOT"
cmake --build "$ROOT/build" -j "${JOBS:-2}"
t2=$(date +%s)
file "$ROOT/build/bin/orthonav"

# 4. The unit tests under qemu-user (the toolchain file makes ctest run them through it). Tests that
#    start the orthonav executable themselves are left out: without binfmt_misc the emulated test
#    cannot exec an arm64 program.
#    Emulation is 10-20x slower than this machine: a 30 s flight test takes 10 minutes.
ctest --test-dir "$ROOT/build" -R "$TESTS" -E 'OrthonavRun' --output-on-failure --timeout 1800 -j "${JOBS:-2}"
t3=$(date +%s)
echo "cross_arm64: sysroot $((t1 - t0)) s, build $((t2 - t1)) s, tests under qemu $((t3 - t2)) s"
