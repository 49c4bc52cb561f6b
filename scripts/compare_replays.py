#!/usr/bin/env python3
# Before/after table of two replay tags over eval_flights datasets:
#   scripts/compare_replays.py BEFORE_TAG AFTER_TAG SET_DIR...
# reads each run's RUN.replay_TAG.log (scripts/eval_flights.sh --replay-with BIN TAG SET_DIR) and prints,
# per flight, median (worst) over the runs that have both: within 20 m, median error, max, calibration,
# fixes and fixes fused more than 30 m off; then the runs at >= 95 % and the paired better/worse counts.
# TAG "plain" is RUN.replay.log.
import re, sys, glob, os, statistics as st
bt, at = sys.argv[1], sys.argv[2]
def parse(f):
    t = open(f).read()
    w = re.search(r'within 10/20/50 m [0-9.]+ / ([0-9.]+)', t); m = re.search(r'^error median ([0-9.]+) m.*max ([0-9.]+) m; reported accuracy holds ([0-9.]+) % \(1x\), ([0-9.]+) %', t, re.M)
    ff = re.search(r'\((\d+) fused\), fix error', t); fx = re.search(r'(\d+) fixes \(', t)
    if not (w and m): return None
    return dict(w20=float(w.group(1)), med=float(m.group(1)), mx=float(m.group(2)), c1=float(m.group(3)), c2=float(m.group(4)), ff=int(ff.group(1)) if ff else 0, fx=int(fx.group(1)) if fx else 0)
def logname(d, run, tag):
    for cand in ([f'{run}.replay_{tag}.log'] if tag != 'plain' else [f'{run}.replay.log']):
        p = os.path.join(d, cand)
        if os.path.exists(p): return p
rows = {}
for d in sys.argv[3:]:
    for a in sorted(glob.glob(os.path.join(d, f'*.replay_{at}.log'))):
        run = os.path.basename(a)[:-len(f'.replay_{at}.log')]
        b = logname(d, run, bt)
        if not b: continue
        pb, pa = parse(b), parse(a)
        if pb and pa: rows.setdefault(run.rsplit('-', 1)[0], []).append((pb, pa))
print('| flight | runs | within 20 m | median error | max | calib 1x / 2x | fixes | fused > 30 m |')
print('|---|---|---|---|---|---|---|---|')
tot = [0, 0]
for f, rs in rows.items():
    def cell(k, worst):
        out = []
        for i in (0, 1):
            v = [r[i][k] for r in rs]
            out.append('%.1f (%.1f)' % (st.median(v), worst(v)))
        return ' → '.join(out)
    c = ' → '.join('%.0f / %.0f' % (st.median([r[i]['c1'] for r in rs]), st.median([r[i]['c2'] for r in rs])) for i in (0, 1))
    mx = ' → '.join('%.0f' % max(r[i]['mx'] for r in rs) for i in (0, 1))
    fx = ' → '.join('%d' % sum(r[i]['fx'] for r in rs) for i in (0, 1))
    ff = ' → '.join('%d' % sum(r[i]['ff'] for r in rs) for i in (0, 1))
    print(f'| {f} | {len(rs)} | {cell("w20", min)} % | {cell("med", max)} m | {mx} m | {c} % | {fx} | {ff} |')
    for r in rs: tot[0] += r[0]['w20'] >= 95; tot[1] += r[1]['w20'] >= 95
print(f'runs >= 95 % within 20 m: {tot[0]} -> {tot[1]} of {sum(len(r) for r in rows.values())}')
# Paired, run by run: better / worse by more than 0.5 point within 20 m, and by more than 0.2 m of median error.
pairs = [r for rs in rows.values() for r in rs]
w_up = sum(a['w20'] > b['w20'] + 0.5 for b, a in pairs); w_dn = sum(a['w20'] < b['w20'] - 0.5 for b, a in pairs)
m_up = sum(a['med'] < b['med'] - 0.2 for b, a in pairs); m_dn = sum(a['med'] > b['med'] + 0.2 for b, a in pairs)
print(f'paired: within 20 m better in {w_up}, worse in {w_dn}; median error better in {m_up}, worse in {m_dn} (of {len(pairs)})')
