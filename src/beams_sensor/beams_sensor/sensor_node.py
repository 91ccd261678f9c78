"""Turret sensor node: BeAMS bearings from the simulated turret or from a real capture stream.

``source: simulate`` — on every ground-truth sample (``ground_truth/odom``: pose and twist, in
map) it simulates the capture stream of the turret (62 400 ticks at 625 kHz = 99.84 ms a turn) up
to that sample (:mod:`beams_sensor.simulation`) from the beacons on ``/beams/beacons``, turns it
into the EDGES records a real driver publishes (optionally published on ``beams/edges``:
``publish_edges``), and decodes those records — the real-driver path
(:mod:`beams_sensor.bearings`).
``source: edges`` — it decodes ``beams/edges`` from a real turret driver (codes from
``/beams/beacons``); nothing is simulated.

Detections go out on ``beams/bearings`` as soon as their window has closed (BEARINGS layout,
frame beams_turret, a batch of the detections of one revolution that closed since the last
message: header.stamp = start of their revolution, per-detection ``time`` = instant of the
window centre relative to it, variance from :mod:`beams_sensor.variance`). Diagnostics on ``/diagnostics``.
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

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import PointCloud2

from beams_beacons.codes import bits_to_code
from interfaces_py import diagnostics, frames, layouts, qos, scenario_binding, topics
from interfaces_py.beacon_map import BeaconMap
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import odometry_to_pose2d, seconds_to_stamp, stamp_to_seconds
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.drop_log import DropLog
from interfaces_py.input_gate import DropLedger, InputGate
from interfaces_py.params import declare_schema, yield_to_scenario
from interfaces_py.pose_history import TwistPoseHistory
from interfaces_py.scenario import load_scenario_param
from interfaces_py.pointcloud import pack_bytes
from interfaces_py.runner import run_node

from .bearings import BearingBatch
from .parameters import (FAULT_PARAMETERS, TURRET_SENSOR, TURRET_SIMULATOR, bearings_decoder,
                         fault_value, receiver_model, turret_faults, turret_mount, turret_timing)
from .simulation import TurretSimulator
from .turret import BeaconEmitter
from .variance import bearing_variance


def _ground_truth(msg):
    """(Pose2D, (vx, vy, wz)) of a ground-truth Odometry (LayoutError on NaN/Inf, a position out
    of range, a non-unit quaternion, a non-finite twist)."""
    p = odometry_to_pose2d(msg)
    tw = msg.twist.twist
    vals = (tw.linear.x, tw.linear.y, tw.angular.z)
    if not all(math.isfinite(v) for v in vals):
        raise LayoutError('ground truth: twist is not finite', 'twist')
    return p, vals


def _edge_values(ev: np.ndarray) -> None:
    """What the EDGES layout alone does not say (LayoutError, counted 'malformed'): exact integer
    ticks (below 2^53 in FLOAT64), in increasing order; level 0/1, kind 0, 1 or 2."""
    if np.any(ev['tick'] >= 2.0 ** 53):
        raise LayoutError(f'{topics.EDGES}: tick beyond 2^53', 'tick')
    if np.any(np.diff(ev['tick'].astype(np.int64)) < 0):
        raise LayoutError(f'{topics.EDGES}: ticks are not in increasing order', 'tick')
    if np.any(ev['level'] > 1) or np.any(ev['kind'] > layouts.EDGE_END_OF_BATCH):
        raise LayoutError(f'{topics.EDGES}: level must be 0 or 1 and kind 0, 1 or 2', 'level')


class TurretSensorNode(ContainedNode):
    """BeAMS turret: physics (or a real capture stream) + decoder -> bearings.

    ``TurretSimulatorNode`` (the ``turret_simulator`` executable) is the physics half alone: it
    publishes the capture stream on ``beams/edges`` and decodes nothing, for a turret sensor node
    with ``source: edges`` — the path of a real driver — to decode."""

    NODE_NAME = 'turret_sensor_node'
    DECODES = True                # False: the simulator alone (edges out, no bearings)

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        # The one table of each node (parameters.py); the simulator declares no decoder
        # parameter (a params file setting one for it is refused as unknown): theirs are the
        # defaults, unused.
        values = TURRET_SENSOR.defaults() if not self.DECODES else {}
        values.update(declare_schema(self, TURRET_SENSOR if self.DECODES else TURRET_SIMULATOR))
        self.source = values['source']
        self.publish_edges = values['publish_edges'] if self.DECODES else True
        seed = values['seed']
        self.gt_timeout_s = values['ground_truth_timeout_s']
        self.max_catch_up = values['max_catch_up_revolutions']
        diag_period = values['diagnostics_period_s']
        self.gt_wait_s = values['ground_truth_wait_s']
        if values['scenario_file']:
            sc = load_scenario_param(self, values['scenario_file'])
            values.update(yield_to_scenario(
                self, scenario_binding.turret_sensor(sc, self.get_namespace()),
                {k: values[k] for k in ('mount_x', 'mount_y', 'mount_z', 'bit_period_s')}))
        self.mount = turret_mount(values)
        self.bit_period_s = values['bit_period_s']
        timer_hz, ticks_per_turn = values['timer_hz'], values['ticks_per_turn']
        self.receiver = rx = receiver_model(values)
        # Fault injection (simulation only; the dynamic ones can be changed at run time with
        # set_parameters) and the turn-rate correction (both sources).
        self.fault = {name: self._check_fault(name, values[name]) for name in FAULT_PARAMETERS}

        rng = np.random.default_rng(seed if seed >= 0 else None)
        # Faults draw from their own stream so that switching one on leaves the physics' noise.
        fault_rng = np.random.default_rng(seed + 1 if seed >= 0 else None)
        zero_tick = int(rng.integers(0, ticks_per_turn))   # timer value at the first switch
        self.t_start = self.get_clock().now().nanoseconds * 1e-9
        self.timing = turret_timing(values, t0_s=self.t_start, zero_tick=zero_tick)
        # The one path from edges to bearings (a real driver's stream or the simulator's).
        self.bearings = bearings_decoder(values) if self.DECODES else None
        self.simulator = TurretSimulator(self.timing, rx, self.mount, rng, fault_rng,
                                         faults=self._faults(), max_catch_up=self.max_catch_up,
                                         ground_truth_wait_s=self.gt_wait_s,
                                         ground_truth_timeout_s=self.gt_timeout_s) \
            if self.source == 'simulate' else None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.beacon_map = BeaconMap()           # the one rule every node applies
        self.beacons: dict[int, tuple[float, BeaconEmitter]] = {}   # id -> (stamp, emitter)
        self._in_view: set[int] = set()      # beacons whose window was simulated (simulator)
        self.pose = TwistPoseHistory(max_age_s=2.0)
        # Dropped inputs by input and reason ('<input>.dropped.<reason>' in diagnostics); the
        # one input gate of each input (interfaces_py.input_gate): decode, frame, stamp window
        # (a latched beacon record is stamped when its beacon started: only the future is
        # refused), empty, NaN/Inf records, order.
        self.drops = DropLedger(('beacons', 'edges', 'ground_truth'))
        self.drop_log = DropLog(self, self.drops)      # counted, logged (throttled)
        window = dict(max_future_s=self.MAX_FUTURE_STAMP_S, max_age_s=self.MAX_STAMP_AGE_S)
        self.gates = {
            'beacons': InputGate('beacons', frames=(frames.MAP,),
                                 max_future_s=self.MAX_FUTURE_STAMP_S),
            'edges': InputGate('edges', frames=(frames.TURRET,), **window),
            'ground_truth': InputGate('ground_truth', frames=('', frames.MAP),
                                      order='increasing', **window),
        }

        self.create_subscription(PointCloud2, topics.BEACONS, self._on_beacons, qos.LATCHED_SUB)
        self._bearings_pub = self.create_publisher(PointCloud2, topics.BEARINGS, qos.SENSOR_PUB) \
            if self.DECODES else None
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        if self.source == 'simulate':
            self.create_subscription(Odometry, topics.GROUND_TRUTH, self._on_ground_truth,
                                     qos.RELIABLE)
            self._edges_pub = (self.create_publisher(PointCloud2, topics.EDGES, qos.SENSOR_PUB)
                               if self.publish_edges else None)
            # Simulated on each ground-truth sample (as far as it covers), and polled at 50 Hz
            # for a ground truth that lags (then extrapolated after ground_truth_wait_s).
            self.create_timer(min(self.timing.turn_period_s, 0.02), self._simulate)
        else:
            if self.publish_edges:
                raise ConfigError(f'parameter {self.get_name()}.publish_edges: only meaningful '
                                  f'with source: simulate')
            self._edges_pub = None
            self.create_subscription(PointCloud2, topics.EDGES, self._on_edges, qos.SENSOR_SUB)
        self.create_timer(diag_period, self._publish_diagnostics)
        what = self.source if self.DECODES else 'simulator: capture stream on beams/edges'
        self.get_logger().info(f'BeAMS turret ({what}), mount {self.mount} m, '
                               f'{ticks_per_turn} ticks/turn at {timer_hz:.0f} Hz')

    # ---------------------------------------------------------------- inputs
    # Plausibility limits of the input checks (a message's stamp against this node's clock) [s].
    MAX_FUTURE_STAMP_S = 0.5
    MAX_STAMP_AGE_S = 5.0
    def _clock_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_beacons(self, msg: PointCloud2) -> None:
        """Beacon records (latched). Their stamp is the instant the emission phase refers to, so
        an old stamp is normal; a stamp ahead of the clock, another frame, NaN/Inf or an
        impossible code is dropped. Two beacons claiming one id: the one that started first
        stays (beacon_node's rule); the same beacon re-announced later (a restart) replaces it."""
        passed = self.drop_log.admit('beacons', self.gates['beacons'].cloud(
            msg, self._clock_s(), layouts.BEACONS))
        if passed is None:
            return
        recs, stamp = passed.records, passed.stamp

        def emitter(b) -> BeaconEmitter:
            return BeaconEmitter(b.beacon_id, b.x, b.y, b.z,
                                 bits_to_code(b.code_bits, b.code_length),
                                 bit_period_s=b.bit_period, power_w_sr=b.power, phase_s=b.phase,
                                 drift_ppm=b.drift_ppm, ref_time_s=b.stamp)

        built: dict = {}      # MappedBeacon -> its emitter, each accepted record built once

        def accept(b) -> str | None:
            # before anything is stored: a code the model refuses must leave no trace
            try:
                e = emitter(b)
                bearing_variance(e.code, self.receiver, bit_period_s=self.bit_period_s,
                                 timer_hz=self.timing.timer_hz,
                                 ticks_per_turn=self.timing.ticks_per_turn)
            except ValueError as exc:
                return str(exc)
            built[b] = e
            return None

        update = self.beacon_map.update(recs, stamp, accept)
        for reason, bid, detail in update.refused:
            self.drop_log.drop('beacons', 'invalid_record' if reason == 'invalid'
                               else 'conflicting_beacon_id', f'beacon {bid}: {detail}')
        for bid in update.changed:
            e = built[self.beacon_map.beacons[bid]]     # the record the map kept
            if abs(e.bit_period_s - self.bit_period_s) > 1e-3 * self.bit_period_s:
                self.get_logger().warning(f'beacon {bid} bit period {e.bit_period_s} s '
                                          f'differs from the decoder bit_period_s '
                                          f'{self.bit_period_s} s', throttle_duration_sec=30.0)
            self.beacons[bid] = (e.ref_time_s, e)
        changed = bool(update.changed)
        if changed:
            if self.bearings is not None:
                self.bearings.set_codes({bid: e.code for bid, (_, e) in self.beacons.items()})
            if self.simulator is not None:
                self.simulator.emitters = {bid: e for bid, (_, e) in self.beacons.items()}

    def _on_ground_truth(self, msg: Odometry) -> None:
        """The simulated robot's true pose and twist (map). NaN/Inf, a non-unit quaternion,
        another frame, a stamp off the clock or older than the last sample: dropped and counted,
        so that one bad message cannot freeze or teleport the simulated world."""
        passed = self.drop_log.admit('ground_truth', self.gates['ground_truth'].pose(
            msg, self._clock_s(), _ground_truth))
        if passed is None:
            return
        p, vals = passed.value
        try:
            self.pose.add(p.t, (p.x, p.y, p.yaw), vals)
        except ValueError as exc:
            self.drop_log.drop('ground_truth', 'malformed', str(exc))
            return
        self._simulate()

    def _accept_edges(self, msg: PointCloud2) -> tuple[np.ndarray, np.ndarray] | None:
        """Checks of one beams/edges message: (events, ticks as int64) or None (counted under
        'edges.dropped.<reason>'). The input gate: layout, order and values ('malformed': a
        NaN/Inf or fractional tick fails the codec's integer check), frame, stamp, empty; then
        the decoder's stream gate: ticks going back ('out_of_order': a duplicated or late
        message) and ticks that do not follow the stamps ('tick_jump')."""
        passed = self.drop_log.admit('edges', self.gates['edges'].cloud(
            msg, self._clock_s(), layouts.EDGES, validate=_edge_values))
        if passed is None:
            return None
        ev, stamp = passed.records, passed.stamp
        ticks = ev['tick'].astype(np.int64)
        restarts = self.bearings.counts['edges_stream_restarts']
        reason = self.bearings.accept(ticks, ev['kind'], stamp, self._clock_s())
        if reason is not None:
            self.drop_log.drop('edges', reason,
                               f'ticks from {ticks[0]} do not follow the stream')
            return None
        if self.bearings.counts['edges_stream_restarts'] > restarts:
            self.get_logger().warning(f'{topics.EDGES}: stream restarted (ticks went back to '
                                      f'{ticks[0]}): re-anchoring')
        return ev, ticks

    def _on_edges(self, msg: PointCloud2) -> None:
        accepted = self._accept_edges(msg)
        if accepted is None:
            return
        for batch in self.bearings.feed(accepted[0], stamp_to_seconds(msg.header.stamp)):
            self._publish(batch)

    # ---------------------------------------------------------------- simulation
    def _check_fault(self, name: str, value):
        """Validated value of a fault-injection / correction parameter; ConfigError naming it."""
        try:
            return fault_value(name, value)
        except ValueError as exc:
            raise ConfigError(f'parameter {self.get_fully_qualified_name()}.{name}: {exc}') \
                from exc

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
        if self.bearings is not None:
            self.bearings.turn_rate_correction = self.fault['turn_rate_correction']
        if self.simulator is not None:
            self.simulator.faults = self._faults()
        return SetParametersResult(successful=True)

    def _faults(self) -> TurretFaults:
        return turret_faults(self.fault)

    def _simulate(self) -> None:
        """The capture stream up to what the ground truth covers (``TurretSimulator.step``),
        published as a real driver would (``publish_edges``) and decoded from it: every
        detection goes out as soon as its window has closed."""
        for chunk in self.simulator.step(self._clock_s(), self.pose):
            events, stamp, end_tick = self.simulator.edges_message(chunk)
            if self._edges_pub is not None:
                self._edges_pub.publish(pack_bytes(layouts.EDGES, events,
                                                   stamp=seconds_to_stamp(stamp),
                                                   frame_id=frames.TURRET))
            if self.bearings is not None:
                for batch in self.bearings.feed(events, stamp, until_tick=end_tick):
                    self._publish(batch)
            self._in_view.update(w.beacon_id for w in chunk.capture.windows if w.beacon_id >= 0)

    # ---------------------------------------------------------------- outputs
    @property
    def counts(self) -> dict[str, int]:
        """Decoder counters (revolutions, detections by status) and the simulator's skips."""
        out = dict(self.bearings.counts) if self.bearings is not None else {}
        if self.simulator is not None:
            out['revolutions_skipped'] = self.simulator.counts['revolutions_skipped']
            # captures simulated past the latest ground truth (it came > ground_truth_wait_s
            # late: a loaded machine): their bearings rest on an extrapolated pose
            out['chunks_extrapolated'] = self.simulator.counts['chunks_extrapolated']
        return out

    @property
    def decoder(self):
        """The edge decoder in use (``decoder.EdgeStreamDecoder``)."""
        return self.bearings.decoder

    def _drop_values(self) -> dict:
        """Dropped inputs by input and reason ('<input>.dropped.<reason>'): the input gates,
        the decoder's stream gate (edges), and the simulated revolutions lost for want of
        ground truth ('revolutions.dropped.without_ground_truth' / '.ground_truth_stale')."""
        drops = DropLedger()
        for source, counter in self.drops.items():
            drops.setdefault(source, diagnostics.DropCounter()).by_reason.update(
                counter.by_reason)
        if self.bearings is not None:
            for reason, n in self.bearings.drops.items():
                drops.count('edges', reason, n)
        if self.simulator is not None:
            c = self.simulator.counts
            for reason in ('without_ground_truth', 'ground_truth_stale'):
                if c[f'revolution_{reason}']:
                    drops.count('revolutions', reason, c[f'revolution_{reason}'])
        return drops.as_values()

    def _publish(self, batch: BearingBatch) -> None:
        if len(batch.records) == 0:
            return
        self._bearings_pub.publish(pack_bytes(layouts.BEARINGS, batch.records,
                                              stamp=seconds_to_stamp(batch.stamp),
                                              frame_id=frames.TURRET))

    def _motor_and_fault_values(self) -> dict:
        """Measured turn rate (optical-switch period) and the fault-injection state."""
        out = {}
        if self.bearings is not None:
            est = self.bearings.turn_rate
            out = {'ticks_per_turn_measured': est.ticks_per_turn if est.measured else math.nan,
                   'turret_speed_error_measured': est.speed_error,
                   'turn_rate_correction': self.fault['turn_rate_correction'],
                   'zero_reference_restarts': est.resets}
        if self.source == 'simulate':
            out.update(turret_speed_error_simulated=self.timing.speed_error,
                       occluded_beacons=' '.join(map(str, sorted(self.fault['occluded_beacons']))),
                       reflection_rate=self.fault['reflection_rate'],
                       reflections_injected=self.simulator.counts['reflections_injected'])
        return out

    def _publish_diagnostics(self) -> None:
        if self.bearings is not None:
            seen, what = self.bearings.take_seen(), 'seen'
        else:                 # the simulator: the beacons whose window it simulated
            seen, what = sorted(self._in_view), 'in view'
        self._in_view = set()
        # A beacon of the map that gave no valid detection this period: out of the turret's
        # range (a large room), hidden, or its code colliding. Named per id.
        unseen = sorted(set(self.beacons) - set(seen))
        level, message = diagnostics.OK, f'{len(seen)} beacons {what}' + (
            f'; {"unseen" if self.DECODES else "out of view"}: {" ".join(map(str, unseen))} '
            f'(out of range or hidden)' if unseen else '')
        if self.source == 'simulate' and not self.pose:
            level, message = diagnostics.WARN, 'no ground truth yet'
        elif self.source == 'edges' and self.bearings.origin is None:
            level, message = diagnostics.WARN, 'no zero reference yet'
        elif len(seen) < 3:
            level, message = diagnostics.WARN, (f'only {len(seen)} beacons {what} (3 needed); '
                                                f'unseen: {" ".join(map(str, unseen))}')
        values = {'source': self.source if self.DECODES else 'simulator',
                  'beacons_known': len(self.beacons),
                  f'beacons_{what.replace(" ", "_")}': ' '.join(map(str, seen)),
                  'beacons_unseen': ' '.join(map(str, unseen)), **self.counts,
                  **self._drop_values(), **self._motor_and_fault_values()}
        if self.bearings is not None:
            values['turn_rate_hz'] = self.bearings.turn_rate.turn_rate_hz
        slip = values.get('turret_speed_error_measured', math.nan)
        if level == diagnostics.OK and abs(slip) > 1e-3:   # > 0.1 %: the motor slips
            how = 'corrected' if self.fault['turn_rate_correction'] else 'NOT corrected'
            level = diagnostics.WARN
            message = (f'turret speed {100 * slip:+.2f} % off nominal (motor slip: '
                       f'{self.bearings.turn_rate.ticks_per_turn:.1f} ticks/turn measured, '
                       f'angles {how}); '
                       f'{message}')
        level, message = self.callback_guard.report(level, message, values)
        title = 'BeAMS turret' if self.DECODES else 'BeAMS turret simulator'
        status = diagnostics.make_status(f'{self.get_name()}: {title}', level, message,
                                         values, hardware_id='beams_turret')
        self._diag_pub.publish(diagnostics.make_array(self.get_clock().now().to_msg(), [status]))


def main(args=None) -> None:
    run_node(TurretSensorNode, args)


if __name__ == '__main__':
    main()
