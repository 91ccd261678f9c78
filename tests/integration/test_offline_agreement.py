"""The fast path is evidence about the real one: the live graph's position RMSE on the default
scenario falls inside the spread of 30 offline runs of the same length (their 95 % prediction
interval for one run: mean ± t·s·√(1 + 1/n)), and the offline mean is as good as the live run
within that spread. Print the figures with -s."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import psutil
import pytest
from scipy.stats import t as student

from beams_system import inprocess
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


class OfflineRuns:
    """The N_OFFLINE offline runs (``beams-sim``, seeds 0..N-1, on the machine's cores) of the
    live run's length, started as soon as that length is known (the live run's first pose): at
    idle CPU priority (SCHED_IDLE) while the live graph runs, so that they only take the CPU time
    it leaves unused and never any of its real time; at normal priority once it is over."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.duration: float | None = None

    def start(self, first_pose_s: float) -> None:
        self.stop()
        self.duration = LIVE_S + first_pose_s          # the live run scores from its start
        idle = ['chrt', '--idle', '0'] if shutil.which('chrt') else ['nice', '-n', '19']
        workers = min(2, len(os.sched_getaffinity(0)))
        self.proc = subprocess.Popen(
            idle + [str(Path(sys.executable).parent / 'beams-sim'), '--system', str(SYSTEM),
                    '--duration', repr(self.duration), '--runs', str(N_OFFLINE), '--seed', '0',
                    '--workers', str(workers), '--json'],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def results(self) -> np.ndarray:
        """Each run's fused position RMSE, once they are all done (at normal priority now)."""
        for p in [psutil.Process(self.proc.pid)] + psutil.Process(self.proc.pid).children(
                recursive=True):
            for t in p.threads():
                try:
                    os.sched_setscheduler(t.id, os.SCHED_OTHER, os.sched_param(0))
                    os.setpriority(os.PRIO_PROCESS, t.id, 0)
                except (ProcessLookupError, PermissionError):
                    pass
        out, err = self.proc.communicate(timeout=300)
        assert self.proc.returncode == 0, err[-3000:]
        report = json.loads(out)
        assert report['runs'] == N_OFFLINE and report['duration_s'] == self.duration
        return np.array(report['position_rmse_m']['per_run'], dtype=float)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def _live_against_offline(spec) -> dict:
    """One live run of the default system and the N_OFFLINE offline runs of its length: the
    live RMSE, the offline mean and sd, and the 95 % prediction interval for one run
    (mean ± t·s·√(1 + 1/n))."""
    offline_runs = OfflineRuns()
    try:
        # The comparison holds for a live run that kept real time; one that did not (the
        # machine starved it: revolutions skipped, bearings too old) is reported and run once
        # more (and its offline runs are started again for the new run's length).
        for attempt in range(2):
            live = inprocess.run(spec, LIVE_S, domain_id=int(os.environ['ROS_DOMAIN_ID']),
                                 on_first_pose=offline_runs.start)
            lost = _lost_real_time(live)
            if not lost:
                break
            print(f'\nlive run {attempt + 1} did not keep real time: {lost}')
        assert not lost, f'the live graph did not keep real time twice: {lost}'
        live_rmse = live['robots']['/']['position_rmse_m']
        duration = LIVE_S + (live['first_pose_s'] or 0.0)     # the live run scores from its start
        assert offline_runs.duration == duration
        # (the same runs inline, on a pool and on dask: tests/unit/test_offline.py)
        offline = offline_runs.results()
    finally:
        offline_runs.stop()
    m, s = float(offline.mean()), float(offline.std(ddof=1))
    half = float(student.ppf(0.975, N_OFFLINE - 1)) * s * math.sqrt(1 + 1 / N_OFFLINE)
    figures = {'live': live_rmse, 'mean': m, 'sd': s, 'low': m - half, 'high': m + half,
               'duration': duration}
    print(f'\nlive RMSE {100 * live_rmse:.3f} cm; offline {N_OFFLINE} runs of {duration:.1f} s: '
          f'mean {100 * m:.3f} cm, sd {100 * s:.3f} cm, 95 % prediction interval '
          f'[{100 * (m - half):.3f}, {100 * (m + half):.3f}] cm')
    return figures


def _inside(f: dict) -> bool:
    return f['low'] <= f['live'] <= f['high']


def test_live_rmse_falls_inside_the_offline_spread():
    """A live run inside the offline 95 % prediction interval passes. One outside it is
    confirmed by a second, independent live run (new noise, new offline runs) before the test
    fails: a single 95 % interval is missed by 1 correct run in 20 by construction, which would
    fail CI at random; the two-stage test misses a correct live path 1 time in ~400, and a live
    path that is really off (its RMSE outside the offline spread) still fails both."""
    spec = load_system(SYSTEM)
    first = _live_against_offline(spec)
    if _inside(first):
        return
    print('\nthe live run fell outside the offline interval: confirming with a second live run')
    second = _live_against_offline(spec)
    assert _inside(second), (
        f'two live runs outside the offline 95 % prediction interval: {first}, {second}')
