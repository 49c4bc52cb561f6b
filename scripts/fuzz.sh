#!/usr/bin/env bash
# Builds the MAVLink parser fuzzer (libFuzzer, AddressSanitizer, UndefinedBehaviorSanitizer) with
# clang and runs it. ctest runs it for 60 s; a long run is e.g. `FUZZ_RUNS=10000000 scripts/fuzz.sh`.
# Usage: scripts/fuzz.sh [SECONDS=60] [BUILD_DIR=build-fuzz]   (env: FUZZ_RUNS=N runs instead of time,
#        FUZZ_MAX_LEN=bytes per input (default 4096),
#        FUZZ_CXX=clang++-14, FUZZ_JOBS=1). Exit 77 (ctest "skipped") when no clang with libFuzzer exists.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-60}
OUT=${2:-build-fuzz}
CXX=${FUZZ_CXX:-clang++}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

if ! command -v "$CXX" >/dev/null 2>&1; then
  echo "fuzz: $CXX not found; install clang (Debian: clang, libclang-rt-14-dev) to run the fuzzer - skipped"
  exit 77
fi
if ! echo 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long){return 0;}' |
    "$CXX" -x c++ -fsanitize=fuzzer - -o "$OUT/.probe" 2>/dev/null; then
  echo "fuzz: $CXX cannot link -fsanitize=fuzzer (libFuzzer runtime missing) - skipped"
  exit 77
fi

# The same typed messages and enums as the build (src/mavlink/CMakeLists.txt), read from there.
cmake_list() { python3 -c "import re,sys; s=open('src/mavlink/CMakeLists.txt').read(); print(','.join(re.search(r'set\('+sys.argv[1]+r'([^)]*)\)', s).group(1).split()))" "$1"; }
TYPED=$(cmake_list mavlink_typed)
ENUMS=$(cmake_list mavlink_enums)
python3 src/mavlink/gen_mavlink.py --xml-dir src/mavlink/definitions --out-dir "$OUT/gen" --typed "$TYPED" --enums "$ENUMS" 2>/dev/null

SOURCES=(src/mavlink/frame.cpp src/mavlink/parser.cpp src/mavlink/signing.cpp src/mavlink/json_codec.cpp
         src/mavlink/tlog_reader.cpp "$OUT/gen/mavlink/generated_table.cpp" tests/fuzz/fuzz_mavlink_parser.cpp)
BIN="$OUT/fuzz_mavlink_parser"
stale=0
[[ -x "$BIN" ]] || stale=1
for f in "${SOURCES[@]}" src/mavlink/*.hpp "$OUT/gen/mavlink/messages.hpp"; do
  [[ "$f" -nt "$BIN" ]] && stale=1
done
if ((stale)); then
  echo "fuzz: building $BIN"
  "$CXX" -std=c++20 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
    -Isrc -I"$OUT/gen" "${SOURCES[@]}" -lcrypto -o "$BIN"
fi

# Seeds: every reference frame (if the shared vectors are there) plus a few synthetic streams.
SEEDS="$OUT/seeds"
CORPUS="$OUT/corpus"
mkdir -p "$SEEDS" "$CORPUS"
python3 - "$SEEDS" <<'PY'
import json, os, sys, glob
out = sys.argv[1]
n = 0
for path in glob.glob(os.path.join(os.path.dirname(os.path.abspath("src")), "..", "shared", "mavlink", "*vectors.json")):
    d = json.load(open(path))
    frames = d["frames"] if isinstance(d, dict) else d
    for v in frames:
        b = bytes.fromhex(v["hex"])
        open(os.path.join(out, f"v{n:03d}"), "wb").write(b"\x00" + b)
        # the same frame behind a .tlog stamp
        open(os.path.join(out, f"t{n:03d}"), "wb").write(b"\x07" + (1700000000000000).to_bytes(8, "big") + b)
        n += 1
open(os.path.join(out, "garbage_magic"), "wb").write(b"\x01" + b"\xfd\xfe" * 200)
print(f"fuzz: {n} reference frames as seeds")
PY

ARGS=(-max_len="${FUZZ_MAX_LEN:-4096}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1)
if [[ -n "${FUZZ_RUNS:-}" ]]; then
  ARGS+=(-runs="$FUZZ_RUNS")
else
  ARGS+=(-max_total_time="$SECS")
fi
if [[ "${FUZZ_JOBS:-1}" != 1 ]]; then
  ARGS+=(-jobs="$FUZZ_JOBS" -workers="$FUZZ_JOBS")
fi
cd "$OUT"
start=$(date +%s)
set +e
"$BIN" "${ARGS[@]}" "$CORPUS" "$SEEDS" > "$OUT/last_run.log" 2>&1
rc=$?
set -e
grep -E "^#[0-9]+ +(INITED|DONE)|Done [0-9]+ runs|stat::number_of_executed_units|stat::peak_rss|ERROR|SUMMARY|crash-|Test unit written" "$OUT/last_run.log" || true
echo "fuzz: exit $rc after $(( $(date +%s) - start )) s; corpus $(ls "$CORPUS" | wc -l) files; full log $OUT/last_run.log"
exit "$rc"
