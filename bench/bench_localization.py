#!/usr/bin/env python3
"""Benchmark of the pure localization algorithms (a script, not a test).

Measures: ToTal per call (scalar) and in batch (rows/s, shared and per-row beacons), against a
plain C implementation of the same algorithm (bench/total_ref.c, compiled with gcc -O2 into a
temporary directory at every run, called through ctypes on the same rows; skipped with a message
when gcc is missing), bearing LS per revolution, TDOA Gauss–Newton per batch, the EKF cost per
predict / bearing update / DPOA batch update, and FusionCore per revolution / DPOA batch /
odometry message. The bearing→pose latency on the running ROS graph is measured by the node-level
benchmark, not here.
Run: .venv/bin/python bench/bench_localization.py [--json]   (takes ~15 s; --json also prints
the figures as one JSON object at the end)
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from localization import bearing_ls, tdoa
from localization.ekf import PoseEKF, range_difference_model
from localization.fusion import FusionConfig, FusionCore
from interfaces_py.planar import compose
from localization.motion import OdometryNoise
from localization.triangulation import total, total_batch, total_with_reliability

TABLE_BEACONS = np.array([[-0.05, -0.05], [-0.05, 2.05], [3.05, 1.0], [1.5, 2.05]])
RECEIVERS = np.array([[1.5, 1.0, 2.5], [0.0, 0.0, 2.5], [3.0, 0.0, 2.5], [3.0, 2.0, 2.5],
                      [0.0, 2.0, 2.5]])


def best_of(fn, repeat: int = 5) -> float:
    """Best wall time [s] of fn() over repeat runs (least disturbed by the other workers)."""
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def cpu_name() -> str:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown CPU'


C_SOURCE = Path(__file__).with_name('total_ref.c')


class CTotal:
    """bench/total_ref.c built with gcc -O2 in a temporary directory, called through ctypes."""

    def __init__(self, workdir: str) -> None:
        so = os.path.join(workdir, 'total_ref.so')
        subprocess.run(['gcc', '-O2', '-shared', '-fPIC', '-o', so, str(C_SOURCE), '-lm'],
                       check=True, capture_output=True, text=True)
        self.lib = ctypes.CDLL(so)
        vp = ctypes.c_void_p
        self.lib.total_batch_c.argtypes = [vp, ctypes.c_int, vp, ctypes.c_long, ctypes.c_double,
                                           vp, vp, vp, vp, vp]
        self.lib.total_batch_c.restype = None

    def batch(self, beacons: np.ndarray, angles: np.ndarray):
        """(x, y, theta, inv_d, valid) for C-contiguous float64 beacons (3, 2) or (N, 3, 2) and
        angles (N, 3), outputs allocated here as numpy's total_batch allocates its own."""
        n = angles.shape[0]
        out = np.empty((4, n))
        valid = np.empty(n, dtype=np.uint8)
        self.lib.total_batch_c(beacons.ctypes.data, int(beacons.ndim == 2), angles.ctypes.data,
                               n, 1e12, out[0].ctypes.data, out[1].ctypes.data,
                               out[2].ctypes.data, out[3].ctypes.data, valid.ctypes.data)
        return out[0], out[1], out[2], out[3], valid.astype(bool)


def gcc_version() -> str:
    try:
        return subprocess.run(['gcc', '-dumpfullversion'], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'


def bearings_from(poses, beacons):
    return (np.arctan2(beacons[None, :, 1] - poses[:, None, 1],
                       beacons[None, :, 0] - poses[:, None, 0]) - poses[:, 2:3])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--json', action='store_true', help='also print the figures as JSON')
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix='bench_total_') as tmp:
        figures = run(tmp)
    if args.json:
        print(json.dumps(figures, indent=2))


def run(tmp: str) -> dict:
    rng = np.random.default_rng(0)
    fig: dict = {'machine': {'cpu': cpu_name(), 'logical_cpus': os.cpu_count(),
                             'python': platform.python_version(), 'numpy': np.__version__}}
    print(f'machine: {cpu_name()}, {os.cpu_count()} logical CPUs, Python '
          f'{platform.python_version()}, numpy {np.__version__}')
    b3 = TABLE_BEACONS[:3]

    # ---- ToTal scalar
    n = 20000
    poses = np.column_stack([rng.uniform(0.2, 2.8, n), rng.uniform(0.2, 1.8, n),
                             rng.uniform(-math.pi, math.pi, n)])
    ang = bearings_from(poses, b3)
    rows = [a for a in ang]

    def scalar():
        for a in rows:
            total_with_reliability(b3, a)
    dt = best_of(scalar, 3)
    print(f'ToTal scalar (total_with_reliability): {dt / n * 1e6:.2f} µs per call')
    fig['total_scalar_us'] = dt / n * 1e6
    dt = best_of(lambda: [total(b3, a) for a in rows], 3)
    print(f'ToTal scalar (total):                  {dt / n * 1e6:.2f} µs per call')

    # ---- ToTal batch
    nb = 1_000_000
    poses = np.column_stack([rng.uniform(0.2, 2.8, nb), rng.uniform(0.2, 1.8, nb),
                             rng.uniform(-math.pi, math.pi, nb)])
    ang = bearings_from(poses, b3)
    ang = np.ascontiguousarray(ang)
    per_row = np.ascontiguousarray(np.broadcast_to(b3, (nb, 3, 2)))
    b3c = np.ascontiguousarray(b3)
    ctot = None
    if shutil.which('gcc') is None:
        print('gcc not found: the comparison with the C implementation is skipped')
    else:
        try:
            ctot = CTotal(tmp)
        except (OSError, subprocess.CalledProcessError) as exc:
            print(f'bench/total_ref.c did not build ({exc}): C comparison skipped')
    # numpy and C alternate within one loop, so that both see the same machine load
    t_np = {'shared': math.inf, 'per_row': math.inf}
    t_c = dict(t_np)
    for _ in range(5):
        for key, bb in (('shared', b3c), ('per_row', per_row)):
            t0 = time.perf_counter()
            res = total_batch(bb, ang)
            t_np[key] = min(t_np[key], time.perf_counter() - t0)
            if ctot is not None:
                t0 = time.perf_counter()
                cres = ctot.batch(bb, ang)
                t_c[key] = min(t_c[key], time.perf_counter() - t0)
    res = total_batch(b3c, ang)
    err = np.nanmax(np.hypot(res.x - poses[:, 0], res.y - poses[:, 1]))
    fig['total_batch'] = {'rows': nb}
    for key, label in (('shared', 'shared beacons'), ('per_row', 'per-row beacons')):
        print(f'ToTal batch, {label}, N = {nb}: {nb / t_np[key]:.3g} rows/s '
              f'({t_np[key] * 1e3:.1f} ms' + (f'; max error {err:.1e} m, '
                                               f'{res.valid.mean() * 100:.2f} % valid)'
                                               if key == 'shared' else ')'))
        fig['total_batch'][f'{key}_rows_per_s'] = nb / t_np[key]
        if ctot is not None:
            print(f'  C (gcc {gcc_version()} -O2, ctypes): {nb / t_c[key]:.3g} rows/s '
                  f'({t_c[key] * 1e3:.1f} ms): numpy at {t_c[key] / t_np[key]:.2f}x the C speed '
                  f'(target >= 0.5x)')
            fig['total_batch'][f'{key}_c_rows_per_s'] = nb / t_c[key]
            fig['total_batch'][f'{key}_speed_vs_c'] = t_c[key] / t_np[key]
    if ctot is not None:
        cx, cy, cth, cinv, cval = ctot.batch(b3c, ang)
        dth = np.remainder(cth - res.theta + np.pi, 2 * np.pi) - np.pi
        agree = max(float(np.nanmax(np.abs(cx - res.x))), float(np.nanmax(np.abs(cy - res.y))),
                    float(np.nanmax(np.abs(dth))))
        same_valid = bool(np.array_equal(cval, res.valid))
        print(f'  C vs numpy: max difference {agree:.1e} (m, rad), same valid rows: {same_valid}')
        fig['total_batch']['c_max_difference'] = agree
        fig['total_batch']['c_same_valid'] = same_valid
        fig['total_batch']['gcc'] = gcc_version()

    # ---- bearing LS and TDOA
    off = np.array([0.04, 0.01, 0.02])
    pose = np.array([1.2, 0.8, 0.5])
    z = bearing_ls.bearing_model(pose, TABLE_BEACONS, off)[0] + rng.normal(0, 1e-3, 4)
    k = 300
    dt = best_of(lambda: [bearing_ls.solve(TABLE_BEACONS, z, 1e-6, off) for _ in range(k)], 3)
    print(f'bearing LS (4 beacons, ToTal start): {dt / k * 1e3:.3f} ms per revolution')
    fig['bearing_ls_ms'] = dt / k * 1e3
    e = np.array([1.2, 0.8, 0.35])
    rho = np.linalg.norm(RECEIVERS - e, axis=1) + rng.normal(0, 0.01, 5)
    d = rho - rho[0]
    dt = best_of(lambda: [tdoa.solve(RECEIVERS, 0, d, 0.35, cov=1e-4) for _ in range(k)], 3)
    print(f'TDOA Gauss-Newton (5 receivers, Chan start): {dt / k * 1e3:.3f} ms per batch')
    fig['tdoa_ms'] = dt / k * 1e3

    # ---- EKF
    noise = OdometryNoise()
    ekf = PoseEKF(noise)
    ekf.initialise(pose, np.diag([1e-4, 1e-4, 1e-4]))
    inc = np.array([0.005, 0.0, 0.01])
    m = 5000
    dt = best_of(lambda: [ekf.predict(inc, 0.01) for _ in range(m)], 3)
    print(f'EKF predict: {dt / m * 1e6:.1f} µs')
    fig['ekf_predict_us'] = dt / m * 1e6
    ekf.initialise(pose, np.diag([1e-4, 1e-4, 1e-4]))
    zb = float(bearing_ls.bearing_model(pose, TABLE_BEACONS[2:3], off)[0][0])
    dt = best_of(lambda: [ekf.update_bearing(TABLE_BEACONS[2], zb, 1e-6, off)
                          for _ in range(m)], 3)
    print(f'EKF bearing update (gated, wrapped): {dt / m * 1e6:.1f} µs  (target <= 20 µs)')
    fig['ekf_bearing_update_us'] = dt / m * 1e6
    ekf.initialise(pose, np.diag([1e-4, 1e-4, 1e-4]))
    h, _ = range_difference_model(pose, RECEIVERS[1:], RECEIVERS[0], (0.0, 0.0, 0.35))
    R = 1e-4 * (np.eye(4) + np.ones((4, 4)))
    dt = best_of(lambda: [ekf.update_range_differences(RECEIVERS[1:], RECEIVERS[0], h, R,
                                                       (0.0, 0.0, 0.35)) for _ in range(m)], 3)
    print(f'EKF DPOA batch update (4 range differences, joint): {dt / m * 1e6:.1f} µs '
          f' (target <= 500 µs)')
    fig['ekf_dpoa_update_us'] = dt / m * 1e6

    # ---- FusionCore end to end (odometry 100 Hz, revolution of 4 bearings, DPOA 4 pairs)
    core = FusionCore(FusionConfig(turret_offset=tuple(off), emitter_offset=(0.0, 0.0, 0.35)))
    core.set_beacon_map({i: tuple(b) for i, b in enumerate(TABLE_BEACONS)})
    core.set_pose(0.0, *pose, np.diag([1e-4, 1e-4, 1e-4]))
    t_odom = [0.0]
    moving = [True]
    v, w = 0.5, 1.0  # exact arc, so that the simulated bearings agree with the odometry

    def arc(t):
        return np.array([v / w * math.sin(w * t), v / w * (1.0 - math.cos(w * t)), w * t])

    def odom_step():
        t_odom[0] += 0.01
        core.add_odometry(t_odom[0], *arc(t_odom[0] if moving[0] else t_stop[0]))

    t_stop = [0.0]

    def make_revolution(t_end):
        """One revolution ending at t_end: each bearing at the instant the turret passes."""
        t0 = t_end - 0.1
        z0 = bearing_ls.bearing_model(compose(pose, arc(t0)), TABLE_BEACONS, off)[0]
        times = (z0 % (2 * math.pi)) / (2 * math.pi * 10.0)
        zz = np.array([bearing_ls.bearing_model(compose(pose, arc(t0 + tau)),
                                                TABLE_BEACONS[i:i + 1], off)[0][0]
                       for i, tau in enumerate(times)])
        return t0, times, [0, 1, 2, 3], zz % (2 * math.pi), np.full(4, 1e-6)

    def revolution(compute_fix):
        for _ in range(10):
            odom_step()
        core.add_bearings(*make_revolution(t_odom[0]), compute_fix=compute_fix,
                         revolution_complete=True)

    for _ in range(30):
        revolution(False)  # fill the history
    r = 200
    dt = best_of(lambda: [odom_step() for _ in range(r)], 3)
    print(f'FusionCore add_odometry: {dt / r * 1e6:.1f} µs per message')
    fig['fusion_odometry_us'] = dt / r * 1e6
    t_odom_msg = dt
    t_rev = best_of(lambda: [revolution(False) for _ in range(r // 10)], 3) / (r // 10)
    t_gen = best_of(lambda: [make_revolution(t_odom[0]) for _ in range(r // 10)], 3) / (r // 10)
    t_odo10 = 10 * dt / r + t_gen  # the odometry messages and the simulation, not timed below
    print(f'FusionCore add_bearings (4 bearings, each at its own time, no fix): '
          f'{(t_rev - t_odo10) * 1e3:.3f} ms per revolution')
    fig['fusion_revolution_ms'] = (t_rev - t_odo10) * 1e3
    t_rev_fix = best_of(lambda: [revolution(True) for _ in range(r // 10)], 3) / (r // 10)
    print(f'FusionCore add_bearings with the ToTal/LS revolution fix: '
          f'{(t_rev_fix - t_odo10) * 1e3:.3f} ms per revolution  (target <= 0.3 ms)')
    fig['fusion_revolution_with_fix_ms'] = (t_rev_fix - t_odo10) * 1e3
    moving[0] = False  # a standing robot, so that a fixed batch stays consistent
    t_stop[0] = t_odom[0]
    for _ in range(200):
        odom_step()
    x = compose(pose, arc(t_stop[0]))
    rr = np.linalg.norm(RECEIVERS - [x[0], x[1], 0.35], axis=1)
    dt = t_odom_msg

    def dpoa(compute_fix):
        odom_step()  # 100 Hz odometry between batches; the batch is 5 ms old on arrival
        core.add_range_differences(t_odom[0] - 0.005, RECEIVERS[1:], RECEIVERS[0], rr[1:] - rr[0],
                                   np.full(4, 1e-4), 1e-4, compute_fix=compute_fix)
    t_odo = dt / r
    dt = best_of(lambda: [dpoa(False) for _ in range(r)], 3)
    print(f'FusionCore add_range_differences (joint update, no fix): '
          f'{(dt / r - t_odo) * 1e3:.3f} ms per batch')
    fig['fusion_dpoa_ms'] = (dt / r - t_odo) * 1e3
    dt = best_of(lambda: [dpoa(True) for _ in range(r)], 3)
    print(f'FusionCore add_range_differences with the TDOA fix: {(dt / r - t_odo) * 1e3:.3f} ms '
          f'per batch')
    fig['fusion_dpoa_with_fix_ms'] = (dt / r - t_odo) * 1e3
    c = core.counters()
    print(f'FusionCore history entries at the end: {len(core.history())}; bearings accepted '
          f'{c["bearing"].get("accepted", 0)}, gated {c["bearing"].get("gated", 0)}; range-'
          f'difference batches accepted {c["range_difference"].get("accepted", 0)}, gated '
          f'{c["range_difference"].get("gated", 0)}; kidnaps {c["events"]["kidnaps"]}')
    fig['fusion_kidnaps'] = c['events']['kidnaps']
    return fig


if __name__ == '__main__':
    main()
