#!/usr/bin/env python3
# How well replays learned the simulated camera's time offset:
#   scripts/offset_summary.py TAG SET_DIR...
# reads each run's RUN.replay_TAG.log (scripts/eval_flights.sh --replay-with BIN TAG SET_DIR; TAG "plain" is
# RUN.replay.log) for the filter's final "camera exposure after its frame stamps" estimate and sigma, and the
# dataset's flight.yaml for the offset the simulator drew ("camera N ms after its timestamp"). Prints, over the
# runs: the NEES (mean squared error over sigma^2; 1 when the sigma is honest), the mean absolute error, the
# least-squares slope of estimate on truth through 0 (1 when unbiased), and the runs whose offset is over 50 ms.
import glob, os, re, sys

if len(sys.argv) < 3:
    sys.exit("usage: offset_summary.py TAG SET_DIR...")
tag = sys.argv[1]
suffix = ".replay.log" if tag == "plain" else f".replay_{tag}.log"
rows = []
for d in sys.argv[2:]:
    for log in sorted(glob.glob(os.path.join(d, "*" + suffix))):
        run = os.path.basename(log)[: -len(suffix)]
        notes = os.path.join(d, run, "dataset", "flight.yaml")
        if not os.path.exists(notes):
            continue
        truth = re.search(r"camera ([0-9.]+) ms after its timestamp", open(notes).read())
        est = re.search(r"camera exposure after its frame stamps \(filter, at the end\): ([+-][0-9.]+) \+- ([0-9.]+) ms",
                        open(log).read())
        if truth and est:
            rows.append((run, float(truth.group(1)), float(est.group(1)), float(est.group(2))))
if not rows:
    sys.exit(f"no run with both a drawn offset and a filter estimate under tag {tag}")
n = len(rows)
nees = sum(((e - t) / s) ** 2 for _, t, e, s in rows) / n
mae = sum(abs(e - t) for _, t, e, _ in rows) / n
slope = sum(e * t for _, t, e, _ in rows) / max(1e-9, sum(t * t for _, t, _, _ in rows))
print(f"{tag}: {n} runs, NEES {nees:.1f}, mean |error| {mae:.1f} ms, estimate/truth slope {slope:.2f}")
big = [r for r in rows if r[1] > 50.0]
if big:
    print("  offsets > 50 ms: " + ", ".join(f"{run} {t:.1f} -> {e:.1f} +- {s:.1f}" for run, t, e, s in big))
