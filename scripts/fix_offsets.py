#!/usr/bin/env python3
# Per run, the fused satellite fixes' offset from truth (interpolated at each fix's time): their mean
# north/east (a bias the filter cannot average away) and their spread about it.
#   scripts/fix_offsets.py TAG SET_DIR...   (reads RUN/report_TAG/fixes.csv and RUN/dataset/truth.csv)
import csv, sys, math, bisect, os, statistics as st
tag = sys.argv[1]
for d in sys.argv[2:]:
    for run in sorted(os.listdir(d)):
        rep = os.path.join(d, run, 'report_' + tag)
        if not os.path.isdir(rep): continue
        tr = list(csv.DictReader(open(os.path.join(d, run, 'dataset', 'truth.csv'))))
        ts = [float(r['t_s']) for r in tr]
        fx = [r for r in csv.DictReader(open(os.path.join(rep, 'fixes.csv'))) if r['fused'] == '1']
        dn, de = [], []
        for r in fx:
            t = float(r['t_s']); i = bisect.bisect_left(ts, t); i = min(max(i, 1), len(ts) - 1)
            a, b = tr[i - 1], tr[i]; w = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
            lat = float(a['lat_deg']) + w * (float(b['lat_deg']) - float(a['lat_deg']))
            lon = float(a['lon_deg']) + w * (float(b['lon_deg']) - float(a['lon_deg']))
            dn.append((float(r['lat_deg']) - lat) * 111320.0)
            de.append((float(r['lon_deg']) - lon) * 111320.0 * math.cos(math.radians(lat)))
        if not dn: continue
        mn, me = st.mean(dn), st.mean(de)
        sd = math.sqrt(st.pvariance(dn) + st.pvariance(de))
        print(f"{run:28s} fixes {len(dn):3d} mean N {mn:+6.1f} E {me:+6.1f} m (|mean| {math.hypot(mn,me):5.1f}), spread {sd:5.1f} m")
