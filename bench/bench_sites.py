#!/usr/bin/env python3
"""Generated sites through the live graph: the README's "Your own site" table.

Each seed draws a random valid scenario (``beams_system.sites.random_site``), swaps it into the
default system file (``config/system_default.yaml``, nothing else changed) and runs that system's
nodes in this process over real DDS (``beams_system.inprocess``) for ``--duration`` seconds after
the first pose, then scores the fused pose against the ground truth.

    .venv/bin/python bench/bench_sites.py --seeds 0-11 --duration 10 [--json]

Run it with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (the README commands set it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SYSTEM = REPO / 'config' / 'system_default.yaml'
# Fixed simulation seeds: a site's figures do not change from run to run but for DDS timing.
NODE_SEEDS = {'turret_simulator': {'seed': 12}, 'irlps_receivers': {'seed': 13},
              'robot_sim': {'seed': 11}}


def run_site(seed: int, duration_s: float, folder: Path, domain_id: int) -> dict:
    """Generate site ``seed``, run it in the default system, return its figures."""
    from beams_system import inprocess
    from beams_system.sites import analyse_site, random_site, write_site
    from beams_system.system_file import load_system
    from interfaces_py.scenario import load_scenario

    path = write_site(random_site(seed), folder / f'site_{seed}.yaml')
    sc = load_scenario(path)
    analysis = analyse_site(sc)
    spec = load_system(SYSTEM, NODE_SEEDS, path)
    result = inprocess.run(spec, duration_s, domain_id=domain_id)
    summary = result['robots']['/']
    loc = next((v for k, v in result['diagnostics'].items() if k.endswith('localization: pose')),
               (None, '', {}))
    x0, x1, y0, y1 = sc.table
    return {'seed': seed, 'room': f'{x1 - x0:.1f} x {y1 - y0:.1f}', 'beacons': len(sc.beacons),
            'receivers': len(sc.receivers), 'speed_mps': sc.trajectory.speed_mps,
            'turret_offset_m': math.hypot(sc.turret_offset.x, sc.turret_offset.y),
            'odometry_std_per_m': sc.noise['odometry']['linear_std_per_m'],
            'well_posed': analysis.well_posed, 'lacks': analysis.lacks,
            'worst_revolution_std_m': analysis.worst_revolution_std_m,
            'position_rmse_m': summary.get('position_rmse_m'),
            'heading_rmse_rad': summary.get('heading_rmse_rad'),
            'position_max_error_m': summary.get('position_max_error_m'),
            'within_3sigma_fraction': summary.get('within_3sigma_fraction'),
            'poses_scored': summary.get('poses_scored'),
            'max_pose_gap_s': summary.get('max_pose_gap_s'),
            'localization_level': loc[0], 'localization_message': loc[1],
            'inconsistencies': loc[2].get('inconsistencies', '')}


def main() -> int:
    from beams_system.sites import seed_list

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seeds', default='0-11', help='e.g. 0-11 or 3,7,20')
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = int(os.environ.get('ROS_DOMAIN_ID') or random.SystemRandom().randint(1, 232))
    folder = Path(tempfile.mkdtemp(prefix='beams-sites-'))
    rows = []
    for seed in seed_list(args.seeds):
        r = run_site(seed, args.duration, folder, domain)
        rows.append(r)
        if not args.json:
            def cm(v):
                return f'{100 * v:.2f}' if v is not None else '-'
            print(f'| {seed} | {r["room"]} | {r["beacons"]} | {r["receivers"]} | '
                  f'{r["speed_mps"]:.2f} | {100 * r["turret_offset_m"]:.1f} | '
                  f'{100 * r["odometry_std_per_m"]:.1f} | '
                  f'{"yes" if r["well_posed"] else "no: " + r["lacks"]} | '
                  f'{cm(r["position_rmse_m"])} | '
                  f'{math.degrees(r["heading_rmse_rad"] or math.nan):.2f} | '
                  f'{100 * (r["within_3sigma_fraction"] or 0):.0f} % | '
                  f'{r["inconsistencies"] or "-"} |', flush=True)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
