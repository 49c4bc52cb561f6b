#!/usr/bin/env python3
"""Refits the match budget's work model (vision::MatchBudgetOptions) from replay outputs.

  scripts/match_cost_fit.py FLIGHTS_DIR      (e.g. the OUT_DIR of scripts/vision_flights.sh)

Reads every FLIGHTS_DIR/*/report/matches.csv, fits ms ~ coarse * headings * coarse_Mpx + fine * fine_Mpx
+ source * stored_Mpx_read by least squares without a constant, and prints the coefficients and, per
flight, the measured and predicted mean cost. Standard library only.
"""
import csv
import glob
import sys


def solve(a, y):
    k = len(a[0])
    m = [[sum(r[i] * r[j] for r in a) for j in range(k)] + [sum(r[i] * v for r, v in zip(a, y))] for i in range(k)]
    for i in range(k):
        p = max(range(i, k), key=lambda r: abs(m[r][i]))
        m[i], m[p] = m[p], m[i]
        for r in range(k):
            if r != i:
                f = m[r][i] / m[i][i]
                m[r] = [x - f * z for x, z in zip(m[r], m[i])]
    return [m[i][k] / m[i][i] for i in range(k)]


def main(root):
    rows = []
    for path in sorted(glob.glob(root + "/*/report/matches.csv")):
        flight = path.split("/")[-3]
        for r in csv.DictReader(open(path)):
            c = int(r["coarse_px"])
            if c <= 0:
                continue
            x = [max(1, int(r["yaw_hypotheses"])) * c * c / 1e6, int(r["fine_px"]) ** 2 / 1e6,
                 float(r["source_kpx"]) / 1e3]
            rows.append((flight, float(r["ms"]), x))
    if not rows:
        sys.exit("no matches.csv with work sizes under " + root)
    coef = solve([x for _, _, x in rows], [ms for _, ms, _ in rows])
    print("coarse_ms_per_mpx %.1f  fine_ms_per_mpx %.1f  source_ms_per_mpx %.1f  (%d matches)" % (*coef, len(rows)))
    for flight in sorted({f for f, _, _ in rows}):
        sel = [(ms, sum(c * v for c, v in zip(coef, x))) for f, ms, x in rows if f == flight]
        meas = sum(m for m, _ in sel) / len(sel)
        pred = sum(p for _, p in sel) / len(sel)
        print("%-24s %4d matches, mean %6.1f ms, predicted %6.1f ms (%+.0f %%)" % (flight, len(sel), meas, pred,
                                                                               100 * (pred / meas - 1)))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
