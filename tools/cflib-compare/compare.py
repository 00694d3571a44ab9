#!/usr/bin/env python3
"""Synthetic comparison: lhgeo vs cflib 0.1.34 on the same simulated sessions.

For every scene preset and seed: `lhgeo simulate` (reference samples averaged over
--reference-averaging packets) writes a session and its truth; `lhgeo solve` and
run_cflib.py solve the same session; both geometries are compared with the truth.
Prints a markdown table (means over seeds) and writes all per-run figures as JSON.
Runs are cached in --work (a step whose output exists is not re-run): delete a run's folder to redo it.

Run with the venv's Python (needs PyYAML and numpy, both pulled in by cflib):
    /work/venv-cflib/bin/python tools/cflib-compare/compare.py --lhgeo $CARGO_TARGET_DIR/release/lhgeo
"""
import argparse
import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import yaml

HERE = pathlib.Path(__file__).resolve().parent


def read_geos(path):
    """Base-station poses of a system-config YAML: {id: (origin, rotation rows)}."""
    with open(path) as f:
        geos = yaml.safe_load(f)['geos']
    return {int(k): (np.array(v['origin'], float), np.array(v['rotation'], float)) for k, v in geos.items()}


def errors(truth, solved):
    """Position errors (mm) and rotation errors (deg) of the truth's stations; None if any is missing."""
    if not all(b in solved for b in truth):
        return None
    pos = [1e3 * np.linalg.norm(solved[b][0] - t) for b, (t, _) in truth.items()]
    rot = []
    for b, (_, r) in truth.items():
        c = (np.trace(r.T @ solved[b][1]) - 1) / 2
        rot.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return {'pos_mean_mm': float(np.mean(pos)), 'pos_max_mm': float(np.max(pos)), 'rot_max_deg': float(np.max(rot)),
            'shape_mean_mm': shape_error(np.array([t for t, _ in truth.values()]),
                                         np.array([solved[b][0] for b in truth]))}


def shape_error(truth, est):
    """Mean position error (mm) after the best similarity transform est → truth (Umeyama):
    the gauge (origin, x-axis, xy-plane, scale) taken out."""
    mt, me = truth.mean(0), est.mean(0)
    u, d, vt = np.linalg.svd((truth - mt).T @ (est - me))
    s = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    r = u @ s @ vt
    scale = np.trace(np.diag(d) @ s) / ((est - me) ** 2).sum()
    fitted = (scale * (r @ (est - me).T)).T + mt
    return float(1e3 * np.linalg.norm(fitted - truth, axis=1).mean())


def run(cmd, **kw):
    t0 = time.perf_counter()
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    return p, time.perf_counter() - t0


def one(args, preset, seed):
    """Simulate, solve with both, compare with the truth. Steps whose outputs exist are not re-run."""
    d = args.work / f'{preset}-{seed}'
    d.mkdir(parents=True, exist_ok=True)
    session, truth = d / 'session.yaml', d / 'truth.yaml'
    ours, report, cfl, creport = d / 'ours.yaml', d / 'ours.json', d / 'cflib.yaml', d / 'cflib.json'
    steps = [
        (truth, [args.lhgeo, '-q', 'simulate', '--preset', preset, '--seed', seed,
                 '--reference-averaging', args.reference_averaging, '--out', session, '--truth', truth]),
        (report, [args.lhgeo, '-q', 'solve', session, '--out', ours, '--report', report,
                  '--reference-weight', args.reference_weight]),
        (creport, [args.python, HERE / 'run_cflib.py', session, '--out', cfl, '--report', creport]
         + (['--max-nfev', args.max_nfev] if args.max_nfev else [])),
    ]
    for out, cmd in steps:
        if not out.exists():
            p, _ = run(cmd)
            if not out.exists():
                sys.exit(f'{" ".join(map(str, cmd))}: {p.stderr}')
    truth_geos = read_geos(truth)
    r, c = json.loads(report.read_text()), json.loads(creport.read_text())
    # `lhgeo solve` writes the config only when the solution is usable (exit status 0).
    return {'preset': preset, 'seed': seed, 'ours': {
        'ok': ours.exists(), 'converged': r['converged'], 'time_s': r['timings_ms']['total'] / 1e3,
        'used': r['samples']['used'], 'estimation': r['samples']['total'] - r['samples']['verification'],
        'errors': errors(truth_geos, read_geos(ours)) if ours.exists() else None,
    }, 'cflib': {
        'ok': c['progress_is_ok'], 'converged': c['has_converged'],
        'time_s': c['estimate_geometry_s'], 'load_ippe_s': c['load_and_ippe_s'],
        'used': c['samples']['used'], 'estimation': c['samples']['estimation'],
        'nfev': (c['least_squares'] or {}).get('nfev'), 'failure': None if c['progress_is_ok'] else c['progress_info'],
        'errors': errors(truth_geos, read_geos(cfl)) if c['progress_is_ok'] else None,
    }}


def mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else float('nan')


def table(results, scenes):
    rows = ['| scene | seeds | solver | BS pos. error mean (mm) | BS pos. error max (mm) | rot. error max (°) '
            '| worst seed: pos. max (mm) | shape error, gauge removed (mm) | time (s) | samples kept | converged '
            '| usable |',
            '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for preset, _ in scenes:
        runs = [r for r in results if r['preset'] == preset]
        for who in ('ours', 'cflib'):
            rs = [r[who] for r in runs]
            errs = [x['errors'] for x in rs if x['errors']]
            if errs:
                worst = max(range(len(runs)), key=lambda i: (rs[i]['errors'] or {}).get('pos_max_mm', -1))
                err_cols = (f"{mean(e['pos_mean_mm'] for e in errs):.3f} | {mean(e['pos_max_mm'] for e in errs):.3f} "
                            f"| {mean(e['rot_max_deg'] for e in errs):.4f} "
                            f"| {rs[worst]['errors']['pos_max_mm']:.3f} (seed {runs[worst]['seed']}) "
                            f"| {mean(e['shape_mean_mm'] for e in errs):.3f}")
            else:
                err_cols = '- | - | - | - | -'
            rows.append(f"| {preset} | {len(runs)} | {who} | {err_cols} | {mean(x['time_s'] for x in rs):.3f} "
                        f"| {mean(x['used'] for x in rs):.1f} / {mean(x['estimation'] for x in rs):.0f} "
                        f"| {sum(x['converged'] for x in rs)}/{len(rs)} | {sum(x['ok'] for x in rs)}/{len(rs)} |")
    rows += ['', '| scene | seeds both usable | ours/cflib pos. mean (mean of ratios) | ours better (pos. mean) '
             '| ours/cflib pos. max | ours better (pos. max) | ours/cflib shape | ours better (shape) |',
             '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for preset, _ in scenes:
        both = [(r['ours']['errors'], r['cflib']['errors']) for r in results
                if r['preset'] == preset and r['ours']['errors'] and r['cflib']['errors']]
        cols = []
        for k in ('pos_mean_mm', 'pos_max_mm', 'shape_mean_mm'):
            cols.append(f"{mean(o[k] / c[k] for o, c in both):.3f} | {sum(o[k] < c[k] for o, c in both)}/{len(both)}")
        rows.append(f"| {preset} | {len(both)} | " + ' | '.join(cols) + ' |')
    return '\n'.join(rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--lhgeo', type=pathlib.Path, required=True, help='the lhgeo binary')
    ap.add_argument('--python', default=sys.executable, help='Python with cflib 0.1.34 (default: this one)')
    ap.add_argument('--scenes', default='a:10,c:10,b:5,outliers:10', help='preset:seeds,... (seeds 1..n)')
    ap.add_argument('--work', type=pathlib.Path, default=pathlib.Path('/tmp/cflib-compare'))
    ap.add_argument('--reference-averaging', type=int, default=50)
    ap.add_argument('--reference-weight', type=float, default=50)
    ap.add_argument('--max-nfev', type=int, help='passed to run_cflib.py (default: cflib\'s 100)')
    ap.add_argument('--json', type=pathlib.Path, help='write all per-run results here')
    args = ap.parse_args()
    scenes = [(p, int(n)) for p, n in (s.split(':') for s in args.scenes.split(','))]
    results = []
    for preset, n in scenes:
        for seed in range(1, n + 1):
            r = one(args, preset, seed)
            o, c = r['ours'], r['cflib']
            fmt = lambda x: f"{x['errors']['pos_max_mm']:.3f} mm" if x['errors'] else 'failed'
            print(f"{preset} seed {seed}: ours {fmt(o)} {o['time_s']:.2f} s, "
                  f"cflib {fmt(c)} {c['time_s']:.2f} s nfev {c['nfev']}", file=sys.stderr)
            results.append(r)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    print(table(results, scenes))


if __name__ == '__main__':
    main()
