#!/usr/bin/env bash
# Builds the HTTP API request-handler fuzzer (libFuzzer + ASan + UBSan) with clang and runs it.
# ctest runs it for 30 s next to the MAVLink one. Usage: scripts/fuzz_api.sh [SECONDS=30] [BUILD_DIR=build-fuzz]
# Exit 77 (ctest "skipped") when no clang with libFuzzer exists.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-30}
OUT=${2:-build-fuzz}
CXX=${FUZZ_CXX:-clang++}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
if ! command -v "$CXX" >/dev/null 2>&1 ||
   ! echo 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long){return 0;}' |
     "$CXX" -x c++ -fsanitize=fuzzer - -o "$OUT/.probe_api" 2>/dev/null; then
  echo "fuzz_api: no clang++ with libFuzzer - skipped"
  exit 77
fi
SOURCES=(src/api/api.cpp tests/fuzz/fuzz_api.cpp)
BIN="$OUT/fuzz_http_api"
stale=0
[[ -x "$BIN" ]] || stale=1
for f in "${SOURCES[@]}" src/api/api.hpp; do [[ "$f" -nt "$BIN" ]] && stale=1; done
if ((stale)); then
  echo "fuzz_api: building $BIN"
  "$CXX" -std=c++20 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -Isrc "${SOURCES[@]}" -o "$BIN"
fi
SEEDS="$OUT/api_seeds"
CORPUS="$OUT/api_corpus"
mkdir -p "$SEEDS" "$CORPUS"
printf 'POST\n/hint\n\n{"lat_deg": 46.79, "lon_deg": 10.24, "sigma_m": 150}' > "$SEEDS/hint"
printf 'GET\n/status\nBearer tok\n' > "$SEEDS/status"
printf 'GET\n/metrics\n\n' > "$SEEDS/metrics"
printf 'POST\n/localize\n\n{"u_px": 10, "v_px": 20, "camera": "ai", "gimbal": {"pan_deg": 45, "tilt_deg": 30, "zoom": 4}}' > "$SEEDS/localize"
printf '{"lat_deg": 1e308, "lon_deg": -0.0, "sigma_m": null}' > "$SEEDS/raw"
cd "$OUT"
set +e
"$BIN" -max_len=4096 -timeout=10 -rss_limit_mb=2048 -max_total_time="$SECS" -print_final_stats=1 "$CORPUS" "$SEEDS" \
  > "$OUT/last_api_run.log" 2>&1
rc=$?
set -e
grep -E "Done [0-9]+ runs|stat::number_of_executed_units|ERROR|SUMMARY|crash-" "$OUT/last_api_run.log" || true
echo "fuzz_api: exit $rc; corpus $(ls "$CORPUS" | wc -l) files; full log $OUT/last_api_run.log"
exit $rc
