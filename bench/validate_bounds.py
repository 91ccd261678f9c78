#!/usr/bin/env python3
"""The bounds against simulation: static points of generated layouts, and planned vs baseline.

1. ``--seeds``: for each generated layout (``beams_system.sites.random_site``) the robot stands
   at the table's centre (its start heading) and, when the layout allows it, at a quarter point;
   every revolution + nearest DPOA batch is solved alone (``beams_system.validation``) and the
   RMS error of the beams / irlps / fused fixes is compared with ``beams-plan``'s prediction
   there (the issue: fused within 20 %).
2. ``--rooms``: ``beams-plan optimize`` on each room, then the default system on the planned and
   on the baseline scenario (same robot and path) for ``--run-s`` seconds: the fused RMSE of both
   (the issue: the planned layout's beats the baseline's), the run's posterior bound, and the
   same bound from the models alone (``validation.predicted_run_bound``).

    .venv/bin/python bench/validate_bounds.py --seeds 0-11 --static-s 8 \\
        --rooms 5x4 6x3 3x2 --run-s 30 [--backend live] [--json]

The simulator is a backend (``validation.Backend``): ``live`` runs the default system file's nodes
in this process over real DDS. ``beams-sim`` (the offline pipeline, not there yet) will be a
second backend with the same ``record`` and ``score(scenario_path, seconds)``; nothing else
changes.
Run it with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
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


def backend(name: str, domain_id: int):
    from beams_system.validation import LiveGraph

    if name == 'live':
        return LiveGraph(SYSTEM, domain_id)
    raise SystemExit(f'backend {name!r}: only "live" exists until beams-sim lands (implement '
                     f'beams_system.validation.Backend.record with it)')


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
    parser.add_argument('--backend', default='live')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from beams_system.planner import PlanConfig, Room, plan_layout
    from beams_system.sites import random_site
    from beams_system.validation import predicted_run_bound, run_static
    from interfaces_py.scenario import load_scenario

    domain = int(os.environ.get('ROS_DOMAIN_ID') or random.SystemRandom().randint(1, 232))
    sim = backend(args.backend, domain)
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
        print('\n| room | predicted fused mean (mm) planned / baseline | simulated RMSE (cm) '
              'planned / baseline | posterior CRLB of the run (cm) planned / baseline | same, '
              'from the models alone | heading RMSE (deg) planned / baseline | position '
              'efficiency planned / baseline |')
        print('|---|---|---|---|---|---|---|')
    for text in args.rooms or []:
        w, h = (float(v) for v in text.split('x'))
        plan = plan_layout(Room(w, h), PlanConfig(), folder / f'plan_{text}')
        runs = {kind: sim.score(plan.files[f'scenario_{kind}'], args.run_s)
                for kind in ('planned', 'baseline')}
        model = {kind: predicted_run_bound(load_scenario(plan.files[f'scenario_{kind}']),
                                           args.run_s) for kind in ('planned', 'baseline')}
        doc = plan.to_json()
        plans.append({'room': text, 'plan': doc, 'runs': runs, 'model_bound': model})
        if not args.json:
            p, b = runs['planned'], runs['baseline']
            print(f'| {text} | {1e3 * doc["predicted_position_std_m"]["mean"]:.2f} / '
                  f'{1e3 * doc["baseline"]["predicted_position_std_m"]["mean"]:.2f} | '
                  f'{100 * p["position_rmse_m"]:.3f} / {100 * b["position_rmse_m"]:.3f} | '
                  f'{100 * p["position_crlb_rmse_m"]:.3f} / '
                  f'{100 * b["position_crlb_rmse_m"]:.3f} | '
                  f'{100 * model["planned"]["position_crlb_rmse_m"]:.3f} / '
                  f'{100 * model["baseline"]["position_crlb_rmse_m"]:.3f} | '
                  f'{math.degrees(p["heading_rmse_rad"]):.3f} / '
                  f'{math.degrees(b["heading_rmse_rad"]):.3f} | '
                  f'{pct(p.get("position_efficiency"))} / {pct(b.get("position_efficiency"))} |',
                  flush=True)
    if args.json:
        print(json.dumps({'static': rows, 'plans': plans}, indent=2, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
