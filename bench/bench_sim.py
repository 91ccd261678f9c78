#!/usr/bin/env python3
"""Speed of the offline pipeline (beams-sim) on one core: simulated seconds per wall second.

    .venv/bin/python bench/bench_sim.py [--duration 60] [--runs 3] [--profile] [--json]

Each run is ``beams_system.offline.simulate`` of the default system and scenario (different
seeds); ``--profile`` prints where the time goes (cProfile, top functions by own time).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=60.0)
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--profile', action='store_true')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    from beams_system.offline import simulate
    from beams_system.system_file import load_system

    spec = load_system(REPO / 'config' / 'system_default.yaml')
    walls, rmse = [], []
    for seed in range(args.runs):
        t0 = time.perf_counter()
        r = simulate(spec, args.duration, seed)
        walls.append(time.perf_counter() - t0)
        rmse.append(r.fused['position_rmse_m'])
    out = {'duration_s': args.duration, 'runs': args.runs,
           'wall_s': {'median': statistics.median(walls), 'min': min(walls), 'max': max(walls)},
           'speedup_median': args.duration / statistics.median(walls),
           'position_rmse_m_median': statistics.median(rmse)}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f'{args.runs} runs of {args.duration:g} s: wall median {out["wall_s"]["median"]:.2f} s '
              f'(min {out["wall_s"]["min"]:.2f}, max {out["wall_s"]["max"]:.2f}) -> '
              f'{out["speedup_median"]:.1f}x real time; RMSE median '
              f'{100 * out["position_rmse_m_median"]:.3f} cm')
    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(simulate, spec, min(args.duration, 20.0), 0)
        pstats.Stats(prof, stream=sys.stderr).sort_stats('tottime').print_stats(15)
    return 0


if __name__ == '__main__':
    sys.exit(main())
