#!/usr/bin/env python3
"""Solve a cflib geometry-estimation session YAML with cflib itself.

Loads the session the way cflib does (LhGeoInputContainer.populate_from_file_yaml,
which runs IPPE on every sample), then runs LhGeoEstimationManager.estimate_geometry
on a deep copy of the container data, exactly as cflib's SolverThread does. Writes the
solved geometry as a cflib system-config YAML (LighthouseConfigFileManager.write) and a
JSON summary.

Needs cflib 0.1.34 (GPL, installed from PyPI into a venv; never vendored):
    python3 -m venv /work/venv-cflib && /work/venv-cflib/bin/pip install cflib==0.1.34
"""
import argparse
import collections
import json
import time

import numpy as np
import scipy.optimize
from cflib.crazyflie.mem import LighthouseBsGeometry
from cflib.localization import lighthouse_geometry_solver as solver_module
from cflib.localization.lighthouse_cf_pose_sample import LhCfPoseSampleType
from cflib.localization.lighthouse_config_manager import LighthouseConfigFileManager
from cflib.localization.lighthouse_geo_estimation_manager import LhGeoEstimationManager
from cflib.localization.lighthouse_geo_estimation_manager import LhGeoInputContainer


def record_least_squares(calls):
    """Wrap scipy's least_squares (cflib's solver looks it up at call time) to record nfev etc."""
    original = scipy.optimize.least_squares

    def wrapper(*args, **kwargs):
        result = original(*args, **kwargs)
        calls.append({'nfev': int(result.nfev), 'njev': int(result.njev or 0), 'status': int(result.status),
                      'cost': float(result.cost), 'residuals': int(result.fun.size),
                      'parameters': int(result.x.size), 'message': str(result.message)})
        return result

    scipy.optimize.least_squares = wrapper


def set_max_nfev(n):
    """cflib 0.1.34 sets SolverData.max_nr_iter = 100 in __init__; override it."""
    init = solver_module.SolverData.__init__

    def patched(self):
        init(self)
        self.max_nr_iter = n

    solver_module.SolverData.__init__ = patched


def stats(s):
    return None if s is None else {'mean': float(s.mean), 'max': float(s.max), 'std': float(s.std)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('session', help='cflib geometry-estimation session YAML')
    ap.add_argument('--out', required=True, help='system-config YAML to write')
    ap.add_argument('--report', help='JSON summary to write')
    ap.add_argument('--max-nfev', type=int,
                    help='override cflib\'s fixed max_nfev (100 in 0.1.34; monkeypatched)')
    args = ap.parse_args()

    calls = []
    record_least_squares(calls)
    if args.max_nfev:
        set_max_nfev(args.max_nfev)

    t0 = time.perf_counter()
    container = LhGeoInputContainer(np.zeros((4, 3)))
    with open(args.session, encoding='UTF8') as f:
        container.populate_from_file_yaml(f)  # runs IPPE on every sample
    t1 = time.perf_counter()
    data = container.get_data_copy()  # as SolverThread.run
    solution = LhGeoEstimationManager.estimate_geometry(data)
    t2 = time.perf_counter()

    geos = {}
    for bs_id, pose in solution.bs_poses.items():
        geo = LighthouseBsGeometry()
        geo.origin = pose.translation.tolist()
        geo.rotation_matrix = pose.rot_matrix.tolist()
        geo.valid = True
        geos[bs_id] = geo
    if solution.progress_is_ok:
        LighthouseConfigFileManager.write(args.out, geos=geos, system_type=LighthouseConfigFileManager.SYSTEM_TYPE_V2)

    estimation = [s for s in solution.samples if s.sample_type != LhCfPoseSampleType.VERIFICATION]
    status = collections.Counter(str(s.status) for s in estimation)
    summary = {
        'cflib_version': '0.1.34',
        'max_nfev': args.max_nfev or 100,
        'load_and_ippe_s': t1 - t0,
        'estimate_geometry_s': t2 - t1,
        'progress_is_ok': bool(solution.progress_is_ok),
        'progress_info': solution.progress_info,
        'general_failure_info': solution.general_failure_info,
        'has_converged': bool(solution.has_converged),
        'samples': {'estimation': len(estimation), 'used': status.get('OK', 0),
                    'rejected': len(estimation) - status.get('OK', 0), 'status': dict(status),
                    'verification': len(solution.samples) - len(estimation)},
        # scipy least_squares calls in order: the refinement (§4), then the aligner's (max_nfev 10)
        'least_squares': calls[0] if calls else None,
        'aligner_least_squares': calls[1] if len(calls) > 1 else None,
        'error_stats_m': stats(solution.error_stats) if solution.progress_is_ok else None,
        'verification_stats_m': stats(solution.verification_stats),
        'base_stations': sorted(int(b) for b in solution.bs_poses),
    }
    if args.report:
        with open(args.report, 'w') as f:
            json.dump(summary, f, indent=1)
    print(f"cflib: {'ok' if solution.progress_is_ok else 'FAILED at ' + solution.progress_info}, "
          f"converged {solution.has_converged}, {summary['samples']['used']} of {len(estimation)} samples, "
          f"{t2 - t1:.2f} s (+{t1 - t0:.2f} s load/IPPE)")
    return 0 if solution.progress_is_ok else 1


if __name__ == '__main__':
    raise SystemExit(main())
