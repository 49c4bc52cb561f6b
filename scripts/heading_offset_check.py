#!/usr/bin/env python3
"""How far the heading offset the matcher was given lies from the simulated AHRS error.

  scripts/heading_offset_check.py FLIGHT_DIR   (a flight of scripts/vision_flights.sh: dataset/ and report/)

The truth is the 31-frame running mean of AHRS yaw (frames.csv) minus true yaw (truth.csv), i.e. the AHRS
bias with its white noise averaged out; each match attempt's heading_offset_deg (matches.csv) is compared
with it. Prints the median, p90 and max of the absolute error and its mean per 30 s. Standard library only.
"""
import csv
import sys


def main(d):
    ahrs = {round(float(r["t_s"]), 3): float(r["yaw_deg"]) for r in csv.DictReader(open(d + "/dataset/frames.csv"))}
    true = {round(float(r["t_s"]), 3): float(r["yaw_deg"]) for r in csv.DictReader(open(d + "/dataset/truth.csv"))}
    ts = sorted(t for t in ahrs if t in true)
    err = [(ahrs[t] - true[t] + 180.0) % 360.0 - 180.0 for t in ts]
    bias = {}
    for i, t in enumerate(ts):
        w = err[max(0, i - 15):i + 16]
        bias[t] = sum(w) / len(w)
    e = []
    for r in csv.DictReader(open(d + "/report/matches.csv")):
        t = round(float(r["t_s"]), 3)
        if t in bias:
            e.append((float(r["t_s"]), float(r["heading_offset_deg"]) - bias[t]))
    if not e:
        sys.exit("no match attempts at frame times in " + d)
    a = sorted(abs(x) for _, x in e)
    print("%s: %d attempts, |offset - AHRS error| median %.2f, p90 %.2f, max %.2f deg" %
          (d, len(a), a[len(a) // 2], a[int(0.9 * (len(a) - 1))], a[-1]))
    for lo in range(0, int(max(t for t, _ in e)) + 1, 30):
        s = [x for t, x in e if lo <= t < lo + 30]
        if s:
            print("  %3d-%3d s: mean error %+.2f deg over %d attempts" % (lo, lo + 30, sum(s) / len(s), len(s)))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
