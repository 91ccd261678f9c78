#!/usr/bin/env python3
"""Speed of the offline pipeline (beams-sim) on one core: simulated seconds per wall second,
and where the time goes.

    .venv/bin/python bench/bench_sim.py [--duration 20] [--runs 3] [--profile] [--json]

Each run is ``beams_system.offline.simulate`` of the default system and scenario (seeds 0, 1,
...), timed whole (wall and CPU); then one more run (seed 0) with every stage of the pipeline
wrapped in a timer gives the share of each stage, its calls and CPU µs per call (the
wrappers add ~1 µs a call, counted in the stage's figure). ``--profile`` adds cProfile's top functions by own time (stderr).
``--baseline FILE`` prints the speed-up against a previous ``--json`` output.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import functools
import json
import pstats
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# (stage, module, class or None, attribute): what each stage's timer wraps. Nested stages
# (e.g. the window search inside the turret step) are reported inside their parent's figure and
# subtracted from it in the "own" column.
STAGES = [
    ('turret: step (capture stream)', 'beams_sensor.simulation', 'TurretSimulator', 'step'),
    ('turret: find_windows', 'beams_sensor.simulation', None, 'find_windows'),
    ('turret: simulate_counts', 'beams_sensor.simulation', None, 'simulate_counts'),
    ('turret: edges_message', 'beams_sensor.simulation', 'TurretSimulator', 'edges_message'),
    ('decoder: BearingsDecoder.feed', 'beams_sensor.bearings', 'BearingsDecoder', 'feed'),
    ('localization: bearings (FusionCore)', 'localization.measurements', 'LocalizationInputs',
     'bearings'),
    ('localization: revolution fix', 'localization.fusion', 'FusionCore', '_close_revolution'),
    ('localization: dpoa (FusionCore)', 'localization.measurements', 'LocalizationInputs',
     'dpoa'),
    ('localization: TDOA fix', 'localization.fusion', 'FusionCore', '_tdoa_fix'),
    ('localization: odometry', 'localization.fusion', 'FusionCore', 'add_odometry'),
    ('localization: pose', 'localization.fusion', 'FusionCore', 'pose'),
    ('irlps: cell.measure', 'irlps_receivers.measurement', 'SingleEmitterCell', 'measure'),
    ('robot: base.step', 'robot_sim.drive', 'SimulatedBase', 'step'),
    ('evaluation: track scoring', 'beams_system.evaluation', 'TrackEvaluator', 'add_truth'),
    ('evaluation: track scoring', 'beams_system.evaluation', 'TrackEvaluator', 'add_estimate'),
    ('evaluation: track scoring', 'beams_system.evaluation', 'TrackEvaluator', 'summary'),
    ('evaluation: records for the bound', 'beams_system.offline', None,
     'bearing_records_batches'),
    ('evaluation: records for the bound', 'beams_system.offline', None,
     'range_difference_records_batches'),
    ('bound: posterior_bound_figures', 'beams_system.offline', None, 'posterior_bound_figures'),
]
PARENT = {'turret: find_windows': 'turret: step (capture stream)',
          'turret: simulate_counts': 'turret: step (capture stream)',
          'localization: revolution fix': 'localization: bearings (FusionCore)',
          'localization: TDOA fix': 'localization: dpoa (FusionCore)'}


@contextlib.contextmanager
def stage_timers():
    """Wrap every stage in STAGES with a CPU-time accumulator (the machine may be shared: CPU
    time is what the stage costs, wall time also holds the other processes' turns); yields
    {stage: seconds}."""
    import importlib

    acc: dict[str, float] = {}
    calls: dict[str, int] = {}
    undo = []
    for name, mod_name, cls_name, attr in STAGES:
        mod = importlib.import_module(mod_name)
        owner = getattr(mod, cls_name) if cls_name else mod
        fn = getattr(owner, attr)
        acc.setdefault(name, 0.0)
        calls.setdefault(name, 0)

        def wrapped(*a, __fn=fn, __name=name, **k):
            t0 = time.process_time()
            try:
                return __fn(*a, **k)
            finally:
                acc[__name] += time.process_time() - t0
                calls[__name] += 1
        functools.update_wrapper(wrapped, fn)
        setattr(owner, attr, wrapped)
        undo.append((owner, attr, fn))
    acc['__calls__'] = calls
    try:
        yield acc
    finally:
        for owner, attr, fn in reversed(undo):
            setattr(owner, attr, fn)


def breakdown(spec, duration: float) -> dict:
    """{stage: {'s', 'share'}} of one run (seed 0) in CPU seconds, plus the rest of ``simulate``."""
    from beams_system.offline import simulate

    with stage_timers() as acc:
        t0 = time.process_time()
        simulate(spec, duration, 0)
        total = time.process_time() - t0
    calls = acc.pop('__calls__')
    out = {}
    for name, s in acc.items():
        out[name] = {'s': s, 'share': s / total, 'calls': calls[name],
                     'us_per_call': 1e6 * s / calls[name] if calls[name] else None}
    own = total - sum(s for n, s in acc.items() if PARENT.get(n, '') == '')
    out['simulate: own loop and the rest'] = {'s': own, 'share': own / total, 'calls': None,
                                              'us_per_call': None}
    return {'total_s': total, 'stages': out}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--profile', action='store_true')
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--baseline', type=Path, default=None,
                        help='a previous --json output: print the speed-up against it')
    args = parser.parse_args()
    t_import = time.perf_counter()
    from beams_system.offline import simulate
    from beams_system.system_file import load_system
    import_s = time.perf_counter() - t_import

    spec = load_system(REPO / 'config' / 'system_default.yaml')
    walls, cpus, rmse, eff = [], [], [], []
    for seed in range(args.runs):
        t0, c0 = time.perf_counter(), time.process_time()
        r = simulate(spec, args.duration, seed)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        rmse.append(r.fused['position_rmse_m'])
        eff.append(r.fused.get('position_efficiency'))
    med_wall, med_cpu = statistics.median(walls), statistics.median(cpus)
    out = {'duration_s': args.duration, 'runs': args.runs, 'import_s': import_s,
           'wall_s': {'median': med_wall, 'min': min(walls), 'max': max(walls)},
           'cpu_s': {'median': med_cpu, 'min': min(cpus), 'max': max(cpus)},
           'speedup_median': args.duration / med_wall,
           'speedup_cpu_median': args.duration / med_cpu,
           'speedup_best': args.duration / min(walls),
           'position_rmse_m': rmse, 'position_efficiency': eff,
           'breakdown': breakdown(spec, args.duration)}
    if args.baseline is not None:
        base = json.loads(args.baseline.read_text())
        out['vs_baseline'] = {'cpu_ratio': base['cpu_s']['median'] / med_cpu,
                              'wall_ratio': base['wall_s']['median'] / med_wall,
                              'rmse_same': base.get('position_rmse_m') == rmse}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f'{args.runs} runs of {args.duration:g} s: wall median {med_wall:.3f} s '
              f'(min {min(walls):.3f}, max {max(walls):.3f}), CPU median {med_cpu:.3f} s -> '
              f'{out["speedup_median"]:.1f}x real time (CPU: {out["speedup_cpu_median"]:.1f}x, '
              f'best run {out["speedup_best"]:.1f}x); modules imported in {import_s:.2f} s')
        print('position RMSE per run [cm]: ' + ', '.join(f'{100 * x:.4f}' for x in rmse))
        if 'vs_baseline' in out:
            v = out['vs_baseline']
            print(f'against {args.baseline}: {v["cpu_ratio"]:.2f}x less CPU, '
                  f'{v["wall_ratio"]:.2f}x less wall; same RMSE: {v["rmse_same"]}')
        b = out['breakdown']
        print(f'\nwhere the time goes (seed 0, {b["total_s"]:.3f} s of CPU with the timers):')
        for name, v in sorted(b['stages'].items(), key=lambda kv: -kv[1]['s']):
            inner = f'   (inside {PARENT[name].split(" (")[0]})' if PARENT.get(name) else ''
            per = f'{v["us_per_call"]:8.1f} us x {v["calls"]:6d}' if v['calls'] else ' ' * 19
            print(f'  {name:40s} {v["s"]:7.3f} s  {100 * v["share"]:5.1f} %  {per}{inner}')
    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(simulate, spec, args.duration, 0)
        pstats.Stats(prof, stream=sys.stderr).sort_stats('tottime').print_stats(25)
    return 0


if __name__ == '__main__':
    sys.exit(main())
