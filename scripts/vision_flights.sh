#!/usr/bin/env bash
# The vision evaluation flights (issue #5): simulated flights over several real imagery sets, the
# camera rendered from other imagery than the map wherever it exists, always with the simulator's
# seasonal/photometric change, sharp turns and three cloud-covered spans each; every flight is
# replayed by the full pipeline and scored against truth the estimator never sees.
#
#   scripts/vision_flights.sh [OUT_DIR] [FLIGHT ...]     (default OUT_DIR: build/vision-flights)
#
# SEASON=S sets the simulated seasonal change (default 1: as strong as a different year and season;
# the NAIP pairs already differ by years). SEED=N flies every flight with seed N instead of its own
# (more seeds of the same flights, for before/after comparisons). SIM_OPTS="..." adds simulate options to
# every flight (e.g. SIM_OPTS="--geometric-change 1"). COMPARE_NAIVE=1 also runs the naive SIFT baseline on every keyframe (slower).
# Needs ../shared/data beside the repository. Prints one summary line per flight and writes
# OUT_DIR/summary.md; each flight's dataset and report stay under OUT_DIR/<flight>/.
set -euo pipefail
source "$(dirname "$0")/flight_data.sh"
flight_setup vision_flights build/vision-flights "$@"
set -- "${ARGS[@]+"${ARGS[@]}"}"

# name | map | camera imagery | simulate options
FLIGHTS=(
  "ftan_0p20_on_0p41|$FTAN41|$FTAN20|--route $ROOT/data/demo_route.csv --seed 7 --duration-s 240 --altitude-m 400 --speed-mps 25 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 1650"
  "landquart|$LANDQ|$LANDQ|--seed 11 --duration-s 240 --altitude-m 400 --speed-mps 25 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 525"
  "banepa|$BANEPA|$BANEPA|--route $ROOT/scripts/flights/banepa_route.csv --seed 5 --duration-s 240 --altitude-m 250 --speed-mps 18 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 1450"
  "naip_2009_on_2020|${NAIP}_20200831.tif|${NAIP}_20090818.tif|--route $ROOT/scripts/flights/naip_route.csv --seed 21 --duration-s 240 --altitude-m 800 --speed-mps 30 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 450"
  "naip_2012_on_2016|${NAIP}_20160816.tif|${NAIP}_20120731.tif|--route $ROOT/scripts/flights/naip_route.csv --seed 22 --duration-s 240 --altitude-m 800 --speed-mps 30 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 450"
  "naip_2020_on_2012|${NAIP}_20120731.tif|${NAIP}_20200831.tif|--route $ROOT/scripts/flights/naip_route.csv --seed 23 --duration-s 240 --altitude-m 800 --speed-mps 30 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 450"
  "naip_2016_on_2016|${NAIP}_20160816.tif|${NAIP}_20160816.tif|--route $ROOT/scripts/flights/naip_route.csv --seed 24 --duration-s 240 --altitude-m 800 --speed-mps 30 --blank 60:70 --blank 120:132 --blank 180:190 --ground-elevation-m 450"
)

wanted() {
  [ $# -eq 0 ] && return 0
  local f
  for f in "${@:2}"; do [ "$f" = "$1" ] && return 0; done
  return 1
}

FAILED=""
SUMMARY=$OUT/summary.md
rm -f "$SUMMARY"

for spec in "${FLIGHTS[@]}"; do
  IFS='|' read -r name map camera opts <<< "$spec"
  [ -z "${SEED:-}" ] || opts=$(sed "s/--seed [0-9]*/--seed $SEED/" <<< "$opts")
  opts="$opts ${SIM_OPTS:-}"
  if [ $# -gt 0 ] && ! wanted "$name" "$@"; then continue; fi
  dir=$OUT/$name
  rm -rf "$dir"
  # shellcheck disable=SC2086
  "$BIN" simulate --map "$map" --render-from "$camera" --out "$dir/dataset" --season "${SEASON:-1}" $opts > "$dir.sim.log" 2>&1 ||
    { echo "$name: simulate failed (see $dir.sim.log)" >&2; FAILED="$FAILED $name"; continue; }
  "$BIN" replay "$dir/dataset" --out "$dir/report" --table-row "$name" "$SUMMARY" ${COMPARE_NAIVE:+--compare-naive} \
    > "$dir.replay.log" 2>&1 || { echo "$name: replay failed (see $dir.replay.log)" >&2; FAILED="$FAILED $name"; continue; }
  echo "== $name"
  grep -E "^(frames|error|satellite|stages|naive|re-loc)" "$dir.replay.log" | sed 's/^/   /'
done
echo
cat "$SUMMARY"
[ -z "$FAILED" ] || { echo "failed:$FAILED" >&2; exit 1; }
