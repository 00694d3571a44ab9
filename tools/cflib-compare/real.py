#!/usr/bin/env python3
"""Real data: lhgeo vs cflib 0.1.34 on held-back samples of the lighthouse16 recording.

Imports the recording with `lhgeo import-raw` (read from its folder, never copied), then per
split seed holds back a seeded random 20 % of the space samples (fit.yaml keeps every reference
sample, held.yaml gets the held-back ones), solves fit.yaml with lhgeo and with cflib
(run_cflib.py, ~90 s), and evaluates held.yaml with `lhgeo evaluate` against both solutions and
the committed Lighthouse_x16.yaml. Prints markdown tables; runs are cached in --work (delete
a split's result.json to redo its lhgeo steps, its cflib.json to redo cflib).

    /work/venv-cflib/bin/python tools/cflib-compare/real.py --lhgeo $CARGO_TARGET_DIR/release/lhgeo \\
        --data /work/shared/data/lighthouse16 --seeds 1,2,3
"""
import argparse
import json
import pathlib
import random
import subprocess
import sys

import numpy as np
import yaml

from compare import HERE, read_geos, run

FILES = {  # file → import-raw option, as crates/cli/tests/real_recording_accuracy.rs maps them
    '1_Origin_2025-03-12-rots.txt': '--origin',
    '2_X-axis_2025-03-12-rots.txt': '--x-axis',
    '3_XY-plane_pointA_2025-03-12-rots.txt': '--xy-plane',
    '4_XY-plane_pointB_2025-03-12-rots.txt': '--xy-plane',
    '5_XY-plane_pointC_2025-03-12-rots.txt': '--xy-plane',
    '6_XY-plane_pointD_2025-03-12-rots.txt': '--xy-plane',
    '7_Samples_2025-03-12-rots.txt': '--space',
}
CALIBS, REFERENCE = '8_Calibs_2025-03-12.yaml', 'Lighthouse_x16.yaml'


class Tagged:
    """A YAML node with a custom tag (!LhCfPoseSample, …), kept as is without importing cflib."""

    def __init__(self, tag, value):
        self.tag, self.value = tag, value


class Loader(yaml.SafeLoader):
    pass


class Dumper(yaml.SafeDumper):
    pass


def _construct(loader, suffix, node):
    if isinstance(node, yaml.MappingNode):
        return Tagged('!' + suffix, loader.construct_mapping(node, deep=True))
    return Tagged('!' + suffix, loader.construct_sequence(node, deep=True))


def _represent(dumper, t):
    if isinstance(t.value, dict):
        return dumper.represent_mapping(t.tag, t.value)
    return dumper.represent_sequence(t.tag, t.value)


Loader.add_multi_constructor('!', _construct)
Dumper.add_representer(Tagged, _represent)


def split(session, seed, fit_path, held_path):
    """Hold back a seeded random 20 % of the space samples; fit keeps all reference samples."""
    with open(session) as f:
        doc = yaml.load(f, Loader=Loader)
    data = doc['data'].value
    rnd = random.Random(seed)
    mask = [rnd.random() < 0.2 for _ in data['xyz_space']]
    fit = dict(data, xyz_space=[s for s, m in zip(data['xyz_space'], mask) if not m])
    empty = Tagged('!LhCfPoseSample', {'angles_calibrated': {}})
    held = {'sensor_positions': data['sensor_positions'], 'origin': empty,
            'x_axis': [], 'xy_plane': [], 'verification': [],
            'xyz_space': [s for s, m in zip(data['xyz_space'], mask) if m]}
    for path, d in ((fit_path, fit), (held_path, held)):
        with open(path, 'w') as f:
            yaml.dump({'file_type_version': 1, 'data': Tagged('!LhGeoInputContainerData', d)}, f, Dumper=Dumper,
                      default_flow_style=False)
    return len(fit['xyz_space']), len(held['xyz_space'])


def check(p, what):
    if p.returncode not in (0, 1):
        sys.exit(f'{what}: {p.stderr}')


def one(args, seed, session):
    d = args.work / f'split-{seed}'
    done = d / 'result.json'
    if done.exists():
        return json.loads(done.read_text())
    d.mkdir(parents=True, exist_ok=True)
    fit, held = d / 'fit.yaml', d / 'held.yaml'
    n_fit, n_held = split(session, seed, fit, held)
    res = {'seed': seed, 'fit_space_samples': n_fit, 'held_samples': n_held}
    # --force: the held-back comparison needs our geometry whatever the verdict
    # (recorded as 'usable'); without it an unusable solve writes none
    p, _ = run([args.lhgeo, '-q', 'solve', fit, '--out', d / 'ours.yaml', '--report', d / 'ours.json',
                '--reference-weight', args.reference_weight, '--force'])
    check(p, 'lhgeo solve')
    r = json.loads((d / 'ours.json').read_text())
    res['ours'] = {'converged': r['converged'], 'usable': r['usable'], 'time_s': r['timings_ms']['total'] / 1e3,
                   'used': r['samples']['used'], 'total': r['samples']['total']}
    if not (d / 'cflib.json').exists():  # minutes: kept when only lhgeo changed (delete it to redo)
        p, _ = run([args.python, HERE / 'run_cflib.py', fit, '--out', d / 'cflib.yaml', '--report', d / 'cflib.json'])
        check(p, 'run_cflib')
    c = json.loads((d / 'cflib.json').read_text())
    res['cflib'] = {'converged': c['has_converged'], 'usable': c['progress_is_ok'], 'time_s': c['estimate_geometry_s'],
                    'load_ippe_s': c['load_and_ippe_s'], 'used': c['samples']['used'],
                    'total': c['samples']['estimation'], 'nfev': (c['least_squares'] or {}).get('nfev')}
    configs = {'ours': d / 'ours.yaml', 'cflib': d / 'cflib.yaml', 'committed': args.data / REFERENCE}
    for name, cfg in configs.items():
        p, _ = run([args.lhgeo, '-q', 'evaluate', held, '--config', cfg, '--report', d / f'eval-{name}.json'])
        check(p, f'evaluate {name}')
        e = json.loads((d / f'eval-{name}.json').read_text())
        res.setdefault(name, {})['held'] = {'median_rad': e['sample_residual_median_rad'],
                                            'rms_rad': e['residual_rms_rad'], 'evaluated': e['samples']['used']}
    ref = read_geos(configs['committed'])
    for name in ('ours', 'cflib'):
        geos = read_geos(configs[name])
        res[name]['distance_to_committed_m'] = {b: float(np.linalg.norm(geos[b][0] - ref[b][0])) for b in sorted(geos)}
    done.write_text(json.dumps(res, indent=1))
    return res


def tables(results):
    out = ['| split seed | held | solver | held-back per-sample residual median (µrad) | held-back RMS (µrad) '
           '| distance to Lighthouse_x16: median / max of 15 (cm) | BS 14 (m) | converged | samples used | time (s) |',
           '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in results:
        for name in ('ours', 'cflib', 'committed'):
            x, h = r[name], r[name]['held']
            if name == 'committed':
                dist, fit = '-', '- | - | - | -'
            else:
                dd = {int(b): v for b, v in x['distance_to_committed_m'].items()}
                rest = [v for b, v in dd.items() if b != 14]
                dist = f"{100 * np.median(rest):.1f} / {100 * max(rest):.1f}"
                fit = (f"{dd.get(14, float('nan')):.3f} | {x['converged']} | {x['used']} / {x['total']} "
                       f"| {x['time_s']:.2f}")
            out.append(f"| {r['seed']} | {r['held_samples']} | {name} | {1e6 * h['median_rad']:.2f} | "
                       f"{1e6 * h['rms_rad']:.2f} | {dist} | {fit} |")
    out += ['', '| split seed | median ours/cflib | median ours/committed | median cflib/committed '
            '| RMS ours/cflib | RMS ours/committed | RMS cflib/committed |', '|---' * 7 + '|']
    for r in results:
        m = {n: r[n]['held']['median_rad'] for n in ('ours', 'cflib', 'committed')}
        s = {n: r[n]['held']['rms_rad'] for n in ('ours', 'cflib', 'committed')}
        ratios = [m['ours'] / m['cflib'], m['ours'] / m['committed'], m['cflib'] / m['committed'],
                  s['ours'] / s['cflib'], s['ours'] / s['committed'], s['cflib'] / s['committed']]
        out.append(f"| {r['seed']} | " + ' | '.join(f'{x:.3f}' for x in ratios) + ' |')
    out += ['', '| split seed | ' + ' | '.join(f'BS {b}' for b in range(16)) + ' |', '|---' * 17 + '|']
    for r in results:
        for name in ('ours', 'cflib'):
            dd = {int(b): v for b, v in r[name]['distance_to_committed_m'].items()}
            out.append(f"| {r['seed']} {name} | " + ' | '.join(f"{100 * dd[b]:.1f}" if b in dd else '-'
                                                            for b in range(16)) + ' |')
    return '\n'.join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--lhgeo', type=pathlib.Path, required=True)
    ap.add_argument('--data', type=pathlib.Path, required=True, help='folder of the lighthouse16 recording')
    ap.add_argument('--python', default=sys.executable, help='Python with cflib 0.1.34 (default: this one)')
    ap.add_argument('--seeds', default='1,2,3')
    ap.add_argument('--reference-weight', type=float, default=1, help='lhgeo solve --reference-weight (CLI default 1)')
    ap.add_argument('--work', type=pathlib.Path, default=pathlib.Path('/tmp/cflib-compare-real'))
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    session = args.work / 'all.yaml'
    if not session.exists():
        cmd = [args.lhgeo, '-q', 'import-raw', '--calib', args.data / CALIBS, '--out', session]
        for name, opt in FILES.items():
            cmd += [opt, args.data / name]
        p, _ = run(cmd)
        if p.returncode != 0:
            sys.exit(f'import-raw: {p.stderr}')
    results = []
    for seed in (int(s) for s in args.seeds.split(',')):
        results.append(one(args, seed, session))
        print(f'split {seed} done', file=sys.stderr)
    (args.work / 'results.json').write_text(json.dumps(results, indent=1))
    print(tables(results))


if __name__ == '__main__':
    main()
