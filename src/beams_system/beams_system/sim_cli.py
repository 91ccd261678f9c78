"""``beams-sim``: the offline pipeline from the command line — accuracy as a statistic.

    beams-sim [--system FILE] [--scenario FILE] [--duration S] [--runs N] [--seed K]
              [--workers W | --dask ADDRESS|local] [--json] [--plot F.png]
    beams-sim --random-sites N [--site-seed K] ...     N generated sites, one run each
    beams-sim --replay DIR [--robot NS] [--param NODE.NAME=VALUE ...] [--json]
                                                       a recording's inputs through the filter

Each run is ``beams_system.offline.simulate`` (the nodes' cores in simulated time, no DDS) with
its own seed; runs fan out over a process pool (``--workers``) or a ``dask.distributed`` cluster
(``--dask``: a scheduler address, or ``local`` for a LocalCluster on this machine) through the
same ``concurrent.futures`` interface. The JSON gives, per figure, the mean over the runs and its
95 % confidence interval (Student t), and every run's value.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import gc
import json
import math
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from interfaces_py.errors import ConfigError


def _run_one(job: tuple) -> dict:
    """One offline run (top level: it crosses process and dask boundaries). ``job``: (system
    file, scenario file or None, duration [s], seed), or with a loaded SystemSpec in place of
    the files (in this process: the spec beams-sim validated before its clock started)."""
    system, scenario_path, duration_s, seed = job
    from .offline import simulate
    from .system_file import SystemSpec, load_system

    spec = system if isinstance(system, SystemSpec) else \
        load_system(system, None, scenario_path)
    return asdict(simulate(spec, duration_s, seed))


def interval(values) -> dict:
    """{'mean', 'ci95': [lo, hi], 'per_run'} of the finite values (t interval of the mean)."""
    from scipy.stats import t as student

    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    out = {'mean': None, 'ci95': [None, None], 'per_run': [None if x is None else x
                                                            for x in values]}
    if v.size:
        m = float(v.mean())
        half = float(student.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)) \
            if v.size > 1 else math.inf
        out.update(mean=m, ci95=[m - half, m + half])
    return out


@contextlib.contextmanager
def executor(workers: int, dask: str | None):
    """A concurrent.futures executor: inline (1 worker), a process pool, or a dask cluster."""
    if dask:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=max(workers, 1), threads_per_worker=1,
                               host='127.0.0.1', dashboard_address=None) \
            if dask == 'local' else None
        client = Client(cluster if cluster is not None else dask)
        try:
            yield client.get_executor()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    elif workers > 1:
        # The pool forks this process. Cyclic garbage holding native handles (rclpy nodes and
        # contexts of a caller that used ROS before: a test, a notebook) is collected here first,
        # where their middleware is intact: collected in a child, their destructors ran into
        # middleware state a fork does not carry over (a worker segfaulted in its collector).
        gc.collect()
        with cf.ProcessPoolExecutor(max_workers=workers) as pool:
            yield pool
    else:
        class Inline(cf.Executor):
            def submit(self, fn, *args, **kwargs):
                f = cf.Future()
                f.set_result(fn(*args, **kwargs))
                return f
        yield Inline()


def run_jobs(jobs: list[tuple], workers: int = 1, dask: str | None = None,
             progress: bool = False) -> list[dict]:
    """Every job's result, in job order."""
    with executor(workers, dask) as ex:
        futures = [ex.submit(_run_one, job) for job in jobs]
        bar = None
        if progress:
            try:
                from tqdm import tqdm
                bar = tqdm(total=len(futures), unit='run', file=sys.stderr)
            except ImportError:
                bar = None
        results = []
        for f in futures:
            results.append(f.result())
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    return results


def summarise(results: list[dict], wall_s: float) -> dict:
    """The JSON report of a set of runs (see the module doc)."""
    duration = results[0]['duration_s'] if results else 0.0
    out = {'runs': len(results), 'duration_s': duration, 'wall_s': wall_s,
           'speedup': (duration * len(results) / wall_s) if wall_s > 0 else None,
           'run_wall_s': interval([r['wall_s'] for r in results])}
    for key, name in (('position_rmse_m', 'position_rmse_m'),
                      ('heading_rmse_rad', 'heading_rmse_rad'),
                      ('within_3sigma_fraction', 'within_3sigma_fraction'),
                      ('position_crlb_rmse_m', 'position_crlb_rmse_m'),
                      ('heading_crlb_rmse_rad', 'heading_crlb_rmse_rad'),
                      ('position_efficiency', 'position_efficiency'),
                      ('heading_efficiency', 'heading_efficiency')):
        out[name] = interval([r['fused'].get(key) for r in results])
    for fix in ('triangulated_fix', 'irlps_fix'):
        out[fix] = {'position_rmse_m': interval([r[fix].get('position_rmse_m')
                                                 for r in results])}
    return out


def main(argv: list[str] | None = None) -> int:
    from .cli import default_system_file

    parser = argparse.ArgumentParser(prog='beams-sim', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--system', type=Path, default=None,
                        help='system file (default: the default system)')
    parser.add_argument('--scenario', type=Path, default=None,
                        help='scenario replacing the system file\'s')
    parser.add_argument('--random-sites', type=int, default=0, metavar='N',
                        help='N generated sites (beams-site), one run each')
    parser.add_argument('--site-seed', type=int, default=0, help='seed of the first site')
    parser.add_argument('--duration', type=float, default=60.0, help='simulated seconds per run')
    parser.add_argument('--runs', type=int, default=1)
    parser.add_argument('--seed', type=int, default=0, help='seed of the first run')
    parser.add_argument('--workers', type=int, default=1, help='processes (or dask workers)')
    parser.add_argument('--dask', default=None, metavar='ADDRESS|local',
                        help='run on a dask.distributed scheduler (or a LocalCluster)')
    parser.add_argument('--replay', type=Path, default=None, metavar='DIR',
                        help='a rosbag2 recording: feed its inputs through the localization '
                             '(beams_system.replay) and score them against its ground truth')
    parser.add_argument('--robot', default='/', help='with --replay: the robot\'s namespace')
    parser.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a node parameter (e.g. localization.'
                             'mahalanobis_gate_probability=0.99); repeatable')
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--plot', default=None, help='per-run RMSE figure (PNG)')
    args = parser.parse_args(argv)
    if args.replay is not None:
        return _replay_main(args)
    if args.duration <= 0 or args.runs < 1 or args.workers < 1 or args.random_sites < 0:
        print('beams-sim: --duration must be > 0, --runs and --workers >= 1', file=sys.stderr)
        return 2
    system = args.system or default_system_file()
    try:
        from .system_file import load_system

        if args.param:
            raise ConfigError('--param goes with --replay (runs take the system file\'s '
                              'parameters; edit it or pass another --system)')
        spec = load_system(system, None, args.scenario)   # refuse a bad file before any work
        if args.random_sites:
            from .sites import random_site, write_site

            folder = Path(tempfile.mkdtemp(prefix='beams-sim-sites-'))
            scenarios = [str(write_site(random_site(s), folder / f'site_{s}.yaml'))
                         for s in range(args.site_seed, args.site_seed + args.random_sites)]
            jobs = [(str(system), p, args.duration, args.seed) for p in scenarios]
        else:
            scen = str(args.scenario) if args.scenario else None
            # runs in this process take the spec just loaded (workers load their own)
            inline = args.workers == 1 and not args.dask
            jobs = [(spec if inline else str(system), scen, args.duration, args.seed + k)
                    for k in range(args.runs)]
    except ConfigError as exc:
        print(f'beams-sim: {exc}', file=sys.stderr)
        return 2
    # The pipeline's modules (filterpy and scipy.stats come with the EKF: ~0.7 s) are imported
    # before the clock starts, once per process like the interpreter itself: wall_s and speedup
    # are the runs' (a pool's workers still import inside it); startup_s says what it took.
    t_import = time.perf_counter()
    from . import offline  # noqa: F401
    startup_s = time.perf_counter() - t_import
    t0 = time.perf_counter()
    results = run_jobs(jobs, args.workers, args.dask, progress=sys.stderr.isatty())
    report = summarise(results, time.perf_counter() - t0)
    report['startup_s'] = startup_s
    if args.random_sites:
        report['sites'] = [{'scenario': j[1], 'position_rmse_m': r['fused'].get(
            'position_rmse_m'), 'heading_rmse_rad': r['fused'].get('heading_rmse_rad'),
            'within_3sigma_fraction': r['fused'].get('within_3sigma_fraction'),
            'position_efficiency': r['fused'].get('position_efficiency'),
            'heading_efficiency': r['fused'].get('heading_efficiency')}
            for j, r in zip(jobs, results)]
    if args.plot:
        from .plot import plot_runs
        plot_runs(report, args.plot)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        p, h = report['position_rmse_m'], report['heading_rmse_rad']
        print(f'{report["runs"]} run(s) of {report["duration_s"]:g} s in {report["wall_s"]:.2f} s '
              f'({report["speedup"]:.1f}x real time; modules imported before, in '
              f'{report["startup_s"]:.2f} s)')
        if p['mean'] is not None:
            print(f'position RMSE {100 * p["mean"]:.3f} cm (95 % CI {100 * p["ci95"][0]:.3f} .. '
                  f'{100 * p["ci95"][1]:.3f}), heading RMSE {math.degrees(h["mean"]):.3f} deg')
        b, hb = report['position_crlb_rmse_m'], report['heading_crlb_rmse_rad']
        if b['mean'] is not None:
            print(f'posterior CRLB {100 * b["mean"]:.3f} cm, {math.degrees(hb["mean"]):.3f} deg: '
                  f'efficiency {report["position_efficiency"]["mean"]:.2f} (position), '
                  f'{report["heading_efficiency"]["mean"]:.2f} (heading)')
    return 0


def _replay_main(args) -> int:
    from .cli import default_system_file, parse_overrides
    from .replay import replay
    from .system_file import load_system

    try:
        spec = load_system(args.system or default_system_file(), parse_overrides(args.param),
                           args.scenario)
        out = replay(args.replay, spec, args.robot)
    except ConfigError as exc:
        print(f'beams-sim: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        print(f'{out["recording"]}: {out["duration_s"]:.1f} s replayed in {out["wall_s"]:.2f} s '
              f'({out["speedup"]:.0f}x), inputs {out["messages_fused"]}')
        for k in ('fused', 'live'):
            if k in out and out[k].get('position_rmse_m') is not None:
                print(f'  {k}: position RMSE {100 * out[k]["position_rmse_m"]:.3f} cm, heading '
                      f'{math.degrees(out[k]["heading_rmse_rad"]):.3f} deg')
    return 0


if __name__ == '__main__':
    sys.exit(main())
