#!/usr/bin/env python3
"""Scaling: CPU and latency of the live graph against the number of robots and of beacons.

A script that prints figures, not a test. For each (robots, beacons) pair it writes a scenario
and a system file — R robots, each looping in its own cell of a table sized to hold them, all
sharing B BeAMS beacons on the table's border and one time-slotted IR-LPS cell (50 ms slots, so
each robot gets 1 / (R x 50 ms) DPOA batches per second) — runs ``bench/bench_load.py`` on it
(the orchestrator, one process per node: B beacons + 1 receivers node + R x (robot_sim, turret
sensor, localization)) and prints one table row: CPU of all node processes, of one localization
(the mean over robots), of the orchestrator with its monitor, and the bearings -> pose latency
(median and p95 over every robot's samples, from the DDS publish times).

Beacons: the BeAMS code family gives at most 9 codes at the 500 µs burst limit (T_b <= 29.4 µs,
docs/beams.md), so a robot cannot tell more than 9 beacons apart: the beacon axis is 4, 6 and 8.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_scaling.py \\
        [--robots 1 2 4 8] [--beacons 4 8] [--duration 20] [--warmup 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
BEACON_HEIGHT_M = 0.35


def _cells(n_robots: int) -> tuple[int, int]:
    """Columns x rows of robot cells (1.5 m x 1 m each) for ``n_robots``."""
    cols = math.ceil(math.sqrt(n_robots * 1.5))
    return cols, math.ceil(n_robots / cols)


def scenario(n_robots: int, n_beacons: int) -> dict:
    """R robots in cells of 1.5 m x 1 m, B beacons evenly around the table's border."""
    cols, rows = _cells(n_robots)
    w, h = 1.5 * cols, 1.0 * rows
    perimeter = 2 * (w + h)
    beacons = []
    for k in range(n_beacons):      # evenly along the border, 6 cm outside the table
        s = (k + 0.5) * perimeter / n_beacons
        if s < w:
            x, y = s, -0.062
        elif s < w + h:
            x, y = w + 0.062, s - w
        elif s < 2 * w + h:
            x, y = w - (s - w - h), h + 0.062
        else:
            x, y = -0.062, h - (s - 2 * w - h)
        beacons.append({'id': k + 1, 'x': round(x, 3), 'y': round(y, 3)})
    robots = {}
    for r in range(n_robots):
        cx, cy = 1.5 * (r % cols), 1.0 * (r // cols)
        loop = [[cx + 0.3, cy + 0.25], [cx + 1.2, cy + 0.25], [cx + 1.2, cy + 0.75],
                [cx + 0.3, cy + 0.75]]
        robots[f'/robot{r + 1}'] = {'initial_pose': {'x': loop[0][0], 'y': loop[0][1],
                                                     'yaw': 0.0},
                                    'trajectory': {'speed_mps': 0.4, 'waypoints': loop}}
    return {
        'name': f'scaling_{n_robots}r_{n_beacons}b',
        'table': {'x_min': 0.0, 'x_max': w, 'y_min': 0.0, 'y_max': h},
        'beams': {'n_codes': n_beacons, 'bit_period_s': 29.4e-6 if n_beacons > 8 else 30.8e-6,
                  'beacon_height_m': BEACON_HEIGHT_M, 'power_w_sr': 0.08},
        'beacons': beacons,
        'receivers': [{'id': 1, 'x': 0.0, 'y': -0.5, 'z': 3.0},
                      {'id': 2, 'x': w, 'y': -0.5, 'z': 3.0},
                      {'id': 3, 'x': w, 'y': h + 0.5, 'z': 3.0},
                      {'id': 4, 'x': 0.0, 'y': h + 0.5, 'z': 3.0},
                      {'id': 5, 'x': w / 2, 'y': h / 2, 'z': 3.0}],
        'robot': {'turret_offset': {'x': 0.0, 'y': 0.0, 'z': 0.35},
                  'emitter_offset': {'x': 0.0, 'y': 0.0, 'z': 0.5}},
        'trajectory': robots['/robot1']['trajectory'],
        'robots': robots,
        'irlps_slots': {'slot_s': 0.05, 'order': list(robots)},
        'noise': {'odometry': {'linear_std_per_m': 0.01, 'angular_std_per_rad': 0.02,
                               'angular_std_per_m': 0.005, 'wheel_radius_error': 0.0,
                               'slip_probability': 0.0}},
        'sensors': {'beams': True, 'irlps': True},
    }


def system(scenario_path: Path, robots: list[str]) -> dict:
    """The four-robot system file's nodes for ``robots`` (params files from config/)."""
    doc = yaml.safe_load((CONFIG / 'four_robots.yaml').read_text())['system']
    doc['name'] = scenario_path.stem
    doc['scenario'] = str(scenario_path)
    doc['robots'] = robots
    doc['startup_timeout_s'] = 60 + 10 * len(robots)
    doc['expect_topics'] = ['/beams/beacons'] + [f'{r}/{t}' for r in robots for t in (
        'beams/bearings', 'irlps/dpoa', 'localization/pose')]
    for nd in doc['nodes']:
        nd['params_files'] = [str(CONFIG / f) for f in nd.get('params_files', [])]
        if nd['name'] == 'irlps_receivers':
            nd.setdefault('parameters', {})['robot_namespaces'] = robots
    return {'system': doc}


def measure(n_robots: int, n_beacons: int, args, tmp: Path) -> dict:
    sc = scenario(n_robots, n_beacons)
    sc_path = tmp / f'{sc["name"]}.yaml'
    sc_path.write_text(yaml.safe_dump(sc, sort_keys=False))
    sys_path = tmp / f'{sc["name"]}_system.yaml'
    sys_path.write_text(yaml.safe_dump(system(sc_path, list(sc['robots'])), sort_keys=False))
    out = subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_load.py'), '--system',
                          str(sys_path), '--duration', str(args.duration), '--warmup',
                          str(args.warmup), '--json'], capture_output=True, text=True,
                         env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    text = out.stdout
    start = text.rfind('\n{')
    if start < 0:
        return {'robots': n_robots, 'beacons': n_beacons, 'error': text[-2000:] + out.stderr[-2000:]}
    fig = json.loads(text[start:])
    cpu = fig['cpu_percent_of_one_core']
    nodes = {k: v for k, v in cpu.items() if k.startswith('/')}
    loc = [v for k, v in nodes.items() if k.endswith('/localization')]
    lat = [r['latency_publish_ms'] for r in fig['robots'].values() if r['latency_publish_ms']['n']]
    return {'robots': n_robots, 'beacons': n_beacons, 'processes': len(nodes),
            'cpu_nodes_percent': sum(nodes.values()),
            'cpu_localization_percent': float(np.mean(loc)) if loc else None,
            'cpu_orchestrator_percent': next((v for k, v in cpu.items()
                                              if k.startswith('beams-system')), None),
            'latency_median_ms': float(np.median([x['median'] for x in lat])) if lat else None,
            'latency_p95_ms': float(max(x['p95'] for x in lat)) if lat else None,
            'pose_rate_hz': float(np.mean([r['pose_rate_hz'] for r in fig['robots'].values()])),
            'position_rmse_m': [r['position_rmse_m'] for r in fig['robots'].values()],
            'orchestrator_exit_code': fig['orchestrator_exit_code']}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--robots', type=int, nargs='+', default=[1, 2, 4, 8])
    ap.add_argument('--beacons', type=int, nargs='+', default=[4, 8])
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--warmup', type=float, default=5.0)
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench-scaling-'))
    rows = []
    print('| robots | beacons | node processes | CPU of the nodes (% of one core) | one '
          'localization | orchestrator + monitor | latency median / p95 (ms) | pose rate (Hz) |')
    print('|---|---|---|---|---|---|---|---|')
    for n_b in args.beacons:
        for n_r in args.robots:
            r = measure(n_r, n_b, args, tmp)
            rows.append(r)
            if 'error' in r:
                print(f'| {n_r} | {n_b} | failed: see JSON | | | | | |')
                continue

            def f(v, fmt='{:.1f}'):
                return 'n/a' if v is None else fmt.format(v)
            print(f'| {n_r} | {n_b} | {r["processes"]} | {f(r["cpu_nodes_percent"])} | '
                  f'{f(r["cpu_localization_percent"])} | {f(r["cpu_orchestrator_percent"])} | '
                  f'{f(r["latency_median_ms"], "{:.2f}")} / {f(r["latency_p95_ms"], "{:.2f}")} | '
                  f'{f(r["pose_rate_hz"])} |', flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
