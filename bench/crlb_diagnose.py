#!/usr/bin/env python3
"""Where does the filter lose information? The default run against its posterior CRLB.

Runs a system in this process over real DDS (``beams_system.inprocess``), records every input the
localization gets (odometry, bearings, DPOA batches, each with its receive time), the ground
truth and the published poses, then compares, at the published poses' stamps:

- ``live``: the published poses (what the run report scores);
- ``bound``: the posterior CRLB (Tichavský et al. 1998) with every measurement up to the stamp
  (``localization.bounds.bound_along_run``, what the report's ``*_crlb_rmse_*`` are);
- ``bound_arrived``: the same bound with each measurement counted only from the instant its
  message arrived (a causal estimator cannot use a bearing before its revolution is published);
- ``replay``: a FusionCore (the node's configuration) fed offline with the same inputs, every
  measurement fused before the pose at its stamp is read (no latency);
- ``replay_true_noise``: the same with the true odometry noise (no 1.5 margin) as process noise.

    .venv/bin/python bench/crlb_diagnose.py --duration 30 [--scenario FILE] [--plot F.png]
        [--save run.pkl | --load run.pkl] [--json]

Run it with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import random
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SYSTEM = REPO / 'config' / 'system_default.yaml'
NODE_SEEDS = {'turret_simulator': {'seed': 12}, 'irlps_receivers': {'seed': 13},
              'robot_sim': {'seed': 11}}


def record(scenario: str | None, duration_s: float, domain_id: int) -> dict:
    """Run the default system (on ``scenario``) and record what the localization receives."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import PointCloud2

    from beams_system import inprocess
    from beams_system.system_file import load_system
    from interfaces_py import layouts, qos, topics
    from interfaces_py.conversions import (odometry_to_pose2d, pose_with_covariance_to_pose2d,
                                           stamp_to_seconds)
    from interfaces_py.pointcloud import unpack

    spec = load_system(SYSTEM, NODE_SEEDS, scenario)
    rec = {'odom': [], 'truth': [], 'pose': [], 'bearings': [], 'dpoa': [], 'beacons': {}}

    class Recorder(Node):
        def __init__(self, **kw):
            super().__init__('crlb_recorder', **kw)
            self.create_subscription(Odometry, topics.ODOM, self._odom, qos.SENSOR_SUB)
            self.create_subscription(Odometry, topics.GROUND_TRUTH, self._truth, qos.RELIABLE)
            self.create_subscription(PoseWithCovarianceStamped, topics.POSE, self._pose,
                                     qos.RELIABLE)
            self.create_subscription(PointCloud2, topics.BEARINGS, self._bearings,
                                     qos.SENSOR_SUB)
            self.create_subscription(PointCloud2, topics.DPOA, self._dpoa, qos.SENSOR_SUB)
            self.create_subscription(PointCloud2, topics.BEACONS, self._beacons,
                                     qos.LATCHED_SUB)

        def _now(self) -> float:
            return self.get_clock().now().nanoseconds * 1e-9

        def _odom(self, m):
            p = odometry_to_pose2d(m)
            rec['odom'].append((p.t, p.x, p.y, p.yaw, self._now()))

        def _truth(self, m):
            p = odometry_to_pose2d(m)
            rec['truth'].append((p.t, p.x, p.y, p.yaw))

        def _pose(self, m):
            p = pose_with_covariance_to_pose2d(m)
            rec['pose'].append((p.t, p.x, p.y, p.yaw, self._now()))

        def _bearings(self, m):
            rec['bearings'].append((stamp_to_seconds(m.header.stamp), self._now(),
                                    unpack(layouts.BEARINGS, m)))

        def _dpoa(self, m):
            rec['dpoa'].append((stamp_to_seconds(m.header.stamp), self._now(),
                                unpack(layouts.DPOA, m)))

        def _beacons(self, m):
            for r in unpack(layouts.BEACONS, m):
                rec['beacons'][int(r['beacon_id'])] = (float(r['x']), float(r['y']))

    with inprocess.ros_session(domain_id) as (context, executor):
        inprocess.compose(spec, context, executor)
        executor.add_node(Recorder(context=context))
        t_end = time.monotonic() + duration_s + 3.0
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.02)
    sc = spec.scenario
    rec['scenario'] = {'turret': (sc.turret_offset.x, sc.turret_offset.y, 0.0),
                       'emitter': (sc.emitter_offset.x, sc.emitter_offset.y, sc.emitter_offset.z),
                       'odometry': dict(sc.noise['odometry']), 'name': sc.name}
    return rec


def _truth_at(truth: np.ndarray, t: np.ndarray) -> np.ndarray:
    yaw = np.unwrap(truth[:, 3])
    return np.column_stack([np.interp(t, truth[:, 0], truth[:, 1]),
                            np.interp(t, truth[:, 0], truth[:, 2]),
                            np.interp(t, truth[:, 0], yaw)])


def _errors(truth: np.ndarray, est: np.ndarray) -> np.ndarray:
    """(pos error, heading error) at the estimates' stamps (est rows t, x, y, yaw)."""
    tr = _truth_at(truth, est[:, 0])
    dth = (est[:, 3] - tr[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.column_stack([np.hypot(est[:, 1] - tr[:, 0], est[:, 2] - tr[:, 1]), dth])


def replay(rec: dict, noise, mode: str = 'instant', latency_s: float = 0.005) -> np.ndarray:
    """A FusionCore with the node's configuration fed offline with the recorded inputs; the pose
    at each published pose's stamp. When each input is given to it (``mode``):

    - 'instant': every measurement at its own instant, each bearing alone (no latency: what the
      bound assumes);
    - 'arrival': as the live node got them (a revolution's bearings together when its message
      arrived), the pose read when the live one was received: reproduces the live filter;
    - 'detection': as 'arrival', but each bearing alone ``latency_s`` after its own instant (a
      turret that publishes every detection when its window closes)."""
    from localization.fusion import FusionConfig, FusionCore

    sc = rec['scenario']
    core = FusionCore(FusionConfig(turret_offset=tuple(sc['turret']),
                                   emitter_offset=tuple(sc['emitter']), noise=noise))
    core.set_beacon_map(rec['beacons'])
    events = []
    for row in rec['odom']:
        t, x, y, yaw = row[:4]
        events.append((row[4] if mode != 'instant' and len(row) > 4 else t, 0,
                       ('odom', t, (x, y, yaw))))
    for t0, ta, b in rec['bearings']:
        ok = b[b['status'] == 0]
        if not len(ok):
            continue
        if mode == 'arrival':
            events.append((ta, 1, ('bearings', t0, ok, slice(0, len(ok)))))
            continue
        lat = 0.0 if mode == 'instant' else latency_s
        for i in range(len(ok)):
            events.append((t0 + float(ok['time'][i]) + lat, 1, ('bearing', t0, ok, i)))
    for t0, ta, d in rec['dpoa']:
        if len(d):
            t = t0 + float(np.mean(d['time']))
            events.append((t if mode == 'instant' else ta, 1, ('dpoa', t, d)))
    queries = [p[0] for p in rec['pose']]
    events += [(p[0] if mode == 'instant' else p[4], 2, ('pose', k))
               for k, p in enumerate(rec['pose'])]
    events.sort(key=lambda e: (e[0], e[1]))
    out = np.full((len(queries), 4), np.nan)
    for _, _, (kind, *data) in events:
        if kind == 'odom':
            core.add_odometry(data[0], *data[1])
        elif kind in ('bearing', 'bearings'):
            t0, ok, i = data
            # one bearing at a time, or a revolution at once; the core collects a revolution
            # for its fix (initialisation) either way
            sel = i if kind == 'bearings' else slice(i, i + 1)
            core.add_bearings(t0, ok['time'][sel], ok['beacon_id'][sel], ok['bearing'][sel],
                              ok['variance'][sel], compute_fix=not core.initialised
                              or kind == 'bearings', revolution_complete=kind == 'bearings')
        elif kind == 'dpoa':
            t, d = data
            own = d['variance'] - d['reference_variance']
            core.add_range_differences(
                t, np.column_stack([d['x'], d['y'], d['z']]),
                np.array([d['ref_x'][0], d['ref_y'][0], d['ref_z'][0]]), d['range_difference'],
                own, float(d['reference_variance'][0]), compute_fix=False)
        else:
            k = data[0]
            try:
                p = core.pose(queries[k])
            except ValueError:
                p = None
            if p is not None:
                out[k] = (queries[k], *p[1])
    return out


def bounds(rec: dict, times: np.ndarray, arrived: bool) -> tuple[np.ndarray, np.ndarray]:
    """The posterior bound at ``times``; ``arrived``: each measurement dated at its arrival
    (it enters the bound then, evaluated at the true state of its own instant)."""
    from localization.bounds import true_odometry_noise

    sc = rec['scenario']
    truth = np.array(sorted(rec['truth']))
    noise = true_odometry_noise(**sc['odometry'])
    if not arrived:
        from beams_system.evaluation import (bearing_records, posterior_bound_figures,
                                             range_difference_records)
        brs, drs = [], []
        for t0, _, b in rec['bearings']:
            brs += bearing_records(t0, b)
        for t0, _, d in rec['dpoa']:
            drs += range_difference_records(t0, d)
        err = np.zeros((len(times), 7))
        err[:, 0] = times
        _, pos, head = posterior_bound_figures(truth, err, sc['odometry'], brs, rec['beacons'],
                                               drs, sc['turret'], sc['emitter'])
        return pos, head
    # Causal version: the information of a message is added when it arrived, but a measurement
    # of instant t_m < t_arrival changes the state at t_m: approximate it by the information at
    # the truth of t_m moved to the arrival instant with the (noise-free) motion in between.
    # Simplest exact way: recompute the bound at each query from the measurements arrived by
    # then (O(n²), fine for a diagnosis of a few thousand poses at a stride).
    from localization.bounds import BearingRecord, bound_along_run
    from beams_system.evaluation import range_difference_records
    pos = np.full(len(times), np.nan)
    head = np.full(len(times), np.nan)
    meas = []   # (arrival, record)
    for t0, ta, b in rec['bearings']:
        ok = b[b['status'] == 0]
        for t, i, v in zip(ok['time'], ok['beacon_id'], ok['variance']):
            if int(i) in rec['beacons']:
                meas.append((ta, BearingRecord(t0 + float(t), rec['beacons'][int(i)], float(v))))
    for t0, ta, d in rec['dpoa']:
        for r in range_difference_records(t0, d):
            meas.append((ta, r))
    meas.sort(key=lambda m: m[0])
    arrivals = np.array([m[0] for m in meas])
    recv = np.array([p[4] for p in rec['pose']])
    stamps = np.array([p[0] for p in rec['pose']])
    for k, t in enumerate(times):
        j = int(np.searchsorted(stamps, t))
        if j >= len(stamps):
            continue
        n = int(np.searchsorted(arrivals, recv[j], side='right'))
        ms = [m[1] for m in meas[:n]]
        b = [m for m in ms if isinstance(m, BearingRecord)]
        r = [m for m in ms if not isinstance(m, BearingRecord)]
        p, h = bound_along_run(truth, noise, [t], b, r, sc['turret'], sc['emitter'])
        pos[k], head[k] = p[0], h[0]
    return pos, head


def analyse(rec: dict, warmup_s: float = 2.0, stride: int = 1, latency_s: float = 0.005) -> dict:
    from localization.bounds import true_odometry_noise
    from localization.motion import OdometryNoise

    truth = np.array(sorted(rec['truth']))
    live = np.array([p[:4] for p in rec['pose']])
    keep = (live[:, 0] >= max(live[0, 0], truth[0, 0]) + warmup_s) & (live[:, 0] <= truth[-1, 0])
    sc = rec['scenario']
    filt = OdometryNoise.from_wheel_odometry(**sc['odometry'])
    rows = {'live': _errors(truth, live)}
    for name, noise, mode in (
            ('replay_as_live', filt, 'arrival'), ('replay', filt, 'instant'),
            ('replay_true_noise', true_odometry_noise(**sc['odometry']), 'instant'),
            ('replay_per_detection', filt, 'detection')):
        est = replay(rec, noise, mode, latency_s)
        rows[name] = _errors(truth, np.where(np.isnan(est), live, est))
    pos, head = bounds(rec, live[:, 0], arrived=False)
    idx = np.flatnonzero(keep)[::stride]
    pa, ha = bounds(rec, live[idx, 0], arrived=True)
    out = {'poses_scored': int(keep.sum())}
    for name, e in rows.items():
        out[name] = {'position_rmse_m': float(np.sqrt(np.mean(e[keep, 0] ** 2))),
                     'heading_rmse_rad': float(np.sqrt(np.mean(e[keep, 1] ** 2)))}
    out['bound'] = {'position_rmse_m': float(np.sqrt(np.nanmean(pos[keep] ** 2))),
                    'heading_rmse_rad': float(np.sqrt(np.nanmean(head[keep] ** 2)))}
    out['bound_arrived'] = {'position_rmse_m': float(np.sqrt(np.nanmean(pa ** 2))),
                            'heading_rmse_rad': float(np.sqrt(np.nanmean(ha ** 2)))}
    for name in rows:
        out[name]['position_efficiency'] = out[name]['position_rmse_m'] / \
            out['bound']['position_rmse_m']
        out[name]['heading_efficiency'] = out[name]['heading_rmse_rad'] / \
            out['bound']['heading_rmse_rad']
    out['_series'] = {'t': live[keep, 0] - live[keep, 0][0], 'live': rows['live'][keep],
                      'replay': rows['replay'][keep], 'bound': np.column_stack([pos, head])[keep],
                      't_arrived': live[idx, 0] - live[keep, 0][0],
                      'bound_arrived': np.column_stack([pa, ha])}
    return out


def plot(out: dict, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    s = out['_series']
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    fig.suptitle(f'live filter {out["live"]["position_efficiency"]:.2f} / '
                 f'{out["live"]["heading_efficiency"]:.2f} x the posterior CRLB (position / '
                 f'heading); replayed without latency {out["replay"]["position_efficiency"]:.2f}'
                 f' / {out["replay"]["heading_efficiency"]:.2f}', fontsize=10)
    a1.plot(s['t'], s['live'][:, 0] * 100, 'k-', lw=0.6, label='live filter |error|')
    a1.plot(s['t'], s['replay'][:, 0] * 100, '-', color='tab:blue', lw=0.6, alpha=0.7,
            label='offline replay, no latency |error|')
    a1.plot(s['t'], s['bound'][:, 0] * 100, 'r--', lw=1.2, label='posterior CRLB std')
    a1.plot(s['t_arrived'], s['bound_arrived'][:, 0] * 100, 'm:', lw=1.2,
            label='CRLB std, measurements from their arrival')
    a1.set_ylabel('position (cm)')
    a1.legend(fontsize=7, loc='upper right')
    deg = 180 / math.pi
    a2.plot(s['t'], np.abs(s['live'][:, 1]) * deg, 'k-', lw=0.6, label='live filter |error|')
    a2.plot(s['t'], np.abs(s['replay'][:, 1]) * deg, '-', color='tab:blue', lw=0.6, alpha=0.7,
            label='offline replay, no latency |error|')
    a2.plot(s['t'], s['bound'][:, 1] * deg, 'r--', lw=1.2, label='posterior CRLB std')
    a2.plot(s['t_arrived'], s['bound_arrived'][:, 1] * deg, 'm:', lw=1.2,
            label='CRLB std, measurements from their arrival')
    a2.set_ylabel('heading (deg)')
    a2.set_xlabel('time (s)')
    a2.legend(fontsize=7, loc='upper right')
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=30.0)
    parser.add_argument('--scenario', default=None)
    parser.add_argument('--plot', default=None)
    parser.add_argument('--save', default=None)
    parser.add_argument('--load', default=None)
    parser.add_argument('--stride', type=int, default=5, help='poses between two evaluations of '
                        'the causal bound (quadratic cost)')
    parser.add_argument('--detection-latency-ms', type=float, default=5.0,
                        help='replay_per_detection: delay of each bearing after its instant')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if args.load:
        rec = pickle.loads(Path(args.load).read_bytes())
    else:
        domain = int(os.environ.get('ROS_DOMAIN_ID') or random.SystemRandom().randint(1, 232))
        rec = record(args.scenario, args.duration, domain)
        if args.save:
            Path(args.save).write_bytes(pickle.dumps(rec))
    out = analyse(rec, stride=args.stride, latency_s=args.detection_latency_ms * 1e-3)
    if args.plot:
        plot(out, args.plot)
    out.pop('_series')
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        b = out['bound']
        for name in (*[k for k in out if k.startswith(('live', 'replay'))], 'bound',
                     'bound_arrived'):
            r = out[name]
            print(f'{name:22s} position {r["position_rmse_m"] * 100:.3f} cm '
                  f'({r["position_rmse_m"] / b["position_rmse_m"]:.2f} x bound), heading '
                  f'{math.degrees(r["heading_rmse_rad"]):.3f} deg '
                  f'({r["heading_rmse_rad"] / b["heading_rmse_rad"]:.2f} x bound)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
