"""The orchestrator's own node: watches the graph and the topics, and scores each robot's pose.

It never publishes: it only observes what the system does, as a user's tool would. What it scores
against must be the simulator's truth, so a ground-truth message another publisher could have sent
(another frame, a stamp not after the last one or ahead of the clock) is not taken as truth, and a
beacon record that describes no possible beacon is not mapped: both pass the input gate the nodes
reading them apply (``interfaces_py.input_gate``), and what it refuses is counted in
``malformed``. Its callbacks are contained like every node's (a bug in scoring must not stop the
orchestrator that runs it).
"""

from __future__ import annotations

import functools
import time

from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from interfaces_py import frames, layouts, qos, topics
from interfaces_py.beacon_map import BeaconMap
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import (odometry_to_pose2d, pose_with_covariance_to_pose2d,
                                       stamp_to_seconds)
from interfaces_py.errors import LayoutError
from interfaces_py.input_gate import InputGate
from interfaces_py.pointcloud import unpack

from .evaluation import TrackEvaluator, bearing_records, range_difference_records


def _join(ns: str, name: str) -> str:
    return name if name.startswith('/') else (ns.rstrip('/') + '/' + name)


# More records than any turret revolution or receiver cell produces: a misbehaving driver's
# batch, counted but neither logged for the bound nor mapped (it would only stall the monitor).
MAX_PLAUSIBLE_RECORDS = 1024


class SystemMonitor(ContainedNode):
    """Counts sensor records per robot, keeps the beacon map and coverage, scores poses."""

    def __init__(self, robots: tuple[str, ...] = ('/',), warmup_s: float = 2.0, **kwargs) -> None:
        super().__init__('beams_system_monitor', **kwargs)
        self.robots = robots or ('/',)
        self.tracks = {r: TrackEvaluator(warmup_s=warmup_s) for r in self.robots}
        # Stand-alone per-sensor fixes, scored like the fused pose (position only for TDOA).
        self.fix_tracks = {r: {'triangulated': TrackEvaluator(warmup_s=warmup_s),
                               'irlps': TrackEvaluator(warmup_s=warmup_s)} for r in self.robots}
        self.bearings_received = {r: 0 for r in self.robots}
        self.bearing_messages = {r: 0 for r in self.robots}
        self.dpoa_received = {r: 0 for r in self.robots}
        # What was measured when, with which variance (the posterior bound of the report):
        # the status-ok bearings (evaluation.bearing_records rows) and every DPOA batch.
        self.bearing_log = {r: [] for r in self.robots}
        self.dpoa_log = {r: [] for r in self.robots}
        self.truth_path = {r: [] for r in self.robots}
        self.estimate_path = {r: [] for r in self.robots}
        self.beacon_map = BeaconMap()      # the rule every node applies
        self.receivers: dict[int, tuple[float, float, float]] = {}
        self.coverage: OccupancyGrid | None = None
        self.malformed = 0
        self.implausible = 0
        self.truth_gates = {r: InputGate('ground_truth', frames=('', frames.MAP),
                                         max_future_s=self.MAX_FUTURE_STAMP_S,
                                         order='increasing') for r in self.robots}
        self.beacons_gate = InputGate('beacons', frames=(frames.MAP,),
                                      max_future_s=self.MAX_FUTURE_STAMP_S)
        for r in self.robots:
            self.create_subscription(Odometry, _join(r, topics.GROUND_TRUTH),
                                     lambda m, r=r: self._truth(r, m), qos.RELIABLE)
            self.create_subscription(PoseWithCovarianceStamped, _join(r, topics.POSE),
                                     lambda m, r=r: self._pose(r, m), qos.RELIABLE)
            self.create_subscription(PoseWithCovarianceStamped, _join(r, topics.TRIANGULATED_POSE),
                                     lambda m, r=r: self._fix(r, 'triangulated', m), qos.RELIABLE)
            self.create_subscription(PoseWithCovarianceStamped, _join(r, topics.IRLPS_POSITION),
                                     lambda m, r=r: self._fix(r, 'irlps', m), qos.RELIABLE)
            self.create_subscription(PointCloud2, _join(r, topics.BEARINGS),
                                     lambda m, r=r: self._bearings(r, m), qos.SENSOR_SUB)
            self.create_subscription(PointCloud2, _join(r, topics.DPOA),
                                     lambda m, r=r: self._dpoa(r, m), qos.SENSOR_SUB)
        self.create_subscription(PointCloud2, topics.BEACONS, self._beacons, qos.LATCHED_SUB)
        self.create_subscription(OccupancyGrid, topics.COVERAGE, self._coverage, qos.LATCHED_SUB)

    # A true pose (or beacon record) stamped further ahead of the monitor's clock than this is
    # not the simulator's.
    MAX_FUTURE_STAMP_S = 0.5

    def _decode(self, decode, msg):
        """``decode(msg)``, or None (counted in ``malformed``) when it refuses the message."""
        try:
            return decode(msg)
        except LayoutError:
            self.malformed += 1
            return None

    def _admit(self, result):
        """Count what an input gate refused in ``malformed``; the result when it passed."""
        self.malformed += sum(d.n for d in result.drops)
        return result if result.ok else None

    def _truth(self, robot: str, msg: Odometry) -> None:
        passed = self._admit(self.truth_gates[robot].pose(msg, self.stamp_now(),
                                                          odometry_to_pose2d))
        if passed is None:
            return
        p = passed.value
        self.tracks[robot].add_truth(p.t, p.x, p.y, p.yaw)
        for track in self.fix_tracks[robot].values():
            track.add_truth(p.t, p.x, p.y, p.yaw)
        self.truth_path[robot].append((p.t, p.x, p.y))

    def _pose(self, robot: str, msg: PoseWithCovarianceStamped) -> None:
        p = self._decode(pose_with_covariance_to_pose2d, msg)
        if p is None:
            return
        self.tracks[robot].add_estimate(p.t, p.x, p.y, p.yaw, p.cov, time.monotonic())
        self.estimate_path[robot].append((p.t, p.x, p.y))

    def _fix(self, robot: str, kind: str, msg: PoseWithCovarianceStamped) -> None:
        p = self._decode(pose_with_covariance_to_pose2d, msg)
        if p is None:
            return
        self.fix_tracks[robot][kind].add_estimate(p.t, p.x, p.y, p.yaw, p.cov, time.monotonic())

    def _bearings(self, robot: str, msg: PointCloud2) -> None:
        batch = self._decode(functools.partial(unpack, layouts.BEARINGS), msg)
        if batch is None:
            return
        self.bearing_messages[robot] += 1
        self.bearings_received[robot] += int((batch['status'] == layouts.STATUS_OK).sum())
        if len(batch) > MAX_PLAUSIBLE_RECORDS:       # no turret sees this many windows a turn
            self.implausible += 1
            return
        self.bearing_log[robot] += bearing_records(stamp_to_seconds(msg.header.stamp), batch)

    def _dpoa(self, robot: str, msg: PointCloud2) -> None:
        batch = self._decode(functools.partial(unpack, layouts.DPOA), msg)
        if batch is None:
            return
        self.dpoa_received[robot] += len(batch)
        records = range_difference_records(stamp_to_seconds(msg.header.stamp), batch) \
            if len(batch) <= MAX_PLAUSIBLE_RECORDS else []
        if not records:       # a batch the localization would not fuse maps no receiver either
            self.implausible += len(batch) > MAX_PLAUSIBLE_RECORDS
            return
        self.dpoa_log[robot] += records
        for rec in batch:
            self.receivers[int(rec['receiver_id'])] = (float(rec['x']), float(rec['y']),
                                                       float(rec['z']))
            self.receivers[int(rec['reference_id'])] = (float(rec['ref_x']), float(rec['ref_y']),
                                                        float(rec['ref_z']))

    def _beacons(self, msg: PointCloud2) -> None:
        passed = self._admit(self.beacons_gate.cloud(msg, self.stamp_now(), layouts.BEACONS))
        if passed is None:
            return
        update = self.beacon_map.update(passed.records, passed.stamp)
        self.malformed += sum(reason == 'invalid' for reason, _, _ in update.refused)

    def _coverage(self, msg: OccupancyGrid) -> None:
        self.coverage = msg

    @property
    def beacons(self) -> dict[int, tuple[float, float]]:
        """{beacon id: (x, y)} of the beacon map [m, map]."""
        return self.beacon_map.xy()

    # -- graph -------------------------------------------------------------------------------
    def topics_seen(self) -> dict[str, dict]:
        """Every topic of the graph with its types and publisher/subscriber counts."""
        seen = {}
        for name, types in self.get_topic_names_and_types():
            seen[name] = {'types': types, 'publishers': self.count_publishers(name),
                          'subscribers': self.count_subscribers(name)}
        return seen

    def missing_publishers(self, expected: tuple[str, ...]) -> list[str]:
        return [t for t in expected if self.count_publishers(t) == 0]

    def coverage_extent(self):
        """(x_min, x_max, y_min, y_max, grid as 2-D list) of the coverage map, or None."""
        m = self.coverage
        if m is None:
            return None
        w, h, res = m.info.width, m.info.height, m.info.resolution
        ox, oy = m.info.origin.position.x, m.info.origin.position.y
        return ox, ox + w * res, oy, oy + h * res, list(m.data), w, h

    def stamp_now(self) -> float:
        return stamp_to_seconds(self.get_clock().now().to_msg())
