#!/usr/bin/env bash
# One closed-loop flight in real time, as test_closed_loop flies it: autopilot-sim (the simulated
# ArduPlane) on the demo route over Ftan, 400 m, a 12 s cloud span, and `orthonav run` against it with
# the camera rendered at the simulator's true pose. Attitude errors of a real installation optional.
#
#   scripts/live_flight.sh OUT_DIR [MOUNT_R/P/Y_DEG] [AHRS_SLOW_TILT_DEG]   (defaults 0/0/0 and 0)
#
# Prints the score of the GPS_INPUT the autopilot received and the filter's camera and AHRS tilt at the
# end; OUT_DIR/rec is the recording (`orthonav replay OUT_DIR/rec`). Needs nothing else running on the
# machine: the flight is real time. ORTHONAV_BIN: another build.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${ORTHONAV_BIN:-$ROOT/build/bin/orthonav}
OUT=${1:?give OUT_DIR}
MOUNT=${2:-0/0/0}
AHRS=${3:-0}
MAP=$ROOT/data/swissimage_ftan/ftan_0p41m.tif
rm -rf "$OUT" && mkdir -p "$OUT" && cd "$OUT"
PORT=$((23000 + RANDOM % 2000))
"$BIN" autopilot-sim --map "$MAP" --duration-s 130 --ground-elevation-m 1650 --listen "tcp://127.0.0.1:$PORT" \
  --out sim --route "$ROOT/data/demo_route.csv" --seed 5 --blank 40:52 --ahrs-slow-tilt-deg "$AHRS" > sim.out 2> sim.err &
SIM=$!
sleep 0.3
"$BIN" run --fc "tcp://127.0.0.1:$PORT" --camera "render:$MAP,season=1.0,seed=5,mount=$MOUNT" --map "$MAP" \
  --ground-elevation-m 1650 --status-every-s 0 --duration-s 138 --thermal-source none --record rec > run.out 2> run.err
wait $SIM
python3 - <<'PY'
import json
s = json.load(open("sim/score.json"))
print("live: within 10/20/50 m %.1f / %.1f / %.1f %%, median %.2f m, max %.1f m, calib 1x/2x %.0f / %.0f %%, rate %.2f Hz"
      % (100 * s["within_10m"], 100 * s["within_20m"], 100 * s["within_50m"], s["median_m"], s["max_m"],
         100 * s["calib_1x"], 100 * s["calib_2x"], s["rate_hz"]))
nav = None
for line in open("run.out"):
    if "final_status" in line:
        nav = json.loads(line)["final_status"]["estimator"]["nav"]
if nav:
    print("filter at the end: camera tilt (%+.2f, %+.2f) +- %.2f deg, AHRS slow error (%+.2f, %+.2f) +- %.2f deg"
          % (*nav["camera_tilt_deg"], nav["camera_tilt_sigma_deg"][0], *nav["ahrs_tilt_deg"], nav["ahrs_tilt_sigma_deg"][0]))
PY
