#!/usr/bin/env bash
# How the pipeline degrades when the simulated world stops being the map on a flat plane (issue #11
# items 1-2): the Ftan and Landquart flights of vision_flights.sh (camera from the 0.20 m survey over
# the 0.41 m map at Ftan) flown over the SRTM terrain, with and without the DEM given to the estimator,
# with a synthetic relief no DEM knows, and with the map misregistered against the world.
#
#   scripts/world_flights.sh [OUT_DIR] [CASE ...]     (default OUT_DIR: build/world-flights)
#
# SEEDS="7 8" sets the seeds (default 7), DURATION the flight length (default 180 s). Prints one table
# row per case and seed (summary.md); the flight notes (flight.yaml) say what each world was.
set -euo pipefail
source "$(dirname "$0")/flight_data.sh"
flight_setup world_flights build/world-flights "$@"
set -- "${ARGS[@]+"${ARGS[@]}"}"
SEEDS=${SEEDS:-7}
DURATION=${DURATION:-180}

FTAN="$FTAN41|$FTAN20|--route $ROOT/data/demo_route.csv --altitude-m 500 --speed-mps 25 --ground-elevation-m 1650 --blank 60:70 --blank 120:132"
LQ="$LANDQ|$LANDQ|--altitude-m 500 --speed-mps 25 --ground-elevation-m 525 --blank 60:70 --blank 120:132"

# name | map | camera imagery | options (terrain, misregistration, the estimator's DEM)
CASES=(
  "ftan_flat|$FTAN|"
  "ftan_srtm_estimator_dem|$FTAN|--terrain $FTAN_DEM --estimator-dem $FTAN_DEM"
  "ftan_srtm_no_dem|$FTAN|--terrain $FTAN_DEM"
  "ftan_srtm_relief30_estimator_dem|$FTAN|--terrain $FTAN_DEM --relief-m 30 --estimator-dem $FTAN_DEM"
  "ftan_misreg4_offset3|$FTAN|--misregistration-m 4 --map-offset-m 3"
  "ftan_all|$FTAN|--terrain $FTAN_DEM --relief-m 30 --estimator-dem $FTAN_DEM --misregistration-m 4 --map-offset-m 3"
  "landquart_srtm_estimator_dem|$LQ|--terrain $LANDQ_DEM --estimator-dem $LANDQ_DEM"
  "landquart_srtm_no_dem|$LQ|--terrain $LANDQ_DEM"
)

wanted() {
  [ $# -eq 1 ] && return 0
  local f
  for f in "${@:2}"; do [ "$f" = "$1" ] && return 0; done
  return 1
}

SUMMARY=$OUT/summary.md
rm -f "$SUMMARY"
FAILED=""
for spec in "${CASES[@]}"; do
  IFS='|' read -r name map camera base world <<< "$spec"
  wanted "$name" "$@" || continue
  for seed in $SEEDS; do
    dir=$OUT/$name-$seed
    rm -rf "$dir"
    mkdir -p "$dir"
    # shellcheck disable=SC2086
    "$BIN" simulate --map "$map" --render-from "$camera" --out "$dir/dataset" --seed "$seed" --duration-s "$DURATION" \
      --season 1 $base $world > "$dir.sim.log" 2>&1 || { echo "$name-$seed: simulate failed (see $dir.sim.log)" >&2; FAILED="$FAILED $name-$seed"; continue; }
    "$BIN" replay "$dir/dataset" --out "$dir/report" --table-row "$name-$seed" "$SUMMARY" > "$dir.replay.log" 2>&1 ||
      { echo "$name-$seed: replay failed (see $dir.replay.log)" >&2; FAILED="$FAILED $name-$seed"; continue; }
    echo "== $name-$seed"
    grep -E "^(frames|error|satellite)" "$dir.replay.log" | sed 's/^/   /'
  done
done
echo
cat "$SUMMARY"
[ -z "$FAILED" ] || { echo "failed:$FAILED" >&2; exit 1; }
