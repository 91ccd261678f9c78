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
running. Also refused: duplicated messages and odometry stamps, out-of-order odometry (a late
odometry sample never resets the filter; only the node clock jumping back does), measurements
older than the rewind window (``too_old``; younger late ones are fused by rewind and replay), a
beacon id already mapped elsewhere, and DPOA records of receivers that are not in the known cell
layout (``receiver_ids``/``receiver_positions_m``, or the scenario's receivers).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from interfaces_py import layouts, qos, scenario_binding, topics
from interfaces_py.beacon_map import BeaconMap
from interfaces_py.checks import covariance_problem
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import (cov3_to_cov6, fill_pose, odometry_to_pose2d,
                                       pose_with_covariance_bytes, pose_with_covariance_to_pose2d,
                                       seconds_to_stamp, stamp_to_seconds)
from interfaces_py.diagnostics import ERROR, OK, WARN, make_array, make_status
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.drop_log import DropLog
from interfaces_py.input_gate import DropLedger, InputGate
from interfaces_py.params import declare_schema, yield_to_scenario
from interfaces_py.runner import run_node
from interfaces_py.scenario import NOISE_DEFAULTS, load_scenario_param

from .consistency import ConsistencyMonitor
from .fusion import FusionCore
from .measurements import LocalizationInputs
from .parameters import LOCALIZATION, localization_settings, receiver_layout

# Without a scenario the filter models the default scenario's wheel odometry.
DEFAULT_ODOMETRY_NOISE = NOISE_DEFAULTS['odometry']

# An ERROR finding is logged once; again only after this long without it [s].
FINDING_LOG_HOLD_S = 30.0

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


def _odometry(msg):
    """Pose2D of an Odometry whose twist is finite too (LayoutError otherwise)."""
    p = odometry_to_pose2d(msg)
    tw = msg.twist.twist
    if not all(math.isfinite(v) for v in (tw.linear.x, tw.linear.y, tw.angular.z)):
        raise LayoutError('odometry: twist is not finite', 'twist')
    return p


class LocalizationNode(ContainedNode):
    def __init__(self, **kwargs) -> None:
        super().__init__('localization', **kwargs)
        node = self.get_fully_qualified_name()
        values = declare_schema(self, LOCALIZATION)       # the one table (parameters.py)
        self.map_frame = values['map_frame']
        self.odom_frame = values['odom_frame']
        self.base_frame = values['base_link_frame']
        self.turret_frame = values['turret_frame']
        self.use_beams, self.use_irlps = values['use_beams'], values['use_irlps']
        self.max_future, self.max_age = values['max_future_stamp_s'], values['max_stamp_age_s']
        self.stream_timeout = values['stream_timeout_s']
        self.diag_period = values['diagnostics_period_s']
        for name, frame in (('map_frame', self.map_frame), ('odom_frame', self.odom_frame),
                            ('base_link_frame', self.base_frame),
                            ('turret_frame', self.turret_frame)):
            if not frame or any(c.isspace() for c in frame) or frame.startswith('/'):
                raise ConfigError(f'parameter {node}.{name}: {frame!r} is not a frame id '
                                  f'(non-empty, no spaces, no leading /)')
        wheel_noise = DEFAULT_ODOMETRY_NOISE
        self.scenario_name = ''
        # the parameters' own check, before the scenario replaces them
        receiver_layout(node, values['receiver_ids'], values['receiver_positions_m'])
        if values['scenario_file']:
            sc = load_scenario_param(self, values['scenario_file'])
            self.scenario_name = sc.name
            values.update(yield_to_scenario(
                self, scenario_binding.localization(sc, self.get_namespace()),
                {k: values[k] for k in ('turret_offset', 'emitter_offset', 'receiver_ids',
                                        'receiver_positions_m')}))
            wheel_noise = sc.noise['odometry']
            self.use_beams = self.use_beams and sc.sensors['beams']
            self.use_irlps = (self.use_irlps and sc.sensors['irlps']
                              and scenario_binding.irlps_available(sc))
        turret, emitter = values['turret_offset'], values['emitter_offset']
        settings = localization_settings(values, node, wheel_noise)
        self.receiver_layout = settings.receiver_layout
        self.core = FusionCore(settings.fusion)
        self.consistency = ConsistencyMonitor(settings.consistency)
        self.inputs = LocalizationInputs(self.core, self.consistency, self.receiver_layout,
                                         settings.receiver_tolerance_m)
        # finding key -> (monotonic time it was logged, last time it was active)
        self._findings_logged: dict[str, tuple[float, float]] = {}
        self.drops = DropLedger(('odom', 'bearings', 'dpoa', 'beacons', 'initialpose'))
        self.received = {k: 0 for k in self.drops}
        # messages that passed every check and reached the filter: received - used were all
        # counted under a drop reason (none vanishes silently; the live fuzz test checks it)
        self.used = {k: 0 for k in self.drops}
        # node-clock time of the last *accepted* message of each input (degraded-mode check:
        # a stream of garbage must not make a dead input look alive)
        self.last_arrival = {k: None for k in self.drops}
        self.last_published_t = -math.inf
        self.published = 0
        self.drop_log = DropLog(self, self.drops, throttle_s=2.0)   # counted, logged
        # The one input gate (interfaces_py.input_gate) of each input: decode, frame, stamp
        # window, empty batch, NaN/Inf records, duplicates (the last 256 messages). The odometry
        # order and the content checks (ids, variances, rewind window) are LocalizationInputs'.
        window = dict(max_future_s=self.max_future, max_age_s=self.max_age)
        self.gates = {
            'odom': InputGate('odom', frames=(self.odom_frame,),
                              child_frames=('', self.base_frame), **window),
            'bearings': InputGate('bearings', frames=(self.turret_frame,), duplicates=256,
                                  **window),
            'dpoa': InputGate('dpoa', frames=(self.map_frame,), duplicates=256, **window),
            # a latched record is stamped when its beacon started: only the future is refused
            'beacons': InputGate('beacons', frames=(self.map_frame,),
                                 max_future_s=self.max_future),
            # stamp 0 (tools that leave it unset) means "now"
            'initialpose': InputGate('initialpose', frames=(self.map_frame,),
                                     zero_stamp_is_now=True, **window),
        }
        self.beacon_map = BeaconMap()
        # Latency: a sensor message's arrival in its callback to the publication of the pose that
        # fused it (the node's own share; bench/bench_load.py measures from the driver's publish).
        # A fused message waits in _pending until the pose of its callback is out.
        self.latency_ms = {'bearings': deque(maxlen=2000), 'dpoa': deque(maxlen=2000)}
        self._pending: list[tuple[str, int]] = []

        self.pose_pub = self.create_publisher(PoseWithCovarianceStamped, topics.POSE,
                                              qos.RELIABLE)
        # The pose is always published. Its Odometry twin and the stand-alone fixes are built and
        # published only while someone subscribes (the volatile QoS gives a late subscriber no
        # history either way): each message costs ~0.2 ms of this node's CPU, at up to 100 Hz.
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
    # Every message passes its InputGate first (decode, frame, stamp window, empty, NaN/Inf,
    # duplicate: interfaces_py.input_gate), then the content checks of LocalizationInputs (ids,
    # order, rewind window). The first failing check names the reason a message (or a record,
    # for per-record reasons) is counted under in /diagnostics as '<source>.dropped.<reason>';
    # the node keeps running on whatever remains.
    def _now(self) -> float:
        return stamp_to_seconds(self.get_clock().now().to_msg())

    # -- callbacks -------------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        self.received['odom'] += 1
        passed = self.drop_log.admit('odom', self.gates['odom'].pose(msg, self._now(),
                                                                     _odometry))
        if passed is None:
            return
        p = passed.value
        out = self.inputs.odometry(p.t, p.x, p.y, p.yaw, self._now())
        self.drop_log.drops('odom', out.drops)
        if not out.fused:
            return
        self.last_arrival['odom'] = self._now()
        self.used['odom'] += 1
        self._publish_pose(msg.twist.twist)

    def _on_beacons(self, msg: PointCloud2) -> None:
        """The beacon map. A latched record's stamp is the instant its emission phase refers to:
        a beacon started long ago is normal, so only a stamp ahead of the clock is refused. Two
        beacons claiming one id: the one announced first (the earliest stamp) stays, the rule
        every node applies (``interfaces_py.beacon_map``; 'conflicting_beacon_id')."""
        self.received['beacons'] += 1
        passed = self.drop_log.admit('beacons', self.gates['beacons'].cloud(
            msg, self._now(), layouts.BEACONS))
        if passed is None:
            return
        batch, t = passed.records, passed.stamp
        update = self.beacon_map.update(batch, t)
        for reason, bid, detail in update.refused:
            if reason == 'invalid':   # e.g. an id > 2^31-1: bearings carry an int32 id
                self.drop_log.drop('beacons', 'invalid_record', f'beacon {bid}: {detail}')
            else:
                self.get_logger().error(detail, throttle_duration_sec=5.0)
                self.drop_log.drop('beacons', 'conflicting_beacon_id', f'beacon {bid}')
        if update.changed:
            self.core.set_beacon_map(self.beacon_map.xy())
        self.used['beacons'] += update.usable

    def _fused(self, source: str, arrived_ns: int) -> None:
        """Note that a message of ``source`` (arrived at ``arrived_ns``, wall clock) was fused;
        its latency ends at the pose its callback publishes."""
        self.used[source] += 1
        self.last_arrival[source] = self._now()
        self._pending.append((source, arrived_ns))

    def _measurement(self, source: str, msg: PointCloud2, layout, consume):
        """One batch of an absolute sensor: its input gate, then ``consume(stamp, records)``
        (LocalizationInputs' content checks and the filter); the outcome when it was fused,
        after the refined pose is published, else None."""
        arrived = time.time_ns()
        self.received[source] += 1
        passed = self.drop_log.admit(source, self.gates[source].cloud(msg, self._now(), layout))
        if passed is None:
            return None
        out = consume(passed.stamp, passed.records)
        self.drop_log.drops(source, out.drops)
        if not out.fused:
            return None
        self._fused(source, arrived)
        self._publish_pose(None)            # the refined pose first, then the by-product
        return out

    def _on_bearings(self, msg: PointCloud2) -> None:
        out = self._measurement('bearings', msg, layouts.BEARINGS, self.inputs.bearings)
        if out is not None and out.fix is not None and self.fix_pub.get_subscription_count():
            f = out.fix
            self.fix_pub.publish(pose_with_covariance_bytes(f.t, self.map_frame, *f.pose, f.cov))

    def _on_dpoa(self, msg: PointCloud2) -> None:
        out = self._measurement('dpoa', msg, layouts.DPOA, self.inputs.dpoa)
        if out is not None and out.fix is not None and self.tdoa_pub.get_subscription_count():
            f = out.fix
            cov = np.array(f.cov, dtype=float)
            if not np.isfinite(cov[2, 2]):
                cov[2, 2] = 1e6        # heading unknown to a TDOA fix alone
            yaw = f.pose[2] if math.isfinite(f.pose[2]) else 0.0
            self.tdoa_pub.publish(pose_with_covariance_bytes(f.t, self.map_frame, f.pose[0],
                                                             f.pose[1], yaw, cov))

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self.received['initialpose'] += 1
        # AMCL's rule: an initial pose in another frame is refused, not silently re-interpreted.
        # Stamp 0 (tools that leave it unset) means "now"; a set stamp must be plausible: a pose
        # stamped ahead of the clock would move the filter into the future, one older than
        # max_stamp_age_s (or negative) no longer says where the robot is.
        passed = self.drop_log.admit('initialpose', self.gates['initialpose'].pose(
            msg, self._now(), pose_with_covariance_to_pose2d))
        if passed is None:
            return
        p = passed.value
        problem = covariance_problem(p.cov)
        if problem is not None:
            self.drop_log.drop('initialpose', problem, f'x, y, yaw covariance {p.cov.tolist()}')
            return
        t = p.t if p.t != 0 else max(self.core.latest_time, self._now())
        self.core.set_pose(t, p.x, p.y, p.yaw, p.cov)
        self.used['initialpose'] += 1
        self.get_logger().info(f'initial pose set to ({p.x:.3f}, {p.y:.3f}, {p.yaw:.3f})')

    # -- outputs -------------------------------------------------------------------------------
    def _publish_pose(self, twist) -> bool:
        """Publish the current estimate; False when there is nothing new to publish (the
        messages fused since the last pose then count no latency: no pose of theirs went out)."""
        pose = self.core.pose()
        # Equal stamps are allowed: a bearing fused after the odometry of the same instant
        # refines that instant's estimate, and waiting for the next odometry would add latency.
        if pose is None or pose[0] < self.last_published_t:
            self._pending.clear()
            return False
        t, x, P = pose
        self.last_published_t = t
        self.published += 1
        self.pose_pub.publish(pose_with_covariance_bytes(t, self.map_frame, x[0], x[1], x[2], P))
        if self.odometry_pub.get_subscription_count():
            self._publish_odometry(t, x, P, twist)
        if self._pending:
            now = time.time_ns()
            for source, sent in self._pending:
                self.latency_ms[source].append((now - sent) * 1e-6)
            self._pending.clear()
        return True

    def _publish_odometry(self, t: float, x, P, twist) -> None:
        """The same estimate as nav_msgs/Odometry (robot_localization's output type), with the
        filter's velocity."""
        odom = Odometry()
        odom.header.stamp = seconds_to_stamp(t)
        odom.header.frame_id = self.map_frame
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

    def _publish_diagnostics(self) -> None:
        status = self.core.status
        values = dict(self.core.diagnostics())
        values['poses_published'] = self.published
        for source, counter in self.drops.items():
            values[f'{source}.received'] = self.received[source]
            values[f'{source}.used'] = self.used[source]
            values.update(counter.as_values(f'{source}.dropped'))   # DropLedger's scheme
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
        # Node clock, not wall time: under use_sim_time a paused or fast replay is not a fault.
        now = self._now()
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
        level, message = self._consistency(values, level, message)
        level, message = self.callback_guard.report(level, message, values)
        stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(make_array(stamp, [make_status(
            f'{self.get_fully_qualified_name()}: pose', level, message,
            values, hardware_id=self.base_frame)]))


    def _consistency(self, values: dict, level: int, message: str) -> tuple[int, str]:
        """Add the consistency checks to the diagnostics; a new ERROR finding is logged once,
        with its figures, when it appears (and once more when it clears)."""
        layout = sorted(self.receiver_layout) if self.receiver_layout is not None else None
        figures, findings = self.consistency.evaluate(self.core.beacon_map, layout)
        values.update(figures)
        if self.scenario_name:
            values['scenario'] = self.scenario_name
        now = time.monotonic()
        active = set()
        for f in findings:
            message += f'; {f.message}'
            level = max(level, f.level)
            if f.level >= ERROR:
                active.add(f.key)
                # One line when it appears; a finding that flickers around its threshold is
                # not logged again within FINDING_LOG_HOLD_S (diagnostics show it throughout).
                last = self._findings_logged.get(f.key)
                if last is None or now - last[0] > FINDING_LOG_HOLD_S:
                    self.get_logger().error(f.message)
                    self._findings_logged[f.key] = (now, now)
                else:
                    self._findings_logged[f.key] = (last[0], now)
        for key, (_, seen) in list(self._findings_logged.items()):
            if key not in active and now - seen > FINDING_LOG_HOLD_S:
                self.get_logger().info(f'consistency: {key} back to normal')
                del self._findings_logged[key]
        values['inconsistencies'] = ' '.join(sorted(active))
        return level, message


def main(args=None) -> None:
    run_node(LocalizationNode, args)


if __name__ == '__main__':
    main()
