"""Beacon node: one process per BeAMS beacon (Section III-B).

A real beacon is a PIC looping over its OOK code; this node is its description on the ROS graph:
where it is, what it emits and the state of its free-running clock. It publishes one BEACONS
record on ``/beams/beacons`` (latched: a sensor started later still gets it) and a marker on
``/markers``. The turret simulator and the localization read that record; a real installation runs
the same node with the beacon's measured position and code (drift 0).

Start-up refuses, with a ConfigError (the process exits 2): an invalid code (validate_codes), or an
id already used by another beacon. For the latter the node listens on ``/beams/beacons`` for
``startup_check_s`` before publishing; if two start together, the one with the later stamp gives
way (``interfaces_py.beacon_map.claim_key``: the stamp, then phase, x, y, z; the rule every
node's beacon map applies). Only a record describing a possible beacon counts as another beacon:
a message the input gate refuses (``interfaces_py.input_gate``, as every node reading
``/beams/beacons``: malformed, another frame, stamped ahead of the clock, empty, NaN/Inf records)
or a corrupted record (impossible code, power, phase, position: ``interfaces_py.checks``) is
ignored and counted by reason, reported with the beacon's state on ``/diagnostics`` as
``beacons.dropped.<reason>``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import Marker, MarkerArray

from interfaces_py import frames, layouts, qos, topics
from interfaces_py.beacon_map import claim_key
from interfaces_py.checks import beacon_record_problems
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import stamp_to_seconds
from interfaces_py.diagnostics import OK, WARN, make_array, make_status
from interfaces_py.drop_log import DropLog
from interfaces_py.errors import ConfigError
from interfaces_py.input_gate import DropLedger, InputGate
from interfaces_py.params import declare_schema
from interfaces_py.pointcloud import pack
from interfaces_py.runner import run_node

from .codes import CodeWarning, beams_code, code_to_bits, validate_codes
from .parameters import BEACON


class BeaconNode(ContainedNode):
    """Publishes one beacon's emission description (BEACONS layout) and its marker."""

    def __init__(self, **kwargs) -> None:
        super().__init__('beacon_node', **kwargs)
        values = declare_schema(self, BEACON)             # the one table (parameters.py)
        self.beacon_id = values['id']
        position, code, code_index = values['position'], values['code'], values['code_index']
        n_codes, phase, seed = values['n_codes'], values['initial_phase'], values['seed']
        self.bit_period_s = values['bit_period_s']
        self.power = values['power']
        self.drift_ppm = values['clock_drift_ppm']
        self.startup_check_s = values['startup_check_s']

        if len(position) != 3 or not all(math.isfinite(v) for v in position):
            raise ConfigError(f'parameter {self.get_name()}.position must be 3 finite numbers '
                              f'[x, y, z], got {position}')
        self.position = tuple(float(v) for v in position)
        with warnings.catch_warnings(record=True) as caught:   # CodeWarning: logged below
            warnings.simplefilter('always', CodeWarning)
            reasons, code, where = self._check_code(code, code_index, n_codes)
        for w in caught:
            self.get_logger().warning(f'{where}: {w.message}')
        if reasons:
            raise ConfigError(f'{where}: code {code} is unusable: ' + '; '.join(reasons))
        self.code = code
        self.code_bits, self.code_length = code_to_bits(code)
        period = len(code) * self.bit_period_s
        if phase < 0:
            rng = np.random.default_rng(seed if seed >= 0 else None)
            phase = float(rng.uniform(0.0, period))
        elif phase >= period:
            raise ConfigError(f'parameter {self.get_name()}.initial_phase: {phase} s is not in '
                              f'[0, code period {period:.6g} s)')
        self.phase = float(phase)
        self.stamp = self.get_clock().now().to_msg()   # the phase is given at this instant
        self.published = False
        # The /beams/beacons messages ignored, by reason: the input gate every reader of the
        # beacon map applies (a latched record is stamped when its beacon started: only the
        # future is refused), then the content of the records with this beacon's id.
        self.gate = InputGate('beacons', frames=(frames.MAP,),
                              max_future_s=self.MAX_FUTURE_STAMP_S)
        self.drops = DropLedger(('beacons',))
        self.drop_log = DropLog(self, self.drops)

        self._pub = self.create_publisher(PointCloud2, topics.BEACONS, qos.LATCHED)
        self._markers = self.create_publisher(MarkerArray, topics.MARKERS, qos.LATCHED)
        self._diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        self.create_timer(self.DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.create_subscription(PointCloud2, topics.BEACONS, self._on_beacons, qos.LATCHED_SUB)
        if self.startup_check_s > 0:
            self._check_timer = self.create_timer(self.startup_check_s, self._after_check)
        else:
            self._check_timer = None
            self._publish()
        self.get_logger().info(f'beacon {self.beacon_id} at {self.position} code {self.code} '
                               f'(T_b {self.bit_period_s * 1e6:.1f} us, {self.power} W/sr, '
                               f'drift {self.drift_ppm} ppm, phase {self.phase * 1e6:.2f} us)')

    def record(self) -> np.ndarray:
        rec = layouts.BEACONS.empty(1)
        rec['x'], rec['y'], rec['z'] = self.position
        rec['beacon_id'] = self.beacon_id
        rec['code_bits'] = self.code_bits
        rec['code_length'] = self.code_length
        rec['bit_period'] = self.bit_period_s
        rec['power'] = self.power
        rec['phase'] = self.phase
        rec['drift_ppm'] = self.drift_ppm
        return rec

    def _check_code(self, code: str, code_index: int, n_codes: int
                    ) -> tuple[list[str], str, str]:
        """(reasons the code is unusable, the code, the parameter(s) to name): an explicit
        ``code`` alone, or C_i of the n_codes family checked as a family."""
        if code:
            return (validate_codes([code], self.bit_period_s), code,
                    f'parameter {self.get_name()}.code')
        i = code_index or self.beacon_id
        if not 1 <= i <= n_codes:
            raise ConfigError(f'parameter {self.get_name()}.code_index: C_{i} does not exist '
                              f'in a family of n_codes={n_codes} (1..{n_codes}); set '
                              f'code_index or code')
        family = [beams_code(k, n_codes) for k in range(1, n_codes + 1)]
        return (validate_codes(family, self.bit_period_s), family[i - 1],
                f'parameters {self.get_name()}.code_index/n_codes (family C_1..C_{n_codes})')

    def _after_check(self) -> None:
        self._check_timer.cancel()
        self.destroy_timer(self._check_timer)
        self._check_timer = None
        self._publish()

    def _publish(self) -> None:
        self._pub.publish(pack(layouts.BEACONS, self.record(), stamp=self.stamp,
                               frame_id=frames.MAP))
        self._markers.publish(self._marker_array())
        self.published = True

    # A record stamped further ahead of this node's clock than this is not a beacon's start [s].
    MAX_FUTURE_STAMP_S = 0.5
    DIAGNOSTICS_PERIOD_S = 1.0

    def _publish_diagnostics(self) -> None:
        """What this beacon announces and the /beams/beacons messages it ignored, by reason."""
        level, message = (OK, f'beacon {self.beacon_id} announced') if self.published else \
            (WARN, f'beacon {self.beacon_id}: start-up check of its id')
        values = {'beacon_id': self.beacon_id, 'code': self.code, 'published': self.published,
                  **self.drops.as_values()}
        level, message = self.callback_guard.report(level, message, values)
        self._diag.publish(make_array(self.get_clock().now().to_msg(), [make_status(
            f'{self.get_name()}: beacon', level, message, values, hardware_id='beams_beacon')]))

    def _on_beacons(self, msg: PointCloud2) -> None:
        """Watch the beacon map for another beacon using this id. Only a well-formed record (map
        frame, finite values, a stamp not ahead of the clock) can make this beacon give way: a
        malformed or corrupted message is ignored and counted, never a reason to stop."""
        passed = self.drop_log.admit('beacons', self.gate.cloud(
            msg, self.get_clock().now().nanoseconds * 1e-9, layouts.BEACONS))
        if passed is None:
            return
        recs = passed.records
        mine = (msg.header.stamp.sec, msg.header.stamp.nanosec) == \
            (self.stamp.sec, self.stamp.nanosec)
        same_id = recs[recs['beacon_id'] == self.beacon_id]
        # Only a record describing a possible beacon can make this one give way: a corrupted one
        # (impossible code, power, phase, position) is no other beacon.
        problems = beacon_record_problems(same_id)
        for problem in filter(None, problems):
            self.drop_log.drop('beacons', 'invalid_record',
                               f'a record with id {self.beacon_id}: {problem}')
        for rec in same_id[[p is None for p in problems]]:
            same = mine and np.isclose(rec['phase'], self.phase, rtol=0, atol=1e-15) and \
                (float(rec['x']), float(rec['y']), float(rec['z'])) == self.position
            if same:
                continue   # our own latched sample
            other = (f'beacon id {self.beacon_id} is already used by another beacon at '
                     f'({rec["x"]:.3f}, {rec["y"]:.3f}, {rec["z"]:.3f})')
            if not self.published:
                raise ConfigError(f'parameter {self.get_name()}.id: {other}; refusing to start')
            theirs = stamp_to_seconds(msg.header.stamp)
            ours = stamp_to_seconds(self.stamp)
            # the one rule of a contested id, every node's (interfaces_py.beacon_map)
            if claim_key(theirs, rec['phase'], rec['x'], rec['y'], rec['z']) < \
                    claim_key(ours, self.phase, *self.position):
                raise ConfigError(f'parameter {self.get_name()}.id: {other} (started first); '
                                  f'refusing to run')
            self.get_logger().error(f'{other}, which started after this one and will stop',
                                    throttle_duration_sec=5.0)

    def _marker_array(self) -> MarkerArray:
        x, y, z = self.position
        body = Marker()
        body.header.frame_id = frames.MAP
        body.header.stamp = self.stamp
        body.ns = 'beams_beacons'
        body.id = int(self.beacon_id)
        body.type = Marker.CYLINDER
        body.action = Marker.ADD
        body.pose.position.x, body.pose.position.y, body.pose.position.z = x, y, z / 2.0
        body.pose.orientation.w = 1.0
        body.scale.x = body.scale.y = 0.08
        body.scale.z = max(z, 0.02)
        body.color.r, body.color.g, body.color.b, body.color.a = 0.9, 0.2, 0.1, 1.0
        label = Marker()
        label.header = body.header
        label.ns = 'beams_beacons_labels'
        label.id = int(self.beacon_id)
        label.type = Marker.TEXT_VIEW_FACING
        label.action = Marker.ADD
        label.pose.position.x, label.pose.position.y, label.pose.position.z = x, y, z + 0.1
        label.pose.orientation.w = 1.0
        label.scale.z = 0.08
        label.color.r = label.color.g = label.color.b = label.color.a = 1.0
        label.text = f'B{self.beacon_id} {self.code}'
        return MarkerArray(markers=[body, label])


def main(args=None) -> None:
    run_node(BeaconNode, args)


if __name__ == '__main__':
    main()
