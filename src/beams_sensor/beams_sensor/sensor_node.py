"""Turret sensor node: BeAMS bearings from the simulated turret or from a real capture stream.

``source: simulate`` — every turret revolution (62 400 ticks at 625 kHz = 99.84 ms) it simulates
the capture stream with :mod:`beams_sensor.turret` from the beacons on ``/beams/beacons`` and the
robot's ground truth on ``ground_truth/odom`` (pose and twist, in map), optionally publishes that
stream on ``beams/edges`` (``publish_edges``), and decodes it.
``source: edges`` — it decodes ``beams/edges`` from a real turret driver (codes from
``/beams/beacons``); nothing is simulated.

Each revolution's detections go out on ``beams/bearings`` (BEARINGS layout, frame beams_turret,
header.stamp = start of the revolution, per-detection ``time`` = instant of the window centre
relative to it, variance from :mod:`beams_sensor.variance`). Diagnostics on ``/diagnostics``.
A malformed input message is logged (throttled), counted and dropped.

EDGES convention: ticks are absolute timer ticks; header.stamp is the time of the message's first
zero reference (of its first event if it has none).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from beams_beacons.codes import bits_to_code
from interfaces_py import diagnostics, frames, layouts, qos, topics
from interfaces_py.conversions import odometry_to_pose2d, seconds_to_stamp, stamp_to_seconds
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.params import declare, reject_unknown
from interfaces_py.pointcloud import nonfinite_fields, pack, unpack
from interfaces_py.runner import run_node

from .decoder import STATUS_COLLISION, STATUS_OK, Detection, EdgeStreamDecoder
from .turret import (BIT_PERIOD_S, BeaconEmitter, PoseHistory, ReceiverModel, TurretTiming,
                     simulate_revolution)
from .variance import bearing_variance

_STATUS_CODE = {'ok': layouts.STATUS_OK, 'collision': layouts.STATUS_COLLISION,
                'unknown': layouts.STATUS_UNKNOWN}


class TurretSensorNode(Node):
    """BeAMS turret: physics (or a real capture stream) + decoder -> bearings."""

    def __init__(self, **kwargs) -> None:
        super().__init__('turret_sensor_node', **kwargs)
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        self.source = d('source', 'simulate', 'simulate the turret, or decode beams/edges from a '
                        'real driver', choices=['simulate', 'edges'])
        self.mount = (d('mount_x', 0.0, 'turret offset on base_link, x [m]'),
                      d('mount_y', 0.0, 'turret offset on base_link, y [m]'),
                      d('mount_z', 0.35, 'turret height on base_link [m]'))
        timer_hz = d('timer_hz', 625_000.0, 'common timer clock [Hz]', min_value=1e3)
        ticks_per_turn = d('ticks_per_turn', 62_400, 'virtual motor steps per turn', min_value=16)
        self.bit_period_s = d('bit_period_s', BIT_PERIOD_S, 'code bit period T_b [s]',
                              min_value=1e-6, max_value=1e-3)
        separation_bits = d('separation_bits', 4.0, 'edge-group timeout [bits]', min_value=1.5,
                            max_value=100.0)
        tolerance_bits = d('tolerance_bits', 0.4, 'duration classification tolerance [bits]',
                           min_value=0.05, max_value=0.49)
        max_bad = d('max_bad_durations', 0, 'bad durations tolerated in an accepted group',
                    min_value=0, max_value=100)
        min_votes = d('min_votes', 1, 'code triples needed to accept a group', min_value=1,
                      max_value=100)
        first_slack = d('first_edge_slack_bits', 4.0, 'extra length allowed to the first cut '
                        'burst (AGC jitter) [bits]', min_value=0.0, max_value=50.0)
        rx = ReceiverModel(
            fov_sigma_rad=math.radians(d('fov_sigma_deg', 1.0, 'width (sigma) of the optical '
                                         'power curve [deg]', min_value=0.01, max_value=30.0)),
            threshold_w_m2=d('threshold_w_m2', 5.9e-4, 'receiver power threshold P_th [W/m^2]',
                             min_value=1e-12),
            and_hypothesis=d('and_hypothesis', True, 'bursts shorter than min_burst_s do not '
                             'trigger the receiver (Section VII-E)'),
            min_burst_s=d('min_burst_s', 0.56 * BIT_PERIOD_S, 'shortest burst that triggers [s]',
                          min_value=0.0, max_value=1e-3),
            first_edge_sigma_s=d('first_edge_sigma_s', 25e-6, 'jitter of the first edge after '
                                 'a silence (AGC) [s]', min_value=0.0, max_value=1e-3),
            edge_sigma_s=d('edge_sigma_s', 1.5e-6, 'jitter of the other edges [s]',
                           min_value=0.0, max_value=1e-4),
            first_edge_delay_s=d('first_edge_delay_s', 0.0, 'mean extra delay of the first edge '
                                 '(AGC bias) [s]', min_value=-1e-3, max_value=1e-3),
            noise_burst_rate_hz=d('noise_burst_rate_hz', 0.0, 'spurious IR bursts per second',
                                  min_value=0.0, max_value=1e5),
        )
        self.receiver = rx
        self.publish_edges = d('publish_edges', False, 'also publish the simulated capture '
                               'stream on beams/edges')
        seed = d('seed', -1, 'random seed of the simulation; negative: entropy')
        self.gt_timeout_s = d('ground_truth_timeout_s', 0.5, 'simulate only while the ground '
                              'truth is fresher than this [s]', min_value=0.01, max_value=60.0)
        self.max_catch_up = d('max_catch_up_revolutions', 3, 'revolutions simulated at once '
                              'when late; older ones are skipped', min_value=1, max_value=100)
        diag_period = d('diagnostics_period_s', 1.0, 'diagnostics period [s]', min_value=0.05,
                        max_value=60.0)
        reject_unknown(self)

        self.rng = np.random.default_rng(seed if seed >= 0 else None)
        zero_tick = int(self.rng.integers(0, ticks_per_turn))   # timer value at the first switch
        self.t_start = self.get_clock().now().nanoseconds * 1e-9
        self.timing = TurretTiming(timer_hz=timer_hz, ticks_per_turn=ticks_per_turn,
                                   t0_s=self.t_start, zero_tick=zero_tick)
        self.decoder = EdgeStreamDecoder({}, timer_hz=timer_hz, ticks_per_turn=ticks_per_turn,
                                         bit_period_s=self.bit_period_s,
                                         separation_bits=separation_bits,
                                         tolerance_bits=tolerance_bits, max_bad=max_bad,
                                         min_votes=min_votes, first_edge_slack_bits=first_slack)
        self.beacons: dict[int, tuple[float, BeaconEmitter]] = {}   # id -> (stamp, emitter)
        self.variance: dict[int, float] = {}
        self.pose = PoseHistory(max_age_s=2.0)
        self.drops = diagnostics.DropCounter()
        self.counts = {'revolutions': 0, 'detections_ok': 0, 'collisions_rejected': 0,
                       'unknown_groups': 0, 'revolutions_skipped': 0}
        self.seen: set[int] = set()
        self.turn_rate_hz = float('nan')
        self._zero_history: deque[int] = deque(maxlen=2)
        self._origin: int | None = None      # tick of the zero reference used as angle 0
        self._anchor: tuple[float, int] | None = None   # (time, tick) for tick -> time
        self._next_rev = 0
        self._last_edge_tick: int | None = None

        self.create_subscription(PointCloud2, topics.BEACONS, self._on_beacons, qos.LATCHED_SUB)
        self._bearings_pub = self.create_publisher(PointCloud2, topics.BEARINGS, qos.SENSOR_PUB)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        if self.source == 'simulate':
            self.create_subscription(Odometry, topics.GROUND_TRUTH, self._on_ground_truth,
                                     qos.RELIABLE)
            self._edges_pub = (self.create_publisher(PointCloud2, topics.EDGES, qos.SENSOR_PUB)
                               if self.publish_edges else None)
            self.create_timer(self.timing.turn_period_s, self._on_revolution_timer)
        else:
            if self.publish_edges:
                raise ConfigError(f'parameter {self.get_name()}.publish_edges: only meaningful '
                                  f'with source: simulate')
            self._edges_pub = None
            self.create_subscription(PointCloud2, topics.EDGES, self._on_edges, qos.SENSOR_SUB)
        self.create_timer(diag_period, self._publish_diagnostics)
        self.get_logger().info(f'BeAMS turret ({self.source}), mount {self.mount} m, '
                               f'{ticks_per_turn} ticks/turn at {timer_hz:.0f} Hz')

    # ---------------------------------------------------------------- inputs
    def _drop(self, reason: str, detail: str) -> None:
        self.drops.count(reason)
        self.get_logger().warning(f'dropped input ({reason}): {detail}',
                                  throttle_duration_sec=5.0)

    def _on_beacons(self, msg: PointCloud2) -> None:
        try:
            recs = unpack(layouts.BEACONS, msg)
            bad = nonfinite_fields(recs)
            if bad:
                raise LayoutError(f'{topics.BEACONS}: non-finite values in {", ".join(bad)}')
        except LayoutError as exc:
            self._drop('beacons_malformed', str(exc))
            return
        stamp = stamp_to_seconds(msg.header.stamp)
        changed = False
        for rec in recs:
            bid = int(rec['beacon_id'])
            try:
                code = bits_to_code(int(rec['code_bits']), int(rec['code_length']))
                emitter = BeaconEmitter(bid, float(rec['x']), float(rec['y']), float(rec['z']),
                                        code, bit_period_s=float(rec['bit_period']),
                                        power_w_sr=float(rec['power']),
                                        phase_s=float(rec['phase']),
                                        drift_ppm=float(rec['drift_ppm']), ref_time_s=stamp)
            except ValueError as exc:
                self._drop('beacon_invalid', f'beacon {bid}: {exc}')
                continue
            old = self.beacons.get(bid)
            if old is not None and old[0] != stamp:
                # Two beacons claim the id: the one that started first stays (beacon_node rule).
                self.get_logger().error(f'two beacons publish id {bid}; keeping the older one',
                                        throttle_duration_sec=5.0)
                if old[0] < stamp:
                    continue
            if abs(emitter.bit_period_s - self.bit_period_s) > 1e-3 * self.bit_period_s:
                self.get_logger().warning(f'beacon {bid} bit period {emitter.bit_period_s} s '
                                          f'differs from the decoder bit_period_s '
                                          f'{self.bit_period_s} s', throttle_duration_sec=30.0)
            self.beacons[bid] = (stamp, emitter)
            self.variance[bid] = bearing_variance(code, self.receiver,
                                                  bit_period_s=self.bit_period_s,
                                                  timer_hz=self.timing.timer_hz,
                                                  ticks_per_turn=self.timing.ticks_per_turn)
            changed = True
        if changed:
            self.decoder.set_codes({bid: e.code for bid, (_, e) in self.beacons.items()})

    def _on_ground_truth(self, msg: Odometry) -> None:
        try:
            p = odometry_to_pose2d(msg)
            tw = msg.twist.twist
            vals = (tw.linear.x, tw.linear.y, tw.angular.z)
            if not all(math.isfinite(v) for v in vals):
                raise LayoutError('ground truth: twist is not finite')
            if msg.header.frame_id not in ('', frames.MAP):
                raise LayoutError(f'ground truth: frame_id {msg.header.frame_id!r}, expected '
                                  f'{frames.MAP!r}')
            self.pose.add(p.t, p.x, p.y, p.yaw, *vals)
        except (LayoutError, ValueError) as exc:
            self._drop('ground_truth_malformed', str(exc))

    def _on_edges(self, msg: PointCloud2) -> None:
        try:
            ev = unpack(layouts.EDGES, msg)
            ticks = ev['tick'].astype(np.int64)
            if np.any(np.diff(ticks) < 0):
                raise LayoutError(f'{topics.EDGES}: ticks are not in increasing order', 'tick')
            if np.any(ev['level'] > 1) or np.any(ev['kind'] > 1):
                raise LayoutError(f'{topics.EDGES}: level and kind must be 0 or 1', 'level')
            if ev.size and self._last_edge_tick is not None and ticks[0] < self._last_edge_tick:
                raise LayoutError(f'{topics.EDGES}: tick {ticks[0]} goes back before the previous '
                                  f'message ({self._last_edge_tick})', 'tick')
        except LayoutError as exc:
            self._drop('edges_malformed', str(exc))
            return
        if ev.size == 0:
            return
        self._last_edge_tick = int(ticks[-1])
        stamp = stamp_to_seconds(msg.header.stamp)
        zeros = ticks[ev['kind'] == layouts.EDGE_ZERO_REFERENCE]
        self._anchor = (stamp, int(zeros[0] if zeros.size else ticks[0]))
        for z in zeros.tolist():
            self._zero_reference(int(z))
        capture = ev['kind'] == layouts.EDGE_CAPTURE
        keep = capture & (ticks >= self._origin) if self._origin is not None else \
            np.zeros_like(capture)
        n_lost = int(np.sum(capture & ~keep))
        if n_lost:
            self.drops.count('edges_before_zero_reference', n_lost)
        if self._origin is None:
            return
        rel = ticks[keep] - self._origin
        dets = self.decoder.feed(zip(rel.tolist(), ev['level'][keep].tolist()),
                                 now_tick=int(ticks[-1]) - self._origin)
        self._publish_bearings(dets, stamp)

    def _zero_reference(self, z: int) -> None:
        if self._zero_history:
            period = z - self._zero_history[-1]
            if period > 0:
                self.turn_rate_hz = self.timing.timer_hz / period
        self._zero_history.append(z)
        T = self.timing.ticks_per_turn
        if self._origin is None or (z - self._origin) % T != 0:
            if self._origin is not None:
                self.get_logger().warning(f'zero reference at tick {z} is not a whole number of '
                                          f'turns after {self._origin}: re-anchoring the angle',
                                          throttle_duration_sec=5.0)
                self._publish_bearings(self.decoder.flush(), None)
                self.decoder = EdgeStreamDecoder(
                    {bid: e.code for bid, (_, e) in self.beacons.items()},
                    timer_hz=self.timing.timer_hz, ticks_per_turn=T,
                    bit_period_s=self.bit_period_s,
                    separation_bits=self.decoder.separation / self.decoder.bit_ticks,
                    tolerance_bits=self.decoder.tolerance_bits, max_bad=self.decoder.max_bad,
                    min_votes=self.decoder.min_votes,
                    first_edge_slack_bits=self.decoder.first_edge_slack_bits)
            self._origin = z

    # ---------------------------------------------------------------- simulation
    def _on_revolution_timer(self) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        T = self.timing.ticks_per_turn
        f = self.timing.timer_hz
        # Revolutions that are complete by now.
        done = math.floor((self.timing.count_at(now) - self.timing.zero_count) / T)
        if done - self._next_rev > self.max_catch_up:
            skip = done - self.max_catch_up - self._next_rev
            self.counts['revolutions_skipped'] += skip
            self._next_rev += skip
        while self._next_rev < done:
            k = self._next_rev
            self._next_rev += 1
            c0 = self.timing.revolution_start_count(k)
            t0 = float(self.timing.time_at(c0))
            t1 = float(self.timing.time_at(c0 + T))
            last = self.pose.last_time
            if last is None:
                self.drops.count('revolution_without_ground_truth')
                continue
            if t1 - last > self.gt_timeout_s:
                self.drops.count('revolution_ground_truth_stale')
                self.get_logger().warning(f'ground truth is {t1 - last:.2f} s old: not simulating',
                                          throttle_duration_sec=5.0)
                continue
            cap = simulate_revolution([e for _, e in self.beacons.values()], self.pose, k,
                                      timing=self.timing, receiver=self.receiver,
                                      mount=self.mount, rng=self.rng)
            self._zero_history.extend(cap.zero_ticks.tolist())
            if len(self._zero_history) == 2:
                period = self._zero_history[1] - self._zero_history[0]
                if period > 0:
                    self.turn_rate_hz = f / period
            if self._edges_pub is not None:
                self._publish_capture(cap, t0)
            self._anchor = (t0, self.timing.zero_tick + k * T)
            z = self.timing.zero_tick
            dets = self.decoder.feed(zip((cap.ticks - z).tolist(), cap.levels.tolist()),
                                     now_tick=int(math.floor(c0 + T)) - z)
            self._origin = z
            self._publish_bearings(dets, t0)

    def _publish_capture(self, cap, t0: float) -> None:
        n_e, n_z = cap.ticks.size, cap.zero_ticks.size
        ev = layouts.EDGES.empty(n_e + n_z)
        ev['tick'][:n_z] = cap.zero_ticks
        ev['kind'][:n_z] = layouts.EDGE_ZERO_REFERENCE
        ev['level'][:n_z] = 0
        ev['tick'][n_z:] = cap.ticks
        ev['level'][n_z:] = cap.levels
        ev['kind'][n_z:] = layouts.EDGE_CAPTURE
        ev = ev[np.argsort(ev['tick'], kind='stable')]
        self._edges_pub.publish(pack(layouts.EDGES, ev, stamp=seconds_to_stamp(t0),
                                     frame_id=frames.TURRET))

    # ---------------------------------------------------------------- outputs
    def _tick_time(self, tick: float) -> float:
        t_a, tick_a = self._anchor
        return t_a + (tick - tick_a) / self.timing.timer_hz

    def _publish_bearings(self, dets: list[Detection], stamp: float | None) -> None:
        origin = self._origin if self._origin is not None else 0
        if stamp is None:
            stamp = self._anchor[0] if self._anchor else self.get_clock().now().nanoseconds * 1e-9
        rec = layouts.BEARINGS.empty(len(dets))
        worst = max(self.variance.values(), default=float('nan'))
        for i, det in enumerate(dets):
            bid = det.beacon_id if det.beacon_id is not None else -1
            rec['beacon_id'][i] = bid
            rec['bearing'][i] = det.bearing
            rec['x'][i], rec['y'][i] = math.cos(det.bearing), math.sin(det.bearing)
            rec['window'][i] = det.window
            rec['rising'][i] = det.rising_tick + origin
            rec['falling'][i] = det.falling_tick + origin
            rec['variance'][i] = self.variance.get(bid, worst) if det.status == STATUS_OK \
                else worst
            rec['status'][i] = _STATUS_CODE[det.status]
            rec['time'][i] = (self._tick_time(det.mid_tick + origin) - stamp) if self._anchor \
                else 0.0
            if det.status == STATUS_OK:
                self.counts['detections_ok'] += 1
                self.seen.add(bid)
            elif det.status == STATUS_COLLISION:
                self.counts['collisions_rejected'] += 1
            else:
                self.counts['unknown_groups'] += 1
        self.counts['revolutions'] += 1
        self._bearings_pub.publish(pack(layouts.BEARINGS, rec, stamp=seconds_to_stamp(stamp),
                                        frame_id=frames.TURRET))

    def _publish_diagnostics(self) -> None:
        seen = sorted(self.seen)
        self.seen = set()
        level, message = diagnostics.OK, f'{len(seen)} beacons seen'
        if self.source == 'simulate' and self.pose.last_time is None:
            level, message = diagnostics.WARN, 'no ground truth yet'
        elif self.source == 'edges' and self._origin is None:
            level, message = diagnostics.WARN, 'no zero reference yet'
        elif len(seen) < 3:
            level, message = diagnostics.WARN, f'only {len(seen)} beacons seen (3 needed)'
        values = {'source': self.source, 'turn_rate_hz': self.turn_rate_hz,
                  'beacons_known': len(self.beacons),
                  'beacons_seen': ' '.join(map(str, seen)), **self.counts,
                  **self.drops.as_values()}
        status = diagnostics.make_status(f'{self.get_name()}: BeAMS turret', level, message,
                                         values, hardware_id='beams_turret')
        self._diag_pub.publish(diagnostics.make_array(self.get_clock().now().to_msg(), [status]))


def main(args=None) -> None:
    run_node(TurretSensorNode, args)


if __name__ == '__main__':
    main()
