"""A recording's inputs through the localization without DDS: the tuning loop for real data.

``replay(recording, system)`` reads a rosbag2 recording (``recording.read_recording``) in the
order it was received and feeds the localization's inputs — the beacon map, wheel odometry,
bearings (or, when none were recorded, the turret's capture stream decoded by the same
``beams_sensor.bearings`` decoder as the turret node), DPOA batches and ``initialpose`` —
through the localization node's record-level rules and FusionCore
(``offline.localization``), with the parameters ``system`` gives the localization (its
parameter files, the scenario, ``--param`` overrides). It is as fast as the filter: no clock, no
waiting. When the recording holds ground truth the poses are scored against it, and so are the
poses the live localization published (recorded), over the same stamps.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from beams_beacons.codes import bits_to_code
from beams_sensor.bearings import BearingsDecoder
from beams_sensor.parameters import bearings_decoder
from interfaces_py import layouts, topics
from interfaces_py.beacon_map import BeaconMap
from interfaces_py.conversions import (odometry_to_pose2d, pose_with_covariance_to_pose2d,
                                       stamp_to_seconds)
from interfaces_py.errors import LayoutError
from interfaces_py.pointcloud import nonfinite_fields, unpack
from interfaces_py.scenario_binding import irlps_available

from .evaluation import TrackEvaluator
from .offline import localization, node_values
from .recording import read_recording, recording_info
from .system_file import SystemSpec


def _name(namespace: str, topic: str) -> str:
    return topic if topic.startswith('/') else namespace.rstrip('/') + '/' + topic


def _finite(batch: np.ndarray) -> np.ndarray:
    """The records without NaN/Inf (the node drops the others, counted)."""
    bad = nonfinite_fields(batch)
    if not bad:
        return batch
    keep = np.ones(len(batch), dtype=bool)
    for name in bad:
        keep &= np.isfinite(batch[name])
    return batch[keep]


def edges_decoder(system: SystemSpec, namespace: str = '/') -> BearingsDecoder:
    """The decoder of a recorded capture stream: the one the turret sensor node of the robot in
    ``namespace`` runs (its parameters from ``system``, its builder), so a replay decodes the
    edges as the live node did."""
    return bearings_decoder(node_values(system, 'turret_sensor_node', namespace)[0])


def replay(recording: str | Path, system: SystemSpec, namespace: str = '/',
           warmup_s: float = 2.0) -> dict:
    """Replay ``recording``'s inputs of the robot in ``namespace`` (see the module doc)."""
    wall0 = time.perf_counter()
    info = recording_info(recording)
    name = {k: _name(namespace, t) for k, t in (
        ('odom', topics.ODOM), ('bearings', topics.BEARINGS), ('edges', topics.EDGES),
        ('dpoa', topics.DPOA), ('initialpose', topics.INITIAL_POSE),
        ('truth', topics.GROUND_TRUTH), ('pose', topics.POSE), ('beacons', topics.BEACONS))}
    robot = system.scenario.robot(namespace)
    core, inputs = localization(system, robot)
    # The sensors the localization fuses, as its node would: parameters and scenario.
    p = node_values(system, 'localization_node', robot.namespace)[0]
    use = {'bearings': p['use_beams'] and system.scenario.sensors['beams'],
           'dpoa': p['use_irlps'] and system.scenario.sensors['irlps']
           and irlps_available(system.scenario)}
    if not use['bearings']:
        name['bearings'] = name['edges'] = None
    if not use['dpoa']:
        name['dpoa'] = None
    # The bearings the localization received when they were recorded; the capture stream (a
    # real driver's, or the turret simulator's) decoded here only when they were not.
    use_edges = name['bearings'] not in info.topics and name['edges'] in info.topics
    decoder = edges_decoder(system, robot.namespace) if use_edges else None
    if not use_edges:
        name['edges'] = None
    fused, live = TrackEvaluator(), TrackEvaluator()    # windowed below, on common stamps
    counts = {k: 0 for k in ('odom', 'bearings', 'dpoa', 'beacons', 'initialpose', 'truth')}
    beacon_map = BeaconMap()     # the one rule of every node (a contested id: the earliest)
    last_pose_t = -math.inf

    def publish_pose() -> None:
        nonlocal last_pose_t
        p = core.pose()
        if p is not None and p[0] >= last_pose_t:
            last_pose_t = p[0]
            fused.add_estimate(p[0], *p[1], p[2], p[0])

    wanted = [t for t in name.values() if t is not None and t in info.topics]
    for m in read_recording(recording, wanted):
        msg = m.message
        try:
            if m.topic == name['truth']:
                p = odometry_to_pose2d(msg)
                fused.add_truth(p.t, p.x, p.y, p.yaw)
                live.add_truth(p.t, p.x, p.y, p.yaw)
                counts['truth'] += 1
            elif m.topic == name['pose']:
                p = pose_with_covariance_to_pose2d(msg)
                live.add_estimate(p.t, p.x, p.y, p.yaw, p.cov, p.t)
            elif m.topic == name['beacons']:
                beacon_map.update(_finite(unpack(layouts.BEACONS, msg)),
                                  stamp_to_seconds(msg.header.stamp))
                if decoder is not None:
                    decoder.set_codes({b.beacon_id: bits_to_code(b.code_bits, b.code_length)
                                       for b in beacon_map.beacons.values()})
                core.set_beacon_map(beacon_map.xy())
                counts['beacons'] += 1
            elif m.topic == name['odom']:
                p = odometry_to_pose2d(msg)
                if inputs.odometry(p.t, p.x, p.y, p.yaw, clock_now=p.t).fused:
                    counts['odom'] += 1
                    publish_pose()
            elif m.topic in (name['bearings'], name['edges']):
                t0 = stamp_to_seconds(msg.header.stamp)
                if m.topic == name['edges']:
                    batches = [(b.stamp, b.records)
                               for b in decoder.feed(unpack(layouts.EDGES, msg), t0)]
                else:
                    batches = [(t0, unpack(layouts.BEARINGS, msg))]
                for t0, records in batches:
                    records = _finite(records)
                    if len(records) and inputs.bearings(t0, records).fused:
                        counts['bearings'] += 1
                        publish_pose()
            elif m.topic == name['dpoa']:
                records = _finite(unpack(layouts.DPOA, msg))
                if len(records) and inputs.dpoa(stamp_to_seconds(msg.header.stamp),
                                                 records).fused:
                    counts['dpoa'] += 1
                    publish_pose()
            elif m.topic == name['initialpose']:
                p = pose_with_covariance_to_pose2d(msg)
                core.set_pose(p.t, p.x, p.y, p.yaw, p.cov)
                counts['initialpose'] += 1
        except LayoutError:
            continue      # a malformed recorded message: the node would have dropped it too
    span = info.duration_s
    out = {'recording': str(recording), 'duration_s': span,
           'wall_s': time.perf_counter() - wall0, 'messages_fused': counts,
           'source': 'edges' if use_edges else 'bearings', 'counters': core.counters()}
    out['speedup'] = span / out['wall_s'] if out['wall_s'] > 0 else None
    if counts['truth'] and fused.estimates:
        # Both over one window of stamps: from warmup_s after the later of the two first poses
        # to the earlier last one (the live localization may have started later or stopped
        # first), so the replay and the live run are scored on the same instants.
        t0 = fused.estimates[0][0] if not live.estimates else max(fused.estimates[0][0],
                                                                   live.estimates[0][0])
        t1 = fused.estimates[-1][0] if not live.estimates else min(fused.estimates[-1][0],
                                                                    live.estimates[-1][0])
        out['window_s'] = [t0 + warmup_s, t1]
        for key, ev in (('fused', fused), ('live', live)):
            if ev.estimates:
                out[key] = _windowed(ev, t0 + warmup_s, t1).summary(max(t1 - t0 - warmup_s, 0.0))
    return out


def _windowed(ev: TrackEvaluator, t0: float, t1: float) -> TrackEvaluator:
    """``ev`` with only the estimates stamped in [t0, t1]."""
    out = TrackEvaluator()
    out.truth = ev.truth
    keep = [k for k, e in enumerate(ev.estimates) if t0 <= e[0] <= t1]
    out.estimates = [ev.estimates[k] for k in keep]
    out.receive_times = [ev.receive_times[k] for k in keep]
    return out
