#!/usr/bin/env python3
"""The bounds against simulation: static points of generated layouts, and planned vs baseline.

1. ``--seeds``: for each generated layout (``beams_system.sites.random_site``) the robot stands
   at the table's centre (its start heading) and, when the layout allows it, at a quarter point;
   every revolution + nearest DPOA batch is solved alone (``beams_system.validation``) and the
   RMS error of the beams / irlps / fused fixes is compared with ``beams-plan``'s prediction
   there (the issue: fused within 20 %).
2. ``--rooms``: ``beams-plan optimize`` on each room (``--objective``, default the planner's),
   then the default system on the planned and on the baseline scenario (same robot and path) for
   ``--run-s`` seconds: the fused RMSE of both (the issue: the planned layout's beats the
   baseline's), the run's posterior bound, the same bound from the models alone
   (``validation.predicted_run_bound``) and the planner's steady-state running bound over the
   usable area.

    .venv/bin/python bench/validate_bounds.py --seeds 0-11 --static-s 8 \\
        --rooms 5x4 6x3 3x2 --run-s 30 [--backend live] [--json]
    .venv/bin/python bench/validate_bounds.py --seeds "" --rooms 3x2 5x4 8x3 --run-s 60 \\
        --backend offline --runs 8

The simulator is a backend (``validation.Backend``): ``live`` runs the default system file's nodes
in this process over real DDS (one run; run it with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST);
``offline`` is ``beams-sim``'s pipeline (``validation.Offline``, one worker), ``--runs`` seeds
per layout (seeds 0..N-1, the same for both layouts: paired), reported as the mean and its
95 % Student t interval, and the per-seed difference planned − baseline with its interval. The
offline pipeline does not return its measurements: static points need ``live``.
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


def backend(name: str, domain_id: int, runs: int = 1):
    from beams_system.validation import LiveGraph, Offline

    if name == 'live':
        return LiveGraph(SYSTEM, domain_id)
    if name == 'offline':
        return Offline(SYSTEM, range(runs))
    raise SystemExit(f'backend {name!r}: "live" or "offline"')


def static_points(doc: dict) -> list[tuple[float, float]]:
    """The table's centre and a quarter point, where the layout determines a revolution."""
    from beams_system.validation import predicted_at
    from interfaces_py.scenario import load_scenario
    from beams_system.sites import write_site

    t = doc['table']
    cx, cy = (t['x_min'] + t['x_max']) / 2, (t['y_min'] + t['y_max']) / 2
    qx, qy = t['x_min'] + 0.3 * (t['x_max'] - t['x_min']), t['y_min'] + 0.3 * (t['y_max']
                                                                                - t['y_min'])
    with tempfile.TemporaryDirectory() as d:
        sc = load_scenario(write_site(doc, Path(d) / 's.yaml'))
        yaw = doc['robot']['initial_pose']['yaw']
        return [p for p in ((cx, cy), (qx, qy))
                if math.isfinite(predicted_at(sc, (p[0], p[1], yaw))['fused'])]


def main() -> int:
    from beams_system.sites import seed_list

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seeds', default='0-11')
    parser.add_argument('--static-s', type=float, default=8.0)
    parser.add_argument('--rooms', nargs='*', default=['5x4', '6x3', '3x2'])
    parser.add_argument('--run-s', type=float, default=30.0)
    parser.add_argument('--backend', default='live', choices=('live', 'offline'))
    parser.add_argument('--runs', type=int, default=1, help='offline: seeds per layout')
    parser.add_argument('--objective', default=None, help='beams-plan optimize --objective '
                        '(default: the planner\'s)')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from beams_system.planner import PlanConfig, Room, plan_layout
    from beams_system.sites import random_site
    from beams_system.validation import (Offline, paired_comparison, predicted_run_bound,
                                         run_static)
    from interfaces_py.scenario import load_scenario

    domain = int(os.environ.get('ROS_DOMAIN_ID') or random.SystemRandom().randint(1, 232))
    if args.backend == 'offline' and args.seeds:
        raise SystemExit('static points need --backend live (pass --seeds "" with offline)')
    sim = backend(args.backend, domain, args.runs)
    folder = Path(tempfile.mkdtemp(prefix='beams-validate-'))
    rows = []

    def pct(v):
        return f'{v:.2f}' if v is not None else '-'
    if args.seeds and not args.json:
        print('| seed | point (m) | beacons seen | CI | predicted beams / irlps / fused (mm) '
              '| simulated (mm) | ratio beams / irlps / fused | fixes | complete revolutions |')
        print('|---|---|---|---|---|---|---|---|---|')
    for seed in seed_list(args.seeds) if args.seeds else []:
        doc = random_site(seed)
        for p in static_points(doc):
            c, _ = run_static(sim, doc, p, doc['robot']['initial_pose']['yaw'], args.static_s,
                              folder)
            row = {'seed': seed, 'point': p, 'predicted': c.predicted, 'simulated': c.simulated,
                   'ratio': c.ratio}
            rows.append(row)
            if not args.json:
                pr, s, r = c.predicted, c.simulated, c.ratio

                def mm(v):
                    return f'{1e3 * v:.2f}' if v is not None and math.isfinite(v) else '-'
                print(f'| {seed} | ({p[0]:.2f}, {p[1]:.2f}) | {pr["beacons_seen"]} | '
                      f'{pr["coverage_index"]} | {mm(pr["beams"])} / {mm(pr["irlps"])} / '
                      f'{mm(pr["fused"])} | {mm(s["beams"])} / {mm(s["irlps"])} / '
                      f'{mm(s["fused"])} | {pct(r["beams"])} / {pct(r["irlps"])} / '
                      f'{pct(r["fused"])} | {s["beams_n"]} / {s["irlps_n"]} / {s["fused_n"]} | '
                      f'{100 * s["complete_revolutions"]:.0f} % |', flush=True)
    plans = []
    if args.rooms and not args.json:
        print('\n| room | objective | predicted fused mean (mm) planned / baseline | steady-state '
              'running bound (mm) planned / baseline | run bound from the models (mm) | '
              'simulated RMSE (mm, mean ± 95 % CI) planned / baseline | planned − baseline (mm) '
              '| seeds planned better | posterior CRLB of the runs (mm) | position efficiency |')
        print('|---|---|---|---|---|---|---|---|---|---|')
    for text in args.rooms or []:
        w, h = (float(v) for v in text.split('x'))
        config = PlanConfig() if args.objective is None else PlanConfig(objective=args.objective)
        plan = plan_layout(Room(w, h), config, folder / f'plan_{text}')
        if isinstance(sim, Offline):
            runs = {kind: sim.score_runs(plan.files[f'scenario_{kind}'], args.run_s)
                    for kind in ('planned', 'baseline')}
        else:
            runs = {kind: [sim.score(plan.files[f'scenario_{kind}'], args.run_s)]
                    for kind in ('planned', 'baseline')}
        model = {kind: predicted_run_bound(load_scenario(plan.files[f'scenario_{kind}']),
                                           args.run_s) for kind in ('planned', 'baseline')}
        doc = plan.to_json()
        stat = {key: paired_comparison([r[key] for r in runs['planned']],
                                       [r[key] for r in runs['baseline']])
                for key in ('position_rmse_m', 'position_crlb_rmse_m', 'position_efficiency',
                            'heading_rmse_rad')}
        plans.append({'room': text, 'plan': doc, 'runs': runs, 'model_bound': model,
                      'statistics': stat})
        if not args.json:
            def mm_ci(iv):
                m, (lo, hi) = iv['mean'], iv['ci95']
                half = (hi - m) if hi is not None and math.isfinite(hi) else None
                return f'{1e3 * m:.3f}' + (f' ± {1e3 * half:.3f}' if half is not None else '')
            st = stat['position_rmse_m']
            b = stat['position_crlb_rmse_m']
            e = stat['position_efficiency']
            print(f'| {text} | {doc["objective"]} | '
                  f'{1e3 * doc["predicted_position_std_m"]["mean"]:.2f} / '
                  f'{1e3 * doc["baseline"]["predicted_position_std_m"]["mean"]:.2f} | '
                  f'{1e3 * doc["predicted_running_std_m"]["mean"]:.3f} / '
                  f'{1e3 * doc["baseline"]["predicted_running_std_m"]["mean"]:.3f} | '
                  f'{1e3 * model["planned"]["position_crlb_rmse_m"]:.3f} / '
                  f'{1e3 * model["baseline"]["position_crlb_rmse_m"]:.3f} | '
                  f'{mm_ci(st["a"])} / {mm_ci(st["b"])} | {mm_ci(st["difference"])} | '
                  f'{round(st["a_better_share"] * len(runs["planned"]))} / '
                  f'{len(runs["planned"])} | {1e3 * b["a"]["mean"]:.3f} / '
                  f'{1e3 * b["b"]["mean"]:.3f} | {e["a"]["mean"]:.2f} / {e["b"]["mean"]:.2f} |',
                  flush=True)
    if args.json:
        print(json.dumps({'static': rows, 'plans': plans}, indent=2, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
