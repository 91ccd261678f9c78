"""The fast path is evidence about the real one: the live graph's position RMSE on the default
scenario falls inside the spread of 30 offline runs of the same length (their 95 % prediction
interval for one run: mean ± t·s·√(1 + 1/n)), and the offline mean is as good as the live run
within that spread. Print the figures with -s."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import t as student

from beams_system import inprocess
from beams_system.sim_cli import run_jobs
from beams_system.system_file import load_system

pytestmark = pytest.mark.integration

SYSTEM = Path(__file__).resolve().parents[2] / 'config' / 'system_default.yaml'
LIVE_S = 8.0
N_OFFLINE = 30


def _lost_real_time(result: dict) -> dict:
    """What a live run lost by not keeping real time (a starved process): turret revolutions
    skipped, captures simulated on an extrapolated pose (the ground truth came late), measurements
    too old to fuse."""
    lost = {}
    for name, (_, _, values) in result['diagnostics'].items():
        for key in ('revolutions_skipped', 'chunks_extrapolated',
                    'revolutions.dropped.ground_truth_stale',
                    'bearings.dropped.too_old', 'dpoa.dropped.too_old'):
            if float(values.get(key, 0) or 0) > 0:
                lost[f'{name}: {key}'] = values[key]
    return lost


def test_live_rmse_falls_inside_the_offline_spread():
    spec = load_system(SYSTEM)
    # The comparison holds for a live run that kept real time; one that did not (the machine
    # starved it: revolutions skipped, bearings too old) is reported and run once more.
    for attempt in range(2):
        live = inprocess.run(spec, LIVE_S, domain_id=int(os.environ['ROS_DOMAIN_ID']))
        lost = _lost_real_time(live)
        if not lost:
            break
        print(f'\nlive run {attempt + 1} did not keep real time: {lost}')
    assert not lost, f'the live graph did not keep real time twice: {lost}'
    live_rmse = live['robots']['/']['position_rmse_m']
    duration = LIVE_S + (live['first_pose_s'] or 0.0)     # the live run scores from its start
    # The offline runs are independent and CPU-bound (~0.4 s each): spread over the machine's
    # cores (the same runs as inline, tests/unit/test_offline.py checks it), after the live run
    # so that they never compete with its real time.
    workers = min(2, len(os.sched_getaffinity(0)))
    offline = np.array([r['fused']['position_rmse_m'] for r in run_jobs(
        [(str(SYSTEM), None, duration, seed) for seed in range(N_OFFLINE)], workers=workers)])
    m, s = float(offline.mean()), float(offline.std(ddof=1))
    half = float(student.ppf(0.975, N_OFFLINE - 1)) * s * math.sqrt(1 + 1 / N_OFFLINE)
    print(f'\nlive RMSE {100 * live_rmse:.3f} cm; offline {N_OFFLINE} runs of {duration:.1f} s: '
          f'mean {100 * m:.3f} cm, sd {100 * s:.3f} cm, 95 % prediction interval '
          f'[{100 * (m - half):.3f}, {100 * (m + half):.3f}] cm')
    assert m - half <= live_rmse <= m + half
