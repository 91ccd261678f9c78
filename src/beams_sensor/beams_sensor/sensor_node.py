"""Turret sensor node: BeAMS bearings from the simulated turret or from a real capture stream.

``source: simulate`` — every turret revolution (62 400 ticks at 625 kHz = 99.84 ms), as soon as
the ground truth covers it, it simulates the capture stream with :mod:`beams_sensor.turret` from the beacons on ``/beams/beacons`` and the
robot's ground truth on ``ground_truth/odom`` (pose and twist, in map), optionally publishes that
stream on ``beams/edges`` (``publish_edges``), and decodes it.
``source: edges`` — it decodes ``beams/edges`` from a real turret driver (codes from
``/beams/beacons``); nothing is simulated.

Each revolution's detections go out on ``beams/bearings`` (BEARINGS layout, frame beams_turret,
header.stamp = start of the revolution, per-detection ``time`` = instant of the window centre
relative to it, variance from :mod:`beams_sensor.variance`). Diagnostics on ``/diagnostics``.
A malformed input message is logged (throttled), counted and dropped.

Angles (both sources): Φ_r, Φ_f are counted from the latest optical-switch zero reference with
the ticks per turn *measured* between references (:mod:`beams_sensor.motor`), so a slipping motor
(a turn longer or shorter than 62 400 ticks) does not bias the bearings; diagnostics report the
measured turn rate and speed error (``turn_rate_correction: false`` uses the nominal count).
Simulation faults (docs/faults_physics.md): ``occluded_beacons``, ``reflection_rate`` (mirror
images in ``reflection_wall``), ``turret_speed_error`` (motor slip); the first two can be
changed at run time with set_parameters.

EDGES convention: ticks are absolute timer ticks; header.stamp is the time of the message's first
zero reference (of its first event if it has none).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import rclpy.logging
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import PointCloud2

from beams_beacons.codes import bits_to_code
from interfaces_py import diagnostics, frames, layouts, qos, scenario_binding, topics
from interfaces_py.checks import beacon_record_problems
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import odometry_to_pose2d, seconds_to_stamp, stamp_to_seconds
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.params import declare, reject_unknown, yield_to_scenario
from interfaces_py.scenario import load_scenario_param
from interfaces_py.pointcloud import nonfinite_fields, pack, unpack
from interfaces_py.runner import run_node

from .decoder import STATUS_COLLISION, STATUS_INVALID, STATUS_OK, Detection, EdgeStreamDecoder
from .motor import SlippingTurretTiming, TurnRateEstimator
from .turret import BIT_PERIOD_S, BeaconEmitter, PoseHistory, ReceiverModel, simulate_counts
from .variance import bearing_variance

_STATUS_CODE = {name: code for code, name in layouts.STATUS_NAMES.items()}


class TurretSensorNode(ContainedNode):
    """BeAMS turret: physics (or a real capture stream) + decoder -> bearings."""

    def __init__(self, **kwargs) -> None:
        super().__init__('turret_sensor_node', **kwargs)
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        scenario_file = d('scenario_file', '', 'scenario YAML: the turret mounting (its robot\'s '
                          'turret_offset) and the code bit period are taken from it when set')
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
        min_checksums = d('min_checksums', 0, 'checksums (two complete bursts of the code, '
                          'summing to 2 Nc) needed to accept a group; 0 = one code triple '
                          'suffices', min_value=0, max_value=100)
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
        # Fault injection (simulation only; the dynamic ones can be changed at run time with
        # set_parameters) and the turn-rate correction (both sources).
        self.fault = {
            'occluded_beacons': self._check_fault(
                'occluded_beacons', d('occluded_beacons', [], 'beacon ids whose light is blocked '
                                      '(an obstacle between them and the turret); dynamic',
                                      read_only=False)),
            'reflection_rate': d('reflection_rate', 0.0, 'share of the detections that are '
                                 'mirror images of a beacon in reflection_wall (a shiny wall: '
                                 'valid code, wrong bearing); dynamic', min_value=0.0,
                                 max_value=0.5, read_only=False),
            'reflection_wall': self._check_fault(
                'reflection_wall', d('reflection_wall', [0.0, 2.3, 3.0, 2.3], 'the mirror: two '
                                     'points x1, y1, x2, y2 of its line in map [m]; dynamic',
                                     read_only=False)),
            'reflection_gain': d('reflection_gain', 0.5, 'radiant intensity of a mirror image '
                                 'over its beacon\'s [-]; dynamic', min_value=1e-3,
                                 max_value=1.0, read_only=False),
            'turn_rate_correction': d('turn_rate_correction', True, 'angles from the ticks per '
                                      'turn measured between optical-switch zero references '
                                      '(false: the nominal ticks_per_turn); dynamic',
                                      read_only=False),
        }
        speed_error = d('turret_speed_error', 0.0, 'simulation: relative error of the true turret '
                        'speed (motor slip; 0.01 = 1 % fast) [-]', min_value=-0.1, max_value=0.1)
        turn_window = d('turn_rate_window', 8, 'zero-reference periods averaged to measure the '
                        'ticks per turn [turns]', min_value=1, max_value=1000)
        self.gt_wait_s = d('ground_truth_wait_s', 0.05, 'simulation: a finished revolution waits '
                           'at most this long for the ground truth covering it (then the pose is '
                           'extrapolated with the last twist) [s]', min_value=0.0, max_value=1.0)
        reject_unknown(self)
        if scenario_file:
            sc = load_scenario_param(self, scenario_file)
            eff = yield_to_scenario(self, scenario_binding.turret_sensor(sc, self.get_namespace()),
                                    {'mount_x': self.mount[0], 'mount_y': self.mount[1],
                                     'mount_z': self.mount[2], 'bit_period_s': self.bit_period_s})
            self.mount = (eff['mount_x'], eff['mount_y'], eff['mount_z'])
            self.bit_period_s = eff['bit_period_s']

        self.rng = np.random.default_rng(seed if seed >= 0 else None)
        # Faults draw from their own stream so that switching one on leaves the physics' noise.
        self.fault_rng = np.random.default_rng(seed + 1 if seed >= 0 else None)
        zero_tick = int(self.rng.integers(0, ticks_per_turn))   # timer value at the first switch
        self.t_start = self.get_clock().now().nanoseconds * 1e-9
        self.timing = SlippingTurretTiming(timer_hz=timer_hz, ticks_per_turn=ticks_per_turn,
                                           t0_s=self.t_start, zero_tick=zero_tick,
                                           speed_error=speed_error)
        self.turn_rate = TurnRateEstimator(ticks_per_turn, timer_hz, window=turn_window)
        self.fault_counts = {'reflections_injected': 0}
        self._reflection_credit = 0.0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.decoder = EdgeStreamDecoder({}, timer_hz=timer_hz, ticks_per_turn=ticks_per_turn,
                                         bit_period_s=self.bit_period_s,
                                         separation_bits=separation_bits,
                                         tolerance_bits=tolerance_bits, max_bad=max_bad,
                                         min_votes=min_votes, first_edge_slack_bits=first_slack,
                                         min_checksums=min_checksums)
        self.beacons: dict[int, tuple[float, BeaconEmitter]] = {}   # id -> (stamp, emitter)
        self.variance: dict[int, float] = {}
        self.pose = PoseHistory(max_age_s=2.0)
        self.drops = diagnostics.DropCounter()
        self.counts = {'revolutions': 0, 'detections_ok': 0, 'collisions_rejected': 0,
                       'invalid_rejected': 0, 'unknown_groups': 0, 'revolutions_skipped': 0}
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
            # Poll at 50 Hz: a revolution is simulated as soon as it is over and the ground
            # truth covers it (at most ground_truth_wait_s later).
            self.create_timer(min(self.timing.turn_period_s, 0.02), self._on_revolution_timer)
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
    # Plausibility limits of the input checks (a message's stamp against this node's clock) [s].
    MAX_FUTURE_STAMP_S = 0.5
    MAX_STAMP_AGE_S = 5.0
    # beams/edges: between consecutive messages the timer ticks must follow the stamps (625 kHz)
    # within this much [s]; after EDGES_RESTART_S without an accepted message the stream is taken
    # as restarted (a driver restart resets its timer) and decoding re-anchors.
    EDGES_TICK_TOLERANCE_S = 0.25
    EDGES_RESTART_S = 1.0
    _edges_last_rx: float | None = None              # node clock of the last accepted message
    _edges_anchor: tuple[float, int] | None = None   # (stamp, tick) of the last accepted message

    def _drop(self, reason: str, detail: str, n: int = 1) -> None:
        """Count ``n`` dropped inputs under ``reason`` (diagnostics 'dropped.<reason>') and log,
        throttled per reason (a logger object per reason: rclpy throttles per object)."""
        self.drops.count(reason, n)
        loggers = self.__dict__.setdefault('_drop_loggers', {})
        if reason not in loggers:
            loggers[reason] = rclpy.logging.get_logger(self.get_logger().name)
        loggers[reason].warning(f'dropped input ({reason}): {detail}', throttle_duration_sec=5.0)

    def _clock_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stamp_ok(self, prefix: str, t: float, *, check_age: bool = True) -> bool:
        """False (and '<prefix>_future_stamp' / '<prefix>_stale_stamp' counted) for a stamp
        ahead of the clock by more than MAX_FUTURE_STAMP_S or older than MAX_STAMP_AGE_S."""
        now = self._clock_s()
        if t > now + self.MAX_FUTURE_STAMP_S:
            self._drop(f'{prefix}_future_stamp', f'stamp {t - now:.3f} s ahead of the clock')
            return False
        if check_age and t < now - self.MAX_STAMP_AGE_S:
            self._drop(f'{prefix}_stale_stamp', f'stamp {now - t:.3f} s old')
            return False
        return True

    def _on_beacons(self, msg: PointCloud2) -> None:
        """Beacon records (latched). Their stamp is the instant the emission phase refers to, so
        an old stamp is normal; a stamp ahead of the clock, another frame, NaN/Inf or an
        impossible code is dropped. Two beacons claiming one id: the one that started first
        stays (beacon_node's rule); the same beacon re-announced later (a restart) replaces it."""
        try:
            recs = unpack(layouts.BEACONS, msg)
        except LayoutError as exc:
            self._drop('beacons_malformed', str(exc))
            return
        if msg.header.frame_id != frames.MAP:
            self._drop('beacons_wrong_frame', f'frame_id {msg.header.frame_id!r}, expected '
                                              f'{frames.MAP!r}')
            return
        stamp = stamp_to_seconds(msg.header.stamp)
        if not self._stamp_ok('beacons', stamp, check_age=False):
            return
        if recs.size == 0:
            self._drop('beacons_empty', 'no record')
            return
        finite = np.ones(recs.size, dtype=bool)
        for name in nonfinite_fields(recs):
            finite &= np.isfinite(recs[name])
        if not np.all(finite):
            self._drop('beacons_nonfinite', f'{int(np.sum(~finite))} record(s) with NaN/Inf',
                       int(np.sum(~finite)))
            recs = recs[finite]
        changed = False
        for rec, problem in zip(recs, beacon_record_problems(recs)):
            bid = int(rec['beacon_id'])
            if problem is not None:
                self._drop('beacon_invalid', f'beacon {bid}: {problem}')
                continue
            try:
                code = bits_to_code(int(rec['code_bits']), int(rec['code_length']))
                emitter = BeaconEmitter(bid, float(rec['x']), float(rec['y']), float(rec['z']),
                                        code, bit_period_s=float(rec['bit_period']),
                                        power_w_sr=float(rec['power']),
                                        phase_s=float(rec['phase']),
                                        drift_ppm=float(rec['drift_ppm']), ref_time_s=stamp)
                # before anything is stored: a code the model refuses must leave no trace
                variance = bearing_variance(code, self.receiver, bit_period_s=self.bit_period_s,
                                            timer_hz=self.timing.timer_hz,
                                            ticks_per_turn=self.timing.ticks_per_turn)
            except ValueError as exc:
                self._drop('beacon_invalid', f'beacon {bid}: {exc}')
                continue
            old = self.beacons.get(bid)
            if old is not None:
                o = old[1]
                same_beacon = o.code == emitter.code and math.dist(
                    (o.x, o.y, o.z), (emitter.x, emitter.y, emitter.z)) <= 1e-3
                if not same_beacon:
                    self._drop('beacon_id_conflict', f'two beacons publish id {bid}; keeping '
                                                     f'the one that started first')
                    if old[0] <= stamp:
                        continue
                if same_beacon and old[0] > stamp:
                    continue     # an older announcement of the beacon already known
            if abs(emitter.bit_period_s - self.bit_period_s) > 1e-3 * self.bit_period_s:
                self.get_logger().warning(f'beacon {bid} bit period {emitter.bit_period_s} s '
                                          f'differs from the decoder bit_period_s '
                                          f'{self.bit_period_s} s', throttle_duration_sec=30.0)
            self.beacons[bid] = (stamp, emitter)
            self.variance[bid] = variance
            changed = True
        if changed:
            self.decoder.set_codes({bid: e.code for bid, (_, e) in self.beacons.items()})

    def _on_ground_truth(self, msg: Odometry) -> None:
        """The simulated robot's true pose and twist (map). NaN/Inf, a non-unit quaternion,
        another frame, a stamp off the clock or older than the last sample: dropped and counted,
        so that one bad message cannot freeze or teleport the simulated world."""
        try:
            p = odometry_to_pose2d(msg)
            tw = msg.twist.twist
            vals = (tw.linear.x, tw.linear.y, tw.angular.z)
            if not all(math.isfinite(v) for v in vals):
                raise LayoutError('ground truth: twist is not finite', 'twist')
        except LayoutError as exc:
            self._drop('ground_truth_malformed', str(exc))
            return
        if msg.header.frame_id not in ('', frames.MAP):
            self._drop('ground_truth_wrong_frame', f'frame_id {msg.header.frame_id!r}, expected '
                                                   f'{frames.MAP!r}')
            return
        if not self._stamp_ok('ground_truth', p.t):
            return
        last = self.pose.last_time
        if last is not None and p.t <= last:
            self._drop('ground_truth_out_of_order', f'stamp {last - p.t:.3f} s before the last')
            return
        try:
            self.pose.add(p.t, p.x, p.y, p.yaw, *vals)
        except ValueError as exc:
            self._drop('ground_truth_malformed', str(exc))

    def _accept_edges(self, msg: PointCloud2) -> tuple[np.ndarray, np.ndarray] | None:
        """Checks of one beams/edges message: (events, ticks as int64) or None (counted). Layout,
        order and values ('edges_malformed': a NaN/Inf or fractional tick fails the codec's
        integer check), frame, stamp, empty, ticks going back ('edges_out_of_order': a duplicated
        or late message) and ticks that do not follow the stamps ('edges_tick_jump')."""
        try:
            ev = unpack(layouts.EDGES, msg)
            if np.any(ev['tick'] >= 2.0 ** 53):    # beyond exact integers in FLOAT64
                raise LayoutError(f'{topics.EDGES}: tick beyond 2^53', 'tick')
            ticks = ev['tick'].astype(np.int64)
            if np.any(np.diff(ticks) < 0):
                raise LayoutError(f'{topics.EDGES}: ticks are not in increasing order', 'tick')
            if np.any(ev['level'] > 1) or np.any(ev['kind'] > 1):
                raise LayoutError(f'{topics.EDGES}: level and kind must be 0 or 1', 'level')
        except LayoutError as exc:
            self._drop('edges_malformed', str(exc))
            return None
        if msg.header.frame_id != frames.TURRET:
            self._drop('edges_wrong_frame', f'frame_id {msg.header.frame_id!r}, expected '
                                            f'{frames.TURRET!r}')
            return None
        stamp = stamp_to_seconds(msg.header.stamp)
        if not self._stamp_ok('edges', stamp):
            return None
        if ev.size == 0:
            self._drop('edges_empty', 'no event')
            return None
        zeros = ticks[ev['kind'] == layouts.EDGE_ZERO_REFERENCE]
        ref_tick = int(zeros[0] if zeros.size else ticks[0])   # the event header.stamp dates
        now = self._clock_s()
        restarted = self._edges_last_rx is None or now - self._edges_last_rx > self.EDGES_RESTART_S
        if not restarted:
            if self._last_edge_tick is not None and ticks[0] < self._last_edge_tick:
                self._drop('edges_out_of_order', f'tick {ticks[0]} goes back before the previous '
                                                 f'message ({self._last_edge_tick})')
                return None
            t_a, tick_a = self._edges_anchor
            lag = (ref_tick - tick_a) / self.timing.timer_hz - (stamp - t_a)
            if abs(lag) > self.EDGES_TICK_TOLERANCE_S:
                self._drop('edges_tick_jump', f'ticks {lag:+.3f} s off the stamps')
                return None
        elif self._last_edge_tick is not None and ticks[0] < self._last_edge_tick:
            self.get_logger().warning(f'{topics.EDGES}: stream restarted (ticks back from '
                                      f'{self._last_edge_tick} to {ticks[0]}): re-anchoring')
            self.counts['edges_stream_restarts'] = self.counts.get('edges_stream_restarts', 0) + 1
            self._origin = None
            self._last_edge_tick = None
            d = self.decoder
            self.decoder = EdgeStreamDecoder(
                {bid: e.code for bid, (_, e) in self.beacons.items()},
                timer_hz=self.timing.timer_hz, ticks_per_turn=self.timing.ticks_per_turn,
                bit_period_s=self.bit_period_s, separation_bits=d.separation / d.bit_ticks,
                tolerance_bits=d.tolerance_bits, max_bad=d.max_bad, min_votes=d.min_votes,
                first_edge_slack_bits=d.first_edge_slack_bits, min_checksums=d.min_checksums)
        self._edges_last_rx = now
        self._edges_anchor = (stamp, ref_tick)
        return ev, ticks

    def _on_edges(self, msg: PointCloud2) -> None:
        accepted = self._accept_edges(msg)
        if accepted is None:
            return
        ev, ticks = accepted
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
        # Angles come from the latest reference and the measured ticks per turn (a slipping
        # motor's turn is not 62 400 ticks, see _turret_angles); only a reference that fits no
        # whole number of measured turns (the stream jumped) re-anchors the decoder.
        self._zero_history.append(z)
        T = self.timing.ticks_per_turn
        if self._origin is None:          # first reference, or the stream restarted
            self.turn_rate.reset()
        if self._origin is None or not self.turn_rate.fits(z):
            if self._origin is not None:
                self.get_logger().warning(f'zero reference at tick {z} is not a whole number of '
                                          f'turns after {self._zero_history[0]}: re-anchoring '
                                          f'the angle', throttle_duration_sec=5.0)
                self._publish_bearings(self.decoder.flush(), None)
                self.decoder = EdgeStreamDecoder(
                    {bid: e.code for bid, (_, e) in self.beacons.items()},
                    timer_hz=self.timing.timer_hz, ticks_per_turn=T,
                    bit_period_s=self.bit_period_s,
                    separation_bits=self.decoder.separation / self.decoder.bit_ticks,
                    tolerance_bits=self.decoder.tolerance_bits, max_bad=self.decoder.max_bad,
                    min_votes=self.decoder.min_votes,
                    first_edge_slack_bits=self.decoder.first_edge_slack_bits,
                    min_checksums=self.decoder.min_checksums)
            self._origin = z
        self.turn_rate.add(z)
        self.turn_rate_hz = self.turn_rate.turn_rate_hz

    # ---------------------------------------------------------------- simulation
    def _check_fault(self, name: str, value):
        """Validated value of a fault-injection / correction parameter; ConfigError naming it."""
        where = f'parameter {self.get_fully_qualified_name()}.{name}'
        if hasattr(value, 'tolist'):
            value = value.tolist()

        def number(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if name == 'occluded_beacons':
            items = list(value) if isinstance(value, (list, tuple)) else None
            if items is None or not all(isinstance(i, int) and not isinstance(i, bool)
                                        for i in items):
                raise ConfigError(f'{where}: expected a list of beacon ids (integers), got '
                                  f'{value!r}')
            return frozenset(items)
        if name == 'reflection_wall':
            items = list(value) if isinstance(value, (list, tuple)) else []
            if len(items) != 4 or not all(number(i) for i in items):
                raise ConfigError(f'{where}: expected 4 finite numbers x1, y1, x2, y2 [m], got '
                                  f'{value!r}')
            x1, y1, x2, y2 = (float(i) for i in items)
            if math.hypot(x2 - x1, y2 - y1) < 1e-6:
                raise ConfigError(f'{where}: the two points of the mirror line must differ')
            return (x1, y1, x2, y2)
        if name == 'turn_rate_correction':
            if not isinstance(value, bool):
                raise ConfigError(f'{where}: expected a bool, got {value!r}')
            return value
        limits = {'reflection_rate': (0.0, 0.5), 'reflection_gain': (1e-3, 1.0)}[name]
        if not number(value) or not limits[0] <= value <= limits[1]:
            raise ConfigError(f'{where}: expected a number in [{limits[0]}, {limits[1]}], got '
                              f'{value!r}')
        return float(value)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time changes of the dynamic fault-injection parameters (all or nothing)."""
        new = {}
        for p in params:
            if p.name in self.fault:
                try:
                    new[p.name] = self._check_fault(p.name, p.value)
                except ConfigError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        if new:
            self.get_logger().info('fault injection: ' + ', '.join(
                f'{k} = {sorted(v) if isinstance(v, frozenset) else v}' for k, v in new.items()))
        self.fault.update(new)
        return SetParametersResult(successful=True)

    def _simulated_emitters(self) -> list[BeaconEmitter]:
        """What the turret can see this revolution: the beacons not occluded, plus mirror
        images of some of them in the reflection wall: same code and clock (a valid identity),
        position mirrored, intensity × reflection_gain, simulated with the same physics. For a
        share r of the detections to be reflections, r / (1 − r) images per visible beacon are
        due per revolution: the fraction accumulates and each whole image goes to a beacon drawn
        at random (glints come and go; the count stays exact). Images carry the id −(id + 1) so
        the capture's ground truth tells them apart."""
        hidden = self.fault['occluded_beacons']
        out = [e for bid, (_, e) in sorted(self.beacons.items()) if bid not in hidden]
        rate = self.fault['reflection_rate']
        if rate <= 0:
            self._reflection_credit = 0.0
        elif out:
            self._reflection_credit += rate / (1.0 - rate) * len(out)
            n = min(int(self._reflection_credit), len(out))
            self._reflection_credit -= n
            x1, y1, x2, y2 = self.fault['reflection_wall']
            L = math.hypot(x2 - x1, y2 - y1)
            nx, ny = -(y2 - y1) / L, (x2 - x1) / L          # unit normal of the mirror line
            for i in self.fault_rng.choice(len(out), size=n, replace=False):
                e = out[int(i)]
                s = 2.0 * ((e.x - x1) * nx + (e.y - y1) * ny)
                out.append(dataclasses.replace(
                    e, beacon_id=-(e.beacon_id + 1), x=e.x - s * nx, y=e.y - s * ny,
                    power_w_sr=e.power_w_sr * self.fault['reflection_gain']))
        return out

    def _turret_angles(self, det: Detection, origin: int) -> Detection:
        """Φ_b and Φ_w (eq. 7, 23) from the detection's ticks, counted from the latest optical-
        switch zero reference with the measured ticks per turn (or the nominal count when
        turn_rate_correction is off): a slipping motor does not bias the bearings."""
        corrected = self.fault['turn_rate_correction']
        mid = det.mid_tick + origin
        return dataclasses.replace(
            det, bearing=self.turn_rate.angle(mid, corrected),
            window=self.turn_rate.span(det.falling_tick - det.rising_tick, corrected))

    def _on_revolution_timer(self) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        tm = self.timing
        Tt = tm.true_ticks_per_turn          # a true turn [ticks] (motor slip: not 62 400)
        # Revolutions that are complete by now.
        done = math.floor((tm.count_at(now) - tm.zero_count) / Tt)
        if done - self._next_rev > self.max_catch_up:
            skip = done - self.max_catch_up - self._next_rev
            self.counts['revolutions_skipped'] += skip
            self._next_rev += skip
        while self._next_rev < done:
            k = self._next_rev
            c0 = tm.revolution_start_count(k)
            t0 = float(tm.time_at(c0))
            t1 = float(tm.time_at(c0 + Tt))
            last = self.pose.last_time
            if last is not None and last < t1 and now - t1 < self.gt_wait_s:
                return      # the pose at the end of the turn is on its way: next poll
            self._next_rev += 1
            if last is None:
                self.drops.count('revolution_without_ground_truth')
                continue
            if t1 - last > self.gt_timeout_s:
                self.drops.count('revolution_ground_truth_stale')
                self.get_logger().warning(f'ground truth is {t1 - last:.2f} s old: not simulating',
                                          throttle_duration_sec=5.0)
                continue
            cap = simulate_counts(self._simulated_emitters(), self.pose, c0, c0 + Tt,
                                  timing=tm, receiver=self.receiver, mount=self.mount,
                                  rng=self.rng)
            self.fault_counts['reflections_injected'] += sum(w.beacon_id < 0
                                                             for w in cap.windows)
            for zt in cap.zero_ticks.tolist():
                self.turn_rate.add(zt)
            self.turn_rate_hz = self.turn_rate.turn_rate_hz
            if self._edges_pub is not None:
                self._publish_capture(cap, t0)
            self._anchor = (t0, c0 - 0.5)    # latched tick n <-> mean count n + 0.5
            z = tm.zero_tick
            dets = self.decoder.feed(zip((cap.ticks - z).tolist(), cap.levels.tolist()),
                                     now_tick=int(math.floor(c0 + Tt)) - z)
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
        if self.turn_rate.started:
            dets = [self._turret_angles(det, origin) for det in dets]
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
            elif det.status == STATUS_COLLISION:     # overlapping beacons
                self.counts['collisions_rejected'] += 1
            elif det.status == STATUS_INVALID:       # one code, bad durations
                self.counts['invalid_rejected'] += 1
            else:
                self.counts['unknown_groups'] += 1
        self.counts['revolutions'] += 1
        self._bearings_pub.publish(pack(layouts.BEARINGS, rec, stamp=seconds_to_stamp(stamp),
                                        frame_id=frames.TURRET))

    def _motor_and_fault_values(self) -> dict:
        """Measured turn rate (optical-switch period) and the fault-injection state."""
        est = self.turn_rate
        out = {'ticks_per_turn_measured': est.ticks_per_turn if est.measured else math.nan,
               'turret_speed_error_measured': est.speed_error,
               'turn_rate_correction': self.fault['turn_rate_correction'],
               'zero_reference_restarts': est.resets}
        if self.source == 'simulate':
            out.update(turret_speed_error_simulated=self.timing.speed_error,
                       occluded_beacons=' '.join(map(str, sorted(self.fault['occluded_beacons']))),
                       reflection_rate=self.fault['reflection_rate'], **self.fault_counts)
        return out

    def _publish_diagnostics(self) -> None:
        seen = sorted(self.seen)
        self.seen = set()
        # A beacon of the map that gave no valid detection this period: out of the turret's
        # range (a large room), hidden, or its code colliding. Named per id.
        unseen = sorted(set(self.beacons) - set(seen))
        level, message = diagnostics.OK, f'{len(seen)} beacons seen' + (
            f'; unseen: {" ".join(map(str, unseen))} (out of range or hidden)' if unseen else '')
        if self.source == 'simulate' and self.pose.last_time is None:
            level, message = diagnostics.WARN, 'no ground truth yet'
        elif self.source == 'edges' and self._origin is None:
            level, message = diagnostics.WARN, 'no zero reference yet'
        elif len(seen) < 3:
            level, message = diagnostics.WARN, (f'only {len(seen)} beacons seen (3 needed); '
                                                f'unseen: {" ".join(map(str, unseen))}')
        values = {'source': self.source, 'turn_rate_hz': self.turn_rate_hz,
                  'beacons_known': len(self.beacons),
                  'beacons_seen': ' '.join(map(str, seen)),
                  'beacons_unseen': ' '.join(map(str, unseen)), **self.counts,
                  **self.drops.as_values(), **self._motor_and_fault_values()}
        slip = values.get('turret_speed_error_measured', math.nan)
        if level == diagnostics.OK and abs(slip) > 1e-3:   # > 0.1 %: the motor slips
            how = 'corrected' if self.fault['turn_rate_correction'] else 'NOT corrected'
            level = diagnostics.WARN
            message = (f'turret speed {100 * slip:+.2f} % off nominal (motor slip: '
                       f'{self.turn_rate.ticks_per_turn:.1f} ticks/turn measured, angles {how}); '
                       f'{message}')
        level, message = self.callback_guard.report(level, message, values)
        status = diagnostics.make_status(f'{self.get_name()}: BeAMS turret', level, message,
                                         values, hardware_id='beams_turret')
        self._diag_pub.publish(diagnostics.make_array(self.get_clock().now().to_msg(), [status]))


def main(args=None) -> None:
    run_node(TurretSensorNode, args)


if __name__ == '__main__':
    main()
