#!/usr/bin/env python3
"""How independent the fused satellite fixes' errors are, from replay reports (truth never reaches the
estimator; it is read here only). For each report folder (per_frame.csv, fixes.csv, matches.csv):

  1. autocorrelation of the fix error vectors (fix - truth) by time lag between fixes, pooled over the
     reports: E[e_i . e_j] / E|e|^2 (0: independent, 1: the same error);
  2. per report, the correlation between a fix's error vector and the estimate's error at its frame
     (the prior), split by request kind (own radius < 200 m, wide, voted): > 0 means the fix leans
     towards the prior's error instead of measuring the truth.

  scripts/fix_error_correlation.py REPORT_DIR ...   (e.g. OUT/naip_2012_on_2016/report)
"""
import csv
import math
import sys

R_EARTH_M = 6371000.0
LAG_BINS_S = [(0, 5), (5, 15), (15, 30), (30, 60), (60, 120), (120, 240)]


def ne_m(lat, lon, lat0, lon0):
    return ((lat - lat0) * math.pi / 180 * R_EARTH_M,
            (lon - lon0) * math.pi / 180 * R_EARTH_M * math.cos(math.radians(lat0)))


def load(rep):
    frames = {round(float(r['t_s']), 3): r for r in csv.DictReader(open(rep + '/per_frame.csv'))}
    fixes = {round(float(r['t_s']), 3): r for r in csv.DictReader(open(rep + '/fixes.csv')) if r['fused'] == '1'}
    out = []  # (t, kind, fix error NE, prior error NE)
    for m in csv.DictReader(open(rep + '/matches.csv')):
        t = round(float(m['t_s']), 3)
        if m['fused'] != '1' or t not in frames or t not in fixes:
            continue
        f, p = fixes[t], frames[t]
        lat0, lon0 = float(p['truth_lat']), float(p['truth_lon'])
        kind = 'voted' if m.get('voted') == '1' else ('own' if float(m['search_radius_m']) < 200 else 'wide')
        out.append((t, kind, ne_m(float(f['lat_deg']), float(f['lon_deg']), lat0, lon0),
                    ne_m(float(p['est_lat']), float(p['est_lon']), lat0, lon0)))
    return out


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def main(reports):
    pooled = {b: [0.0, 0] for b in LAG_BINS_S}
    sq = []
    for rep in reports:
        fx = load(rep)
        sq += [dot(e, e) for _, _, e, _ in fx]
        for i in range(len(fx)):
            for j in range(i + 1, len(fx)):
                lag = fx[j][0] - fx[i][0]
                for b in LAG_BINS_S:
                    if b[0] <= lag < b[1]:
                        pooled[b][0] += dot(fx[i][2], fx[j][2])
                        pooled[b][1] += 1
        line = rep
        for kind in ('own', 'wide', 'voted'):
            v = [x for x in fx if x[1] == kind]
            if len(v) < 3:
                continue
            ff = sum(dot(e, e) for _, _, e, _ in v) / len(v)
            pp = sum(dot(p, p) for _, _, _, p in v) / len(v)
            fp = sum(dot(e, p) for _, _, e, p in v) / len(v)
            corr = fp / math.sqrt(ff * pp) if ff > 0 and pp > 0 else float('nan')
            line += f" | {kind} n={len(v)} fix-prior corr {corr:+.2f}, prior rms {math.sqrt(pp):.1f} m, fix rms {math.sqrt(ff):.1f} m"
        print(line)
    if not sq:
        print("no fused fixes")
        return
    var = sum(sq) / len(sq)
    print(f"\n{len(sq)} fused fixes, rms error {math.sqrt(var):.1f} m; autocorrelation by lag:")
    for b in LAG_BINS_S:
        s, n = pooled[b]
        if n:
            print(f"  {b[0]:3d}-{b[1]:3d} s: {n:6d} pairs, {s / n / var:+.2f}")


if __name__ == '__main__':
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
