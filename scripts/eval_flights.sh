#!/usr/bin/env bash
# The evaluation protocol (issue #11 item 5): a DEVELOPMENT set (the flights the matcher gates, the vote
# bound, the registration sigma and the satellite floor were tuned on: in-sample) and a HELD-OUT set
# (other year pairs, other routes and camera/map pairings, other seeds; never tuned on), each flight
# over several seeds with the simulated world on — SRTM terrain where it exists (the estimator gets the
# same DEM; UNKNOWN_RELIEF_M=X adds X m RMS of relief it does not know), the map misregistered (3 m RMS field + 2 m offset), sensors the filter does not know,
# geometric change in the camera's world (parcels moved, buildings, trees, floods; GEOMETRIC_CHANGE, default 1);
# ATTITUDE_ERROR_DEG=A adds the camera mounted off the IMU and a slow autopilot roll/pitch error (sigma A; default 0;
# AHRS_SLOW_TILT_DEG=S sets the latter on its own).
# Prints two tables, per flight the median and the worst over the seeds.
#
#   scripts/eval_flights.sh [OUT_DIR] [dev|heldout ...]   (default OUT_DIR: build/eval-flights, both sets)
#
# SEEDS (default 10) runs per flight, seeds BASE+1.. with BASE per flight below (a seed whose route the
# simulator cannot fly — terrain above the aircraft, no automatic route over the imagery — is replaced by
# the next, up to 5, and the table says so); DURATION
# (default 240 s); WORLD_OFF=1 turns the world effects off (the old flat, known-sensor world);
# ONLY=REGEX runs only the flights whose name matches (to split a set over processes); SEED_FROM=K
# (default 1) starts at seed BASE+K (to add seeds to a run).
#
#   scripts/eval_flights.sh --aggregate RUNS.tsv ...   one table from the runs.tsv of several processes
#   scripts/eval_flights.sh --replay-with BIN TAG SET_DIR ...   the same datasets replayed with another build
#     (e.g. main before a change), its table from SET_DIR/runs_TAG.tsv: a before/after on identical worlds
set -euo pipefail
source "$(dirname "$0")/flight_data.sh"
if [ "${1:-}" = "--aggregate" ]; then
  AGGREGATE_ONLY=1
  shift
elif [ "${1:-}" = "--replay-with" ]; then
  [ $# -ge 4 ] || { echo "eval_flights --replay-with: give BIN TAG SET_DIR..." >&2; exit 2; }
  REPLAY_WITH=$2 REPLAY_TAG=$3
  shift 3
  SET_DIRS=("$@")
else
  flight_setup eval_flights build/eval-flights "$@"
fi
# One tab-separated line per run (flight NAME) from the summary lines of a replay's LOG.
run_line() {
  awk -v f="$1" '
    /^frames/ { match($0, /within 10\/20\/50 m [0-9.]+ \/ [0-9.]+/); s = substr($0, RSTART, RLENGTH); sub(/.* \/ /, "", s); w20 = s }
    /^error/ { match($0, /median [0-9.]+/); md = substr($0, RSTART + 7, RLENGTH - 7)
               match($0, /max [0-9.]+/); mx = substr($0, RSTART + 4, RLENGTH - 4)
               match($0, /holds [0-9.]+/); c1 = substr($0, RSTART + 6, RLENGTH - 6)
               match($0, /\(1x\), [0-9.]+/); c2 = substr($0, RSTART + 6, RLENGTH - 6) }
    /^satellite matching/ { match($0, /[0-9]+ fixes/); fx = substr($0, RSTART, RLENGTH) + 0
               match($0, /[0-9]+ voted/); vt = substr($0, RSTART, RLENGTH) + 0
               match($0, /false fixes \(>30 m\) [0-9]+/); s = substr($0, RSTART, RLENGTH); sub(/.* /, "", s); fl = s + 0
               if (match($0, /false fixes \(>30 m\) [0-9]+ \([0-9]+ fused/)) { s = substr($0, RSTART, RLENGTH); sub(/.*\(/, "", s); ff = s + 0 } }
    /^re-localization searches/ { if (match($0, /max [0-9.]+ s/)) ra = substr($0, RSTART + 4, RLENGTH - 6) + 0 }
    /realtime factor/ { if (match($0, /factor [0-9.]+x/)) rtf = substr($0, RSTART + 7, RLENGTH - 8) + 0 }
    END { printf "%s\t%s\t%s\t%s\t%s\t%s\t%d\t%d\t%d\t%s\t%s\t%d\n", f, w20, md, mx, c1, c2, fx - vt, vt, fl, ra + 0, rtf + 0, ff + 0 }
  ' "$2"
}

# Aggregates runs.tsv (flight, within20 %, median m, max m, calib1 %, calib2 %, direct, voted, false,
# reanchor max s, RTF, false fused) into the per-flight table: median and worst (min or max) over the seeds.
aggregate() {
  awk -F'\t' '
    function med(a, n,   i, j, t) { for (i = 2; i <= n; i++) for (j = i; j > 1 && a[j-1] > a[j]; j--) { t = a[j]; a[j] = a[j-1]; a[j-1] = t }
                                    return n % 2 ? a[(n+1)/2] : (a[n/2] + a[n/2+1]) / 2 }
    { f = $1; n[f]++; k = n[f]; if (!(f in seen)) { seen[f] = 1; order[++nf] = f }
      w20[f, k] = $2; md[f, k] = $3; mx[f, k] = $4; c1[f, k] = $5; c2[f, k] = $6; dir[f] += $7; vot[f] += $8; fal[f] += $9; ffu[f] += $12
      ra[f, k] = $10; rtf[f, k] = $11 }
    END {
      print "| flight | seeds | within 20 m median (worst) | median error median (worst) | max error worst | calib 1x / 2x median | fixes direct / voted | false fixes (fused) | re-anchor max worst | RTF worst |"
      print "|---|---|---|---|---|---|---|---|---|---|"
      for (i = 1; i <= nf; i++) {
        f = order[i]; m = n[f]
        wmin = 1e9; mdmax = 0; mxmax = 0; ramax = 0; rtfmin = 1e9
        for (k = 1; k <= m; k++) { a1[k] = w20[f, k]; a2[k] = md[f, k]; a3[k] = c1[f, k]; a4[k] = c2[f, k]
          if (w20[f, k] < wmin) wmin = w20[f, k]; if (md[f, k] > mdmax) mdmax = md[f, k]; if (mx[f, k] > mxmax) mxmax = mx[f, k]
          if (ra[f, k] > ramax) ramax = ra[f, k]; if (rtf[f, k] < rtfmin) rtfmin = rtf[f, k] }
        printf "| %s | %d | %.1f %% (%.1f %%) | %.1f m (%.1f m) | %.1f m | %.0f / %.0f %% | %d / %d | %d (%d) | %.1f s | %.1fx |\n",
               f, m, med(a1, m), wmin, med(a2, m), mdmax, mxmax, med(a3, m), med(a4, m), dir[f], vot[f], fal[f], ffu[f], ramax, rtfmin
      }
    }' "$1"
}

# --replay-with BIN TAG SET_DIR...: every dataset an earlier run left in SET_DIR (OUT/dev, OUT/heldout)
# replayed with another build BIN (e.g. main before a change) into NAME-SEED.replay_TAG.log, and the
# same table for it (SET_DIR/runs_TAG.tsv). Replays are deterministic: the two tables differ by the build.
if [ -n "${REPLAY_WITH:-}" ]; then
  for setdir in "${SET_DIRS[@]}"; do
    runs=$setdir/runs_$REPLAY_TAG.tsv
    rm -f "$runs"
    for d in "$setdir"/*/dataset; do
      [ -f "$d/flight.yaml" ] || continue
      run=$(basename "$(dirname "$d")")
      if ! "$REPLAY_WITH" replay "$d" --out "$setdir/$run/report_$REPLAY_TAG" > "$setdir/$run.replay_$REPLAY_TAG.log" 2>&1; then
        echo "$run: replay failed (see $setdir/$run.replay_$REPLAY_TAG.log)" >&2
        continue
      fi
      run_line "${run%-*}" "$setdir/$run.replay_$REPLAY_TAG.log" >> "$runs"
    done
    echo
    echo "## $setdir replayed with $REPLAY_WITH"
    [ -f "$runs" ] && aggregate <(sort -s -t$'\t' -k1,1 "$runs")
  done
  exit 0
fi

if [ -n "${AGGREGATE_ONLY:-}" ]; then
  [ $# -gt 0 ] || { echo "eval_flights --aggregate: give the runs.tsv files" >&2; exit 2; }
  aggregate <(sort -s -t$'\t' -k1,1 "$@")
  exit 0
fi

SETS=${ARGS[*]:-dev heldout}
SEEDS=${SEEDS:-10}
DURATION=${DURATION:-240}

BLANKS="--blank 60:70 --blank 120:132 --blank 180:190"
NAIP_OPTS="--route $ROOT/scripts/flights/naip_route.csv --altitude-m 800 --speed-mps 30 --ground-elevation-m 450"
if [ -n "${WORLD_OFF:-}" ]; then
  WORLD="" ; FTAN_TERRAIN="" ; LANDQ_TERRAIN=""
else
  WORLD="--misregistration-m 3 --map-offset-m 2 --unknown-sensors --geometric-change ${GEOMETRIC_CHANGE:-1}"
  # ATTITUDE_ERROR_DEG=A: the camera mounted off the IMU by N(0, A) per axis and a slow autopilot
  # roll/pitch error of sigma A (default 0: the protocol's tables are without them).
  [ -z "${ATTITUDE_ERROR_DEG:-}" ] || WORLD="$WORLD --attitude-error-deg $ATTITUDE_ERROR_DEG"
  # AHRS_SLOW_TILT_DEG=S: the slow autopilot roll/pitch error on its own (0: the mount error only).
  [ -z "${AHRS_SLOW_TILT_DEG:-}" ] || WORLD="$WORLD --ahrs-slow-tilt-deg $AHRS_SLOW_TILT_DEG"
  # UNKNOWN_RELIEF_M: a smooth relief (RMS, m) on the world's terrain that the estimator's DEM
  # does not have, as real ground differs from SRTM; default 0 (the estimator's DEM is the world's).
  UNKNOWN_RELIEF="--relief-m ${UNKNOWN_RELIEF_M:-0}"
  FTAN_TERRAIN="--terrain $FTAN_DEM --estimator-dem $FTAN_DEM $UNKNOWN_RELIEF"
  LANDQ_TERRAIN="--terrain $LANDQ_DEM --estimator-dem $LANDQ_DEM $UNKNOWN_RELIEF"
fi

# set | name | base seed | map | camera imagery | options
FLIGHTS=(
  "dev|ftan_0p20_on_0p41|7|$FTAN41|$FTAN20|--route $ROOT/data/demo_route.csv --altitude-m 500 --speed-mps 25 --ground-elevation-m 1650 $FTAN_TERRAIN"
  "dev|landquart|11|$LANDQ|$LANDQ|--altitude-m 700 --speed-mps 25 --ground-elevation-m 525 $LANDQ_TERRAIN"
  "dev|banepa|5|$BANEPA|$BANEPA|--route $ROOT/scripts/flights/banepa_route.csv --altitude-m 250 --speed-mps 18 --ground-elevation-m 1450"
  "dev|naip_2009_on_2020|21|${NAIP}_20200831.tif|${NAIP}_20090818.tif|$NAIP_OPTS"
  "dev|naip_2012_on_2016|22|${NAIP}_20160816.tif|${NAIP}_20120731.tif|$NAIP_OPTS"
  "dev|naip_2020_on_2012|23|${NAIP}_20120731.tif|${NAIP}_20200831.tif|$NAIP_OPTS"
  "dev|naip_2016_on_2016|24|${NAIP}_20160816.tif|${NAIP}_20160816.tif|$NAIP_OPTS"
  # Held out: year pairs, camera/map pairings and routes no constant was tuned on; seeds from 1000.
  "heldout|naip_2016_on_2020|1000|${NAIP}_20200831.tif|${NAIP}_20160816.tif|$NAIP_OPTS"
  "heldout|naip_2020_on_2016|1100|${NAIP}_20160816.tif|${NAIP}_20200831.tif|$NAIP_OPTS"
  "heldout|naip_2012_on_2020|1200|${NAIP}_20200831.tif|${NAIP}_20120731.tif|$NAIP_OPTS"
  "heldout|ftan_0p41_on_0p20_auto|1300|$FTAN20|$FTAN41|--altitude-m 600 --speed-mps 25 --ground-elevation-m 1650 $FTAN_TERRAIN"
  "heldout|landquart_auto_fast|1400|$LANDQ|$LANDQ|--altitude-m 700 --speed-mps 32 --ground-elevation-m 525 $LANDQ_TERRAIN"
  "heldout|banepa_300m_20mps|1500|$BANEPA|$BANEPA|--route $ROOT/scripts/flights/banepa_route.csv --altitude-m 300 --speed-mps 20 --ground-elevation-m 1450"
)

SEED_FROM=${SEED_FROM:-1}
for set in $SETS; do
  mkdir -p "$OUT/$set"
  RUNS=$OUT/$set/runs.tsv
  rm -f "$RUNS" "$OUT/$set/rows.md" "$OUT/$set/unflyable.txt"
  for spec in "${FLIGHTS[@]}"; do
    IFS='|' read -r s name base map camera opts <<< "$spec"
    [ "$s" = "$set" ] || continue
    [ -z "${ONLY:-}" ] || [[ "$name" =~ $ONLY ]] || continue
    flown=0
    for k in $(seq "$SEED_FROM" $((SEED_FROM + SEEDS + 4))); do
      [ "$flown" -lt "$SEEDS" ] || break
      seed=$((base + k))
      dir=$OUT/$set/$name-$seed
      rm -rf "$dir"
      mkdir -p "$dir"
      # shellcheck disable=SC2086
      if ! "$BIN" simulate --map "$map" --render-from "$camera" --out "$dir/dataset" --seed "$seed" --duration-s "$DURATION" \
          --season 1 $BLANKS $opts $WORLD > "$dir.sim.log" 2>&1; then
        # A route the simulator cannot fly (terrain above it, no automatic route over the imagery)
        # says nothing about the estimator: the next seed replaces it, and the table counts it.
        echo "$set $name-$seed: simulate failed, replaced by the next seed: $(tail -1 "$dir.sim.log")" >&2
        echo "$name" >> "$OUT/$set/unflyable.txt"
        continue
      fi
      if ! "$BIN" replay "$dir/dataset" --out "$dir/report" --table-row "$name-$seed" "$OUT/$set/rows.md" > "$dir.replay.log" 2>&1; then
        echo "$set $name-$seed: replay failed (see $dir.replay.log)" >&2
        continue
      fi
      run_line "$name" "$dir.replay.log" >> "$RUNS"
      flown=$((flown + 1))
      echo "$set $name-$seed: $(tail -1 "$OUT/$set/rows.md")"
    done
  done
  [ -f "$RUNS" ] || continue
  aggregate "$RUNS" > "$OUT/$set/summary.md"
  if [ -f "$OUT/$set/unflyable.txt" ]; then
    echo "Seeds the simulator could not fly, each replaced by the next: $(sort "$OUT/$set/unflyable.txt" | uniq -c | awk '{printf "%s%s x%d", (NR > 1 ? ", " : ""), $2, $1}')" >> "$OUT/$set/summary.md"
  fi
  echo
  echo "## $set (${SEEDS} seeds per flight, ${DURATION} s, world ${WORLD_OFF:+off}${WORLD_OFF:-on})"
  cat "$OUT/$set/summary.md"
done
