"""localization node: a thin ROS adapter around ``FusionCore``.

Subscribes (relative names, so a robot namespace applies):
- ``odom`` (nav_msgs/Odometry, odom -> base_link): wheel odometry, the prediction input
- ``beams/bearings`` (PointCloud2, layout bearings): one turret revolution per message
- ``irlps/dpoa`` (PointCloud2, layout dpoa): one batch of receiver pairs per message
- ``/beams/beacons`` (PointCloud2, layout beacons, latched): the beacon map
- ``initialpose`` (PoseWithCovarianceStamped, map): re-initialisation by a user

Publishes ``localization/pose`` (PoseWithCovarianceStamped, map), ``localization/odometry``
(Odometry map -> base_link with twist), ``beams/triangulated_pose`` and ``irlps/position`` (the
per-sensor fixes) and ``/diagnostics``.

Every input is checked before it reaches the filter, the way robot_localization and AMCL do it: a
message that does not decode, holds NaN/Inf, is in the wrong frame, or is stamped too far in the
future or the past is dropped, logged (throttled) and counted in diagnostics; the node keeps
running.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from interfaces_py import frames, layouts, qos, topics
from interfaces_py.conversions import (cov3_to_cov6, fill_pose, odometry_to_pose2d,
                                       pose_with_covariance_msg, pose_with_covariance_to_pose2d,
                                       stamp_to_seconds)
from interfaces_py.diagnostics import ERROR, OK, WARN, DropCounter, make_array, make_status
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.params import declare, reject_unknown
from interfaces_py.pointcloud import nonfinite_fields, unpack
from interfaces_py.runner import run_node
from interfaces_py.scenario import load_scenario

from .fusion import FusionConfig, FusionCore
from .motion import OdometryNoise

_STATUS_LEVEL = {'tracking': OK, 'reinitialised': OK, 'uninitialised': WARN,
                 'dead_reckoning': WARN, 'lost': ERROR}
_STATUS_TEXT = {
    'tracking': 'tracking: fusing absolute measurements',
    'reinitialised': 're-initialised from an absolute fix',
    'uninitialised': 'waiting for a first fix (3 beacons, a TDOA pair or /initialpose)',
    'dead_reckoning': 'no absolute measurement accepted: dead reckoning on odometry, '
                      'covariance growing',
    'lost': 'kidnapping detected (persistent gating failures): waiting for a triangulation',
}


class LocalizationNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('localization', **kwargs)
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731 - local shorthand
        scenario_file = d('scenario_file', '', 'scenario YAML: sensor mounting offsets are taken '
                          'from its robot section when set')
        self.map_frame = d('map_frame', frames.MAP, 'frame of the published pose')
        self.odom_frame = d('odom_frame', frames.ODOM, 'frame of the odometry input')
        self.base_frame = d('base_link_frame', frames.BASE_LINK, 'robot body frame')
        self.turret_frame = d('turret_frame', frames.TURRET, 'frame of the bearings input')
        self.use_beams = d('use_beams', True, 'fuse BeAMS bearings')
        self.use_irlps = d('use_irlps', True, 'fuse IR-LPS range differences')
        turret = d('turret_offset', [0.0, 0.0, 0.0], 'turret pose on base_link: x [m], y [m], '
                   'yaw [rad]')
        emitter = d('emitter_offset', [0.0, 0.0, 0.5], 'IR emitter position on base_link: '
                    'x, y, z [m] (z = height above the floor)')
        alphas = d('process_noise_alphas', [1.5e-4, 3.75e-5, 1.5e-4, 1e-6, 1.5e-6],
                   'odometry increment noise alpha1..alpha5: rad²/rad, rad²/m, m²/m, m²/rad, '
                   'm²/m', min_value=0.0)
        q = d('process_noise_floor', [1e-8, 1e-8], 'time floor of the process noise: '
              'q_xy [m²/s], q_theta [rad²/s]', min_value=0.0)
        gate = d('mahalanobis_gate_probability', 0.999, 'chi-square probability of the '
                 'Mahalanobis gate of every measurement', min_value=0.5, max_value=0.999999)
        history = d('history_length', 2.0, 'rewind/replay window for late measurements [s]',
                    min_value=0.1, max_value=30.0)
        self.max_future = d('max_future_stamp_s', 0.5, 'drop inputs stamped further in the '
                            'future than this [s]', min_value=0.0)
        self.max_age = d('max_stamp_age_s', 5.0, 'drop inputs older than this [s]',
                         min_value=0.0)
        dr_timeout = d('sensor_timeout', 1.0, 'no absolute measurement for longer: status '
                       'dead_reckoning [s]', min_value=0.01)
        kidnap_window = d('kidnap_window_s', 0.5, 'window of the kidnap detector [s]',
                          min_value=0.05)
        kidnap_min = d('kidnap_min_rejections', 10, 'gated measurements within the window that '
                       'declare a kidnapping', min_value=1)
        kidnap_frac = d('kidnap_reject_fraction', 0.8, 'share of gated measurements within the '
                        'window that declares a kidnapping', min_value=0.01, max_value=1.0)
        var_floor = d('bearing_variance_floor', 0.0, 'lower bound of every bearing variance '
                      '[rad²]', min_value=0.0)
        self.stream_timeout = d('stream_timeout_s', 1.0, 'an enabled input silent for longer '
                                'is reported as degraded in diagnostics [s]', min_value=0.05)
        self.diag_period = d('diagnostics_period_s', 1.0, 'diagnostics publication period [s]',
                             min_value=0.05)
        reject_unknown(self)
        if scenario_file:
            sc = load_scenario(scenario_file)
            robot = sc.robot(self.get_namespace())
            turret = [robot.turret_offset.x, robot.turret_offset.y, 0.0]
            emitter = [robot.emitter_offset.x, robot.emitter_offset.y, robot.emitter_offset.z]
            self.use_beams = self.use_beams and sc.sensors['beams']
            self.use_irlps = self.use_irlps and sc.sensors['irlps']
        for name, value, n in (('turret_offset', turret, 3), ('emitter_offset', emitter, 3),
                               ('process_noise_alphas', alphas, 5),
                               ('process_noise_floor', q, 2)):
            if len(value) != n:
                raise ConfigError(f'parameter {self.get_fully_qualified_name()}.{name}: '
                                  f'expected {n} numbers, got {len(value)}')
        try:
            config = FusionConfig(
                turret_offset=tuple(turret), emitter_offset=tuple(emitter),
                noise=OdometryNoise(*alphas, q_xy=q[0], q_theta=q[1]), gate_probability=gate,
                history_s=history, dead_reckoning_timeout_s=dr_timeout,
                kidnap_window_s=kidnap_window, kidnap_min_rejections=kidnap_min,
                kidnap_reject_fraction=kidnap_frac, bearing_variance_floor=var_floor)
        except ValueError as exc:
            raise ConfigError(f'node {self.get_fully_qualified_name()}: {exc}') from exc
        self.core = FusionCore(config)
        self.drops = {k: DropCounter() for k in ('odom', 'bearings', 'dpoa', 'beacons',
                                                 'initialpose')}
        self.received = {k: 0 for k in self.drops}
        self.last_arrival = {k: None for k in self.drops}   # monotonic time of the last message
        self.last_published_t = -math.inf
        self.published = 0
        # End-to-end latency: DDS source timestamp of a sensor message (when the driver published
        # it) to the publication of the pose that fused it, on the same machine clock.
        # A fused message whose pose is not out yet waits in _pending (the next pose includes it).
        self.latency_ms = {'bearings': deque(maxlen=2000), 'dpoa': deque(maxlen=2000)}
        self._pending: list[tuple[str, int]] = []

        self.pose_pub = self.create_publisher(PoseWithCovarianceStamped, topics.POSE,
                                              qos.RELIABLE)
        self.odometry_pub = self.create_publisher(Odometry, topics.ODOMETRY, qos.RELIABLE)
        self.fix_pub = self.create_publisher(PoseWithCovarianceStamped, topics.TRIANGULATED_POSE,
                                             qos.RELIABLE)
        self.tdoa_pub = self.create_publisher(PoseWithCovarianceStamped, topics.IRLPS_POSITION,
                                              qos.RELIABLE)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, qos.SENSOR_SUB)
        self.create_subscription(PointCloud2, topics.BEACONS, self._on_beacons, qos.LATCHED_SUB)
        if self.use_beams:
            self.create_subscription(PointCloud2, topics.BEARINGS, self._on_bearings,
                                     qos.SENSOR_SUB)
        if self.use_irlps:
            self.create_subscription(PointCloud2, topics.DPOA, self._on_dpoa, qos.SENSOR_SUB)
        self.create_subscription(PoseWithCovarianceStamped, topics.INITIAL_POSE,
                                 self._on_initial_pose, qos.RELIABLE)
        self.create_timer(self.diag_period, self._publish_diagnostics)
        self.get_logger().info(f'fusing odometry{" + BeAMS bearings" if self.use_beams else ""}'
                               f'{" + IR-LPS range differences" if self.use_irlps else ""}; '
                               f'turret at {turret}, emitter at {emitter} on base_link')

    # -- input checks --------------------------------------------------------------------------
    def _drop(self, source: str, reason: str, detail: str = '', n: int = 1) -> None:
        self.drops[source].count(reason, n)
        self.get_logger().warn(f'{source}: dropped ({reason}){": " + detail if detail else ""}',
                               throttle_duration_sec=2.0)

    def _stamp_ok(self, source: str, t: float) -> bool:
        now = stamp_to_seconds(self.get_clock().now().to_msg())
        if t > now + self.max_future:
            self._drop(source, 'future_stamp', f'stamp {t - now:.3f} s ahead of the clock')
            return False
        if t < now - self.max_age:
            self._drop(source, 'stale_stamp', f'stamp {now - t:.3f} s old')
            return False
        return True

    def _frame_ok(self, source: str, frame_id: str, expected: str) -> bool:
        if frame_id != expected:
            self._drop(source, 'wrong_frame', f'frame_id {frame_id!r}, expected {expected!r}')
            return False
        return True

    def _decode(self, source: str, layout, msg):
        try:
            batch = unpack(layout, msg)
        except LayoutError as exc:
            self._drop(source, 'malformed', str(exc))
            return None
        bad = nonfinite_fields(batch)
        if bad:
            rows = np.zeros(len(batch), dtype=bool)
            for name in bad:
                rows |= ~np.isfinite(batch[name])
            self._drop(source, 'nonfinite_record', f'NaN/Inf in {", ".join(bad)}',
                       int(rows.sum()))
            batch = batch[~rows]
        return batch

    # -- callbacks -------------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        self.received['odom'] += 1
        self.last_arrival['odom'] = time.monotonic()
        try:
            p = odometry_to_pose2d(msg)
        except LayoutError as exc:
            self._drop('odom', 'malformed', str(exc))
            return
        if not (self._frame_ok('odom', p.frame_id, self.odom_frame)
                and self._stamp_ok('odom', p.t)):
            return
        if not self.core.add_odometry(p.t, p.x, p.y, p.yaw):
            self._drop('odom', 'out_of_order_or_duplicate', f'stamp {p.t:.6f}')
            return
        self._publish_pose(msg.twist.twist)

    def _on_beacons(self, msg: PointCloud2) -> None:
        self.received['beacons'] += 1
        batch = self._decode('beacons', layouts.BEACONS, msg)
        if batch is None or not self._frame_ok('beacons', msg.header.frame_id, self.map_frame):
            return
        if len(batch) == 0:
            self._drop('beacons', 'empty_batch')
            return
        beacons = self.core.beacon_map
        for rec in batch:
            beacons[int(rec['beacon_id'])] = (float(rec['x']), float(rec['y']))
        self.core.set_beacon_map(beacons)

    def _fused(self, source: str, info) -> None:
        """Note that a message of ``source`` was fused; its latency ends at the next pose."""
        sent = info.get('source_timestamp') if isinstance(info, dict) else None
        if sent:
            self._pending.append((source, sent))

    def _on_bearings(self, msg: PointCloud2, info) -> None:
        self.received['bearings'] += 1
        self.last_arrival['bearings'] = time.monotonic()
        batch = self._decode('bearings', layouts.BEARINGS, msg)
        if batch is None or not self._frame_ok('bearings', msg.header.frame_id,
                                               self.turret_frame):
            return
        t0 = stamp_to_seconds(msg.header.stamp)
        if not self._stamp_ok('bearings', t0):
            return
        ok = batch[batch['status'] == layouts.STATUS_OK]
        ok = ok[(ok['variance'] > 0) & (ok['bearing'] >= 0) & (ok['bearing'] < 2 * math.pi + 1e-9)]
        if len(ok) == 0:
            if len(batch) == 0:
                self._drop('bearings', 'empty_batch')
            return
        result = self.core.add_bearings(t0, ok['time'], ok['beacon_id'], ok['bearing'],
                                        ok['variance'])
        unknown = sum(o == 'unknown_beacon' for o in result.outcomes)
        if unknown:
            self._drop('bearings', 'unknown_beacon_id', f'{unknown} detection(s)', unknown)
        if result.fix is not None:
            f = result.fix
            self.fix_pub.publish(pose_with_covariance_msg(f.t, self.map_frame, *f.pose, f.cov))
        self._fused('bearings', info)
        self._publish_pose(None)

    def _on_dpoa(self, msg: PointCloud2, info) -> None:
        self.received['dpoa'] += 1
        self.last_arrival['dpoa'] = time.monotonic()
        batch = self._decode('dpoa', layouts.DPOA, msg)
        if batch is None or not self._frame_ok('dpoa', msg.header.frame_id, self.map_frame):
            return
        t0 = stamp_to_seconds(msg.header.stamp)
        if not self._stamp_ok('dpoa', t0):
            return
        if len(batch) == 0:
            self._drop('dpoa', 'empty_batch')
            return
        refs = np.unique(batch['reference_id'])
        if len(refs) != 1:
            self._drop('dpoa', 'mixed_references', f'reference ids {refs.tolist()}')
            return
        own = batch['variance'] - batch['reference_variance']
        if np.any(own < 0) or np.any(batch['reference_variance'] < 0):
            self._drop('dpoa', 'invalid_variance', 'variance < reference_variance')
            return
        t = t0 + float(np.mean(batch['time']))
        ref = np.array([batch['ref_x'][0], batch['ref_y'][0], batch['ref_z'][0]])
        receivers = np.column_stack([batch['x'], batch['y'], batch['z']])
        result = self.core.add_range_differences(t, receivers, ref, batch['range_difference'],
                                                 own, float(batch['reference_variance'][0]))
        if result.fix is not None:
            f = result.fix
            cov = np.array(f.cov, dtype=float)
            if not np.isfinite(cov[2, 2]):
                cov[2, 2] = 1e6        # heading unknown to a TDOA fix alone
            yaw = f.pose[2] if math.isfinite(f.pose[2]) else 0.0
            self.tdoa_pub.publish(pose_with_covariance_msg(f.t, self.map_frame, f.pose[0],
                                                           f.pose[1], yaw, cov))
        self._fused('dpoa', info)
        self._publish_pose(None)

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self.received['initialpose'] += 1
        try:
            p = pose_with_covariance_to_pose2d(msg)
        except LayoutError as exc:
            self._drop('initialpose', 'malformed', str(exc))
            return
        # AMCL's rule: an initial pose in another frame is refused, not silently re-interpreted.
        if not self._frame_ok('initialpose', p.frame_id, self.map_frame):
            return
        if not np.all(np.linalg.eigvalsh(0.5 * (p.cov + p.cov.T)) > 0):
            self._drop('initialpose', 'covariance_not_positive_definite')
            return
        t = p.t if p.t > 0 else max(self.core.latest_time,
                                    stamp_to_seconds(self.get_clock().now().to_msg()))
        self.core.set_pose(t, p.x, p.y, p.yaw, p.cov)
        self.get_logger().info(f'initial pose set to ({p.x:.3f}, {p.y:.3f}, {p.yaw:.3f})')

    # -- outputs -------------------------------------------------------------------------------
    def _publish_pose(self, twist) -> bool:
        """Publish the current estimate; False when there is nothing new to publish."""
        pose = self.core.pose()
        if pose is None:
            return False
        t, x, P = pose
        # Equal stamps are allowed: a bearing fused after the odometry of the same instant
        # refines that instant's estimate, and waiting for the next odometry would add latency.
        if t < self.last_published_t:
            return False
        self.last_published_t = t
        self.published += 1
        msg = pose_with_covariance_msg(t, self.map_frame, x[0], x[1], x[2], P)
        self.pose_pub.publish(msg)
        odom = Odometry()
        odom.header = msg.header
        odom.child_frame_id = self.base_frame
        fill_pose(odom.pose.pose, x[0], x[1], x[2])
        odom.pose.covariance = cov3_to_cov6(P)
        v = self.core.velocity()
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = float(v[0]), float(v[1])
        odom.twist.twist.angular.z = float(v[2])
        if twist is not None:
            odom.twist.twist.linear.x = twist.linear.x
            odom.twist.twist.angular.z = twist.angular.z
        self.odometry_pub.publish(odom)
        if self._pending:
            now = time.time_ns()
            for source, sent in self._pending:
                self.latency_ms[source].append((now - sent) * 1e-6)
            self._pending.clear()
        return True

    def _publish_diagnostics(self) -> None:
        status = self.core.status
        values = dict(self.core.diagnostics())
        values['poses_published'] = self.published
        for source, counter in self.drops.items():
            values[f'{source}.received'] = self.received[source]
            values.update(counter.as_values(f'{source}.dropped'))
        values['beacons_known'] = len(self.core.beacon_map)
        for source, lat in self.latency_ms.items():
            if lat:
                arr = np.fromiter(lat, dtype=float)
                values[f'{source}_to_pose_latency_ms.median'] = float(np.median(arr))
                values[f'{source}_to_pose_latency_ms.p95'] = float(np.percentile(arr, 95))
                values[f'{source}_to_pose_latency_ms.samples'] = arr.size
        message = _STATUS_TEXT.get(status, status)
        if status == 'dead_reckoning' and 'last_absolute_age_s' in values:
            message += f' (last absolute fix {values["last_absolute_age_s"]:.1f} s ago)'
        if not self.use_beams and not self.use_irlps:
            message = 'no absolute sensor enabled: odometry only, covariance growing'
        # Degraded mode: an enabled input stream that fell silent (its driver died or hangs).
        now = time.monotonic()
        silent = []
        for source, enabled in (('odom', True), ('bearings', self.use_beams),
                                ('dpoa', self.use_irlps)):
            last = self.last_arrival[source]
            age = None if last is None else now - last
            values[f'{source}.silent_for_s'] = -1.0 if age is None else age
            if enabled and (age is None or age > self.stream_timeout):
                silent.append(source)
        level = _STATUS_LEVEL.get(status, WARN)
        if silent:
            message += f'; degraded: no {", ".join(silent)} for > {self.stream_timeout:g} s'
            level = max(level, WARN)
        values['degraded_inputs'] = ','.join(silent)
        stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(make_array(stamp, [make_status(
            f'{self.get_fully_qualified_name()}: pose', level, message,
            values, hardware_id=self.base_frame)]))


def main(args=None) -> None:
    run_node(LocalizationNode, args)


if __name__ == '__main__':
    main()
