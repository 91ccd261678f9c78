"""Receivers node: a basic locating cell of IR-LPS ceiling receivers, simulated from the true pose.

Single robot (``robot_namespaces`` empty, the default): subscribes ``ground_truth/odom``
(nav_msgs/Odometry, reliable, relative: the node's namespace applies) and publishes, at ``rate_hz``
and only when a new pose arrived, one ``irlps/dpoa`` batch (PointCloud2, layout ``layouts.DPOA``):
one record per receiver pair (i vs main) with the noisy DPOA drawn from eq. (14) at the emitter's
position, the range difference, SNR_eff and the variances. Only receivers above the SNR threshold
appear; the main receiver is the best signal, or ``main_receiver_id`` wherever it is above
threshold (the paper's Section VII uses the centre RP5).

Several robots (``robot_namespaces: [/robot1, /robot2, ...]``, the node in the root namespace as
shared infrastructure): the emitters share the 4 MHz carrier, so the cell measures one robot per
time slot (:mod:`irlps_receivers.slots`). The node subscribes ``<ns>/ground_truth/odom`` of every
robot and, for each slot, publishes the slot's robot's batch on ``<ns>/irlps/dpoa`` with
header.stamp = slot start and ``time`` = readout instant - slot start (the readout is at the end of
the slot, after the F4 settled on this emitter; the F4 chain carries the previous robot's DPOAs
into the slot and the robot's own motion lag, Section V-B). Per robot the DPOA rate is
(slots of the robot per cycle) / (slots per cycle x slot_s). The plan comes from ``slot_s`` and
``slot_order`` (default: ``robot_namespaces``), or from the scenario's ``irlps_slots``.

``scenario_file`` (optional): the receivers (positions, ids), each robot's emitter offset and the
slot plan are taken from the scenario (``interfaces_py.scenario_binding.receivers``); parameter-file
values yield to it, and the CI grid covers the scenario's table.

The CI grid is published once on ``/irlps/coverage`` (OccupancyGrid, latched, cell value = CI,
-1 = excluded wall band) and the receivers/coverage as markers on ``/markers``; ``/diagnostics``
reports the CI at each robot, the main receiver, the planned and measured rates, the slot plan and
the malformed inputs dropped. All physics lives in the pure modules (``cell``, ``coverage``,
``slots``).
"""

from __future__ import annotations

import math
import re
import time
from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from interfaces_py import layouts, qos, scenario_binding, topics
from interfaces_py.checks import MAX_COORDINATE_M
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import odometry_to_pose2d
from interfaces_py.diagnostics import OK, WARN, DropCounter, make_array, make_status
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.drop_log import DropLog
from interfaces_py.input_gate import DropLedger, InputGate
from interfaces_py.params import declare_schema, yield_to_scenario
from interfaces_py.pose_history import PoseHistory
from interfaces_py.pointcloud import pack_bytes
from interfaces_py.runner import run_node
from interfaces_py.scenario import load_scenario_param

from .cell import ReceiverCell
from .coverage import coverage_map
from .measurement import MEASURED, MISSED, NO_PAIR, SingleEmitterCell, SlottedCell, \
    emitter_position
from .hardware import load_hardware
from .parameters import RECEIVERS, cell_layout, hardware_path
from .slots import SlotPlan, settle_residual

NODE_NAME = 'irlps_receivers'
_NS_RE = re.compile(r'^(/[A-Za-z][A-Za-z0-9_]*)+$')
# Largest share of the previous robot's DPOA jump allowed at the readout (F4 not settled).
MAX_SETTLE_RESIDUAL = 1e-3
# A true pose stamped further ahead of the clock is dropped: accepted, it would make every later
# one 'out_of_order' [s].
MAX_FUTURE_STAMP_S = 0.5


def _ground_truth(msg):
    """(Pose2D, z) of a ground-truth Odometry; LayoutError as ``odometry_to_pose2d``, and on a
    non-finite or out-of-range height (the emitter height is squared in every range)."""
    pose = odometry_to_pose2d(msg)
    z = msg.pose.pose.position.z
    if not math.isfinite(z):
        raise LayoutError(f'ground truth: z is not finite ({z})', 'z')
    if abs(z) > MAX_COORDINATE_M:
        raise LayoutError(f'ground truth: z {z:g} beyond ±{MAX_COORDINATE_M:g} m',
                          'pose.pose.position.z')
    return pose, z


def _topic(ns: str, name: str) -> str:
    """``name`` in namespace ``ns`` ('' = relative, the node's own namespace)."""
    return name if not ns else ns.rstrip('/') + '/' + name


class _Robot:
    """One robot the cell serves: its emitter mounting, pose input, DPOA output and counters."""

    def __init__(self, namespace: str, offset: np.ndarray, history_s: float) -> None:
        self.namespace = namespace                 # '' in single-robot mode (relative topics)
        self.offset = offset                       # emitter on base_link x, y, z [m]
        # The ground_truth input's drops, by reason (diagnostics 'ground_truth.dropped.<reason>'
        # in this robot's status); the ledger's input is named with the robot's namespace so
        # that the log line of a drop says whose pose it was.
        self.input_name = _topic(namespace, 'ground_truth')
        self.ledger = DropLedger((self.input_name,))
        self.drop_log = None                       # DropLog, set by the node (needs its logger)
        self.gate: InputGate | None = None
        self.track = PoseHistory(history_s, angle=None)   # the emitter's (x, y, z)
        self.latest = None                         # (stamp msg, t [s], emitter (3,))
        self.arrival: float | None = None          # node-clock time of the last accepted pose
        self.used = True                           # single mode: latest pose already measured
        self.last_state = None
        self.publish_times: deque[float] = deque()
        self.batches = 0
        self.missed = DropCounter()                # slots of this robot without a usable pose
        self.no_pair = 0                           # readouts with < 2 receivers above threshold
        self.pub = None

    @property
    def label(self) -> str:
        return self.namespace or 'robot'

    @property
    def drops(self) -> DropCounter:
        """The ground_truth input's drops by reason."""
        return self.ledger[self.input_name]

    def publish_rate_hz(self, window_s: float = 5.0) -> float:
        now = time.monotonic()
        times = self.publish_times
        while times and now - times[0] > window_s:
            times.popleft()
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 \
            and times[-1] > times[0] else 0.0


class ReceiversNode(ContainedNode):
    """The IR-LPS cell: true poses in; DPOA batches, coverage grid, markers, diagnostics out."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        where = f'parameter {self.get_fully_qualified_name()}'
        values = declare_schema(self, RECEIVERS)          # the one table (parameters.py)
        self.rate_hz = values['rate_hz']
        self.pose_wait_s = values['pose_wait_s']
        self.frame_id = values['frame_id']
        self.pose_timeout_s = values['pose_timeout_s']
        self.apply_lag = values['apply_f4_lag']
        self.blackout = values['blackout']
        self.blacked_out = 0
        seed, diag_period = values['seed'], values['diagnostics_period_s']
        grid, margin, wall = (values['coverage_grid_m'], values['coverage_margin_m'],
                              values['wall_margin_m'])
        offset = values['emitter_offset_m']

        path = hardware_path(values)
        self.hw = load_hardware(path)
        self.hardware_path = path
        namespaces = self._namespaces(where + '.robot_namespaces', values['robot_namespaces'])
        sc = load_scenario_param(self, values['scenario_file']) if values['scenario_file'] \
            else None
        if sc is not None:
            binding = scenario_binding.receivers(sc, self.get_namespace(), namespaces)
            if not binding.applies:
                raise ConfigError(f'{where}.scenario_file: {binding.reason}: this site has no '
                                  f'IR-LPS cell to simulate (the orchestrator does not start '
                                  f'the receivers node for it)')
            values.update(yield_to_scenario(self, binding, {
                k: values[k] for k in ('receiver_positions_m', 'receiver_ids',
                                       'emitter_offset_m', 'slot_s', 'slot_order')}))
        receivers = np.asarray(values['receiver_positions_m'], dtype=float).reshape(-1, 3)

        # Each robot's emitter offset: its scenario section, else emitter_offset_m.
        def emitter_of(ns: str) -> np.ndarray:
            if sc is None:
                return np.asarray(offset, dtype=float)
            e = sc.robot(ns or self.get_namespace()).emitter_offset
            return np.array([e.x, e.y, e.z])

        offsets = {ns: emitter_of(ns) for ns in (namespaces or [''])}   # each robot known?
        self.plan: SlotPlan | None = None
        if namespaces:
            self.plan = self._slot_plan(where, sc, namespaces, values['slot_s'],
                                        values['slot_order'], values['slot_guard_s'])
        elif sc is not None and sc.irlps_slots is not None:
            self.get_logger().warn(f'{sc.path} has an IR-LPS slot plan but robot_namespaces is '
                                   f'empty: serving one robot in {self.get_namespace()}')
        history_s = 2.0 + (self.plan.cycle_s if self.plan else 0.0)
        self.robots: dict[str, _Robot] = {
            ns: _Robot(ns, off, history_s) for ns, off in offsets.items()}
        for rb in self.robots.values():
            if np.any(receivers[:, 2] <= rb.offset[2]):
                raise ConfigError(f'{where}.emitter_offset_m: the emitter of {rb.label} '
                                  f'({rb.offset[2]} m) must be below every receiver')
        layout = cell_layout(values, self.get_fully_qualified_name())
        main_index = layout.main_index
        self.cell = ReceiverCell(self.hw, layout.receivers, main_receiver=main_index)
        self.receiver_ids = np.asarray(layout.ids, dtype=np.uint32)
        self.rng = np.random.default_rng(None if seed < 0 else seed)
        self.batches = 0
        self.pub_dpoa = None
        self.slotted: SlottedCell | None = None

        self.pub_cov = self.create_publisher(OccupancyGrid, topics.COVERAGE, qos.LATCHED)
        self.pub_markers = self.create_publisher(MarkerArray, topics.MARKERS, qos.LATCHED)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        for rb in self.robots.values():
            rb.drop_log = DropLog(self, rb.ledger)       # counted, logged (throttled)
            rb.pub = self.create_publisher(PointCloud2, _topic(rb.namespace, topics.DPOA),
                                           qos.SENSOR_PUB)
            # the one input gate (interfaces_py.input_gate): no age limit (a true pose is not
            # fused, only interpolated), an equal stamp passes
            rb.gate = InputGate('ground_truth', frames=('', self.frame_id),
                                max_future_s=MAX_FUTURE_STAMP_S, order='non_decreasing')
            self.create_subscription(Odometry, _topic(rb.namespace, topics.GROUND_TRUTH),
                                     lambda m, rb=rb: self._on_pose(rb, m), qos.RELIABLE)
        self.single: SingleEmitterCell | None = None
        if self.plan is None:
            only = self.robots['']
            self.drops = only.drops     # single mode: the robot's ground_truth drops, by reason
            self.single = SingleEmitterCell(self.cell, self.receiver_ids, self.rng,
                                            f4_lag=self.apply_lag)
            self.pub_dpoa = only.pub
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
        else:
            self.drops = DropCounter()  # several robots: each counts its own (rb.drops)
            self.slotted = SlottedCell(self.cell, self.receiver_ids, self.rng, self.plan,
                                       pose_timeout_s=self.pose_timeout_s,
                                       pose_wait_s=self.pose_wait_s, history_s=history_s,
                                       f4_lag=self.apply_lag)
            for ns, rb in self.robots.items():
                rb.track = self.slotted.tracks[ns]
            # The readouts are driven by the poses (a slot is measured as soon as a pose after
            # its readout instant arrived); this timer only gives up slots whose pose is late.
            self.create_timer(min(self.plan.slot_s, 0.05), self._on_slot_timer)

        first = next(iter(self.robots.values()))
        heights = {float(rb.offset[2]) for rb in self.robots.values()}
        # The CI grid covers where the robot drives: the scenario's table, else the receivers.
        if sc is not None:
            x0, x1, y0, y1 = sc.table
        else:
            (x0, y0, _), (x1, y1, _) = receivers.min(axis=0), receivers.max(axis=0)
        self.coverage = coverage_map(self.hw, receivers, emitter_height_m=float(first.offset[2]),
                                     grid_m=grid, wall_margin_m=wall, main_receiver=main_index,
                                     region=(x0 - margin, x1 + margin, y0 - margin, y1 + margin))
        self._publish_coverage()
        self.create_timer(diag_period, self._on_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f'{receivers.shape[0]} receivers, hardware {path}, threshold '
            f'{self.hw.snr_threshold_db:g} dB, CI areas '
            + ', '.join(f'{k}: {a:.2f} m2' for k, a in self.coverage.area_by_ci_m2().items())
            + (f' (emitter at {first.offset[2]:g} m)' if len(heights) > 1 else ''))
        if self.plan is not None:
            p = self.plan
            residual = settle_residual(p.settle_s, self.hw.f4_cutoff_hz)
            self.get_logger().info(
                f'time slots: {p.n_slots} x {p.slot_s * 1e3:g} ms, order {", ".join(p.order)}; '
                + ', '.join(f'{ns} {p.rate_hz(ns):.3g} Hz' for ns in p.robots)
                + f'; F4 residual at readout {residual:.1e}'
                + (f'; rate_hz ({self.rate_hz:g}) unused'
                   if self.rate_hz != RECEIVERS['rate_hz'].default else ''))

    # ---- configuration ----
    @staticmethod
    def _namespaces(where: str, values: list) -> list[str]:
        out = []
        for i, v in enumerate(values):
            ns = v.rstrip('/') if isinstance(v, str) else v
            if not isinstance(ns, str) or not _NS_RE.match(ns):
                raise ConfigError(f'{where}[{i}]: {v!r} is not a robot namespace (write e.g. '
                                  f'/robot1)')
            if ns in out:
                raise ConfigError(f'{where}[{i}]: {ns} is listed twice')
            out.append(ns)
        return out

    def _slot_plan(self, where: str, sc, namespaces: list[str], slot_s: float,
                   slot_order: list, guard_s: float) -> SlotPlan:
        if sc is not None and sc.irlps_slots is not None:
            src_order, src_slot = f'{sc.path}: irlps_slots.order', f'{sc.path}: irlps_slots.slot_s'
            order = [o.rstrip('/') for o in sc.irlps_slots.order]
            slot_s = sc.irlps_slots.slot_s
        else:
            src_order, src_slot = f'{where}.slot_order', f'{where}.slot_s'
            if not all(isinstance(o, str) for o in slot_order):
                raise ConfigError(f'{src_order}: must be a list of robot namespaces, got '
                                  f'{slot_order!r}')
            order = [o.rstrip('/') for o in slot_order] or list(namespaces)
        unknown = [o for o in order if o not in namespaces]
        if unknown:
            raise ConfigError(f'{src_order}: {", ".join(unknown)} not in {where}.robot_namespaces '
                              f'({", ".join(namespaces)})')
        idle = [ns for ns in namespaces if ns not in order]
        if idle:
            raise ConfigError(f'{src_order}: robot(s) {", ".join(idle)} have no slot: they '
                              f'would never get a DPOA')
        if guard_s >= slot_s:
            raise ConfigError(f'{where}.slot_guard_s: {guard_s} s must be shorter than the slot '
                              f'({src_slot} = {slot_s} s)')
        plan = SlotPlan(slot_s, tuple(order), guard_s)
        residual = settle_residual(plan.settle_s, self.hw.f4_cutoff_hz)
        if residual > MAX_SETTLE_RESIDUAL:
            tau = 1.0 / (2.0 * math.pi * self.hw.f4_cutoff_hz)
            need = -math.log(MAX_SETTLE_RESIDUAL) * tau + guard_s
            raise ConfigError(f'{src_slot}: {slot_s} s is too short for the F4 '
                              f'({self.hw.f4_cutoff_hz:g} Hz, tau {tau * 1e3:.2f} ms) to settle '
                              f'on a new emitter (residual {residual:.1e} > '
                              f'{MAX_SETTLE_RESIDUAL:g}); use >= {need:.3f} s')
        return plan

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time change of ``blackout``, the only dynamic parameter (rclpy refuses the
        read-only ones before this callback)."""
        for p in params:
            if p.name == 'blackout' and not isinstance(p.value, bool):
                return SetParametersResult(successful=False, reason=f'blackout: expected true '
                                           f'or false, got {p.value!r}')
        for p in params:
            if p.name == 'blackout' and p.value != self.blackout:
                self.blackout = p.value
                self.get_logger().info(f'fault injection: blackout = {p.value}')
                # With no light the I and Q outputs decay to zero: on reacquisition the filtered
                # phasor has the new emitter's phase, i.e. the F4 restarts settled.
                if self.slotted is not None:
                    self.slotted.f4.reset()
                if self.single is not None:
                    self.single.reset_lag()
        return SetParametersResult(successful=True)

    # ---- input ----
    @property
    def slots_measured(self) -> int:
        return self.slotted.slots_measured if self.slotted is not None else 0

    def _on_pose(self, rb: _Robot, msg: Odometry) -> None:
        passed = rb.drop_log.admit(rb.input_name,
                                   rb.gate.pose(msg, self._now_s(), _ground_truth))
        if passed is None:
            return
        pose, z = passed.value
        emitter = emitter_position(pose.x, pose.y, pose.yaw, z, rb.offset)
        rb.latest = (msg.header.stamp, pose.t, emitter)
        rb.arrival = self._now_s()            # node clock: follows /clock under use_sim_time
        rb.used = False
        rb.track.add(pose.t, emitter)
        if self.plan is not None:
            self._process_slots()

    # ---- output: one robot ----
    def _on_timer(self) -> None:
        rb = self.robots['']
        if rb.latest is None or rb.used:
            return
        stamp, t, emitter = rb.latest
        rb.used = True
        if self.blackout:                        # fault injection: no receiver gets the signal
            self.blacked_out += 1
            return
        records = self.single.measure(t, emitter)
        rb.last_state = self.single.last_state
        if records is None:                      # CI < 2 at the robot: nothing to measure
            rb.no_pair += 1
            return
        self._publish_records(rb, records, stamp)

    # ---- output: several robots, one per slot ----
    def _on_slot_timer(self) -> None:
        self._process_slots()

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _process_slots(self) -> None:
        """Publish what every slot due now gave (``SlottedCell.process``: the slot order, the
        pose wait, the shared F4 and the readout are the core's)."""
        for r in self.slotted.process(self._now_s(), blackout=self.blackout):
            rb = self.robots[r.robot]
            if r.state is not None:
                rb.last_state = r.state
            if r.outcome in MISSED:
                rb.missed.count(r.outcome)
            elif r.outcome == NO_PAIR:
                rb.no_pair += 1
            elif r.outcome == MEASURED:
                stamp = Time(sec=r.stamp_ns // 1_000_000_000, nanosec=r.stamp_ns % 1_000_000_000)
                self._publish_records(rb, r.records, stamp)
            else:                                # fault injection: no receiver gets the signal
                self.blacked_out += 1

    def _publish_records(self, rb: _Robot, records: np.ndarray, stamp) -> None:
        rb.pub.publish(pack_bytes(layouts.DPOA, records, stamp=stamp, frame_id=self.frame_id))
        rb.batches += 1
        self.batches += 1
        rb.publish_times.append(time.monotonic())
        rb.publish_rate_hz()                     # prunes the window

    def _publish_coverage(self) -> None:
        cov = self.coverage
        now = self.get_clock().now().to_msg()
        grid = OccupancyGrid()
        grid.header.stamp = now
        grid.header.frame_id = self.frame_id
        grid.info.map_load_time = now
        grid.info.resolution = float(cov.resolution_m)
        grid.info.height, grid.info.width = (int(v) for v in cov.shape)
        grid.info.origin.position.x, grid.info.origin.position.y = map(float, cov.origin_xy)
        grid.info.origin.orientation.w = 1.0
        grid.data = cov.ci.astype(np.int8).ravel().tolist()   # row-major, x fastest (REP: map)
        self.pub_cov.publish(grid)
        self.pub_markers.publish(self._markers(now))

    def _markers(self, stamp) -> MarkerArray:
        out = MarkerArray()
        n = self.cell.n
        for k, (p, rid) in enumerate(zip(self.cell.receivers, self.receiver_ids)):
            for kind, mid in ((Marker.SPHERE, 2 * k), (Marker.TEXT_VIEW_FACING, 2 * k + 1)):
                m = Marker()
                m.header.stamp, m.header.frame_id = stamp, self.frame_id
                m.ns, m.id, m.type, m.action = 'irlps_receivers', mid, kind, Marker.ADD
                m.pose.position.x, m.pose.position.y = float(p[0]), float(p[1])
                m.pose.position.z = float(p[2]) + (0.15 if kind == Marker.TEXT_VIEW_FACING else 0)
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = 0.1
                m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.2, 0.2, 1.0
                if kind == Marker.TEXT_VIEW_FACING:
                    m.text = f'RP{int(rid)}'
                    m.color.r = m.color.g = m.color.b = 1.0
                out.markers.append(m)
        cov = self.coverage
        xs, ys = cov.centres()
        gx, gy = np.meshgrid(xs, ys)
        keep = cov.ci > 0
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, self.frame_id
        m.ns, m.id, m.type, m.action = 'irlps_coverage', 0, Marker.CUBE_LIST, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = float(cov.resolution_m)
        m.scale.z = 0.002
        for x, y, ci in zip(gx[keep], gy[keep], cov.ci[keep]):
            m.points.append(Point(x=float(x), y=float(y), z=0.001))
            f = float(ci) / n
            m.colors.append(ColorRGBA(r=1.0 - f, g=f, b=0.3, a=0.35))
        out.markers.append(m)
        return out

    def _robot_values(self, rb: _Robot) -> tuple[int, str, dict]:
        """Diagnostic values of one robot: CI at the robot, main receiver, rates, drops."""
        values: dict = {'batches_published': rb.batches,
                        'publish_rate_hz': rb.publish_rate_hz()}
        level, message = OK, 'ok'
        state = rb.last_state
        if state is None:
            level, message = WARN, 'no pose received yet'
        else:
            ci = int(state.coverage_index[0])
            main = int(state.main_index[0])
            values['ci_at_robot'] = ci
            values['main_receiver_id'] = int(self.receiver_ids[main]) if main >= 0 else -1
            values['pairs'] = int(state.pair_mask[0].sum())
            for rid, snr in zip(self.receiver_ids, state.snr_eff_db[0]):
                values[f'snr_eff_db.RP{int(rid)}'] = float(snr)
            if ci < 3:
                level, message = WARN, f'CI {ci} at the robot: fewer than 3 receivers above ' \
                                       f'threshold (no 2-D fix)'
            else:
                message = f'CI {ci} at the robot'
        if rb.arrival is not None:
            age = self._now_s() - rb.arrival
            values['pose_age_s'] = age
            if age > self.pose_timeout_s:
                level, message = WARN, f'no pose for {age:.1f} s (stale)'
        values.update(rb.drops.as_values('ground_truth.dropped'))
        values['blackout'] = self.blackout
        values['batches_blacked_out'] = self.blacked_out
        if self.blackout:
            level, message = WARN, 'blackout: no receiver gets the emitter (fault injection)'
        return level, message, values

    def _on_diagnostics(self) -> None:
        base = {'hardware_file': self.hardware_path,
                'snr_threshold_db': self.hw.snr_threshold_db}
        statuses = []
        if self.plan is None:
            level, message, values = self._robot_values(self.robots[''])
            level, message = self.callback_guard.report(level, message, values)
            statuses.append(make_status(f'{NODE_NAME}: cell', level, message,
                                        {**base, **values}, hardware_id='irlps_cell'))
        else:
            p = self.plan
            values = {**base, 'mode': 'time_slots', 'slot_s': p.slot_s,
                      'slot_order': ' '.join(p.order), 'cycle_s': p.cycle_s,
                      'slot_guard_s': p.guard_s,
                      'f4_settle_residual': settle_residual(p.settle_s, self.hw.f4_cutoff_hz),
                      'slots_measured': self.slots_measured,
                      'slots_skipped_late': self.slotted.scheduler.skipped,
                      'slots_missed': sum(rb.missed.total for rb in self.robots.values()),
                      'batches_published': self.batches}
            for ns in p.robots:
                values[f'planned_rate_hz.{ns}'] = p.rate_hz(ns)
                values[f'publish_rate_hz.{ns}'] = self.robots[ns].publish_rate_hz()
            level, message = self.callback_guard.report(
                OK, f'{len(p.robots)} robots in {p.n_slots} slots of {p.slot_s * 1e3:g} ms '
                f'({p.cycle_s * 1e3:g} ms cycle)', values)
            statuses.append(make_status(f'{NODE_NAME}: cell', level, message, values,
                                        hardware_id='irlps_cell'))
            for ns, rb in self.robots.items():
                level, message, values = self._robot_values(rb)
                values.update(namespace=ns, planned_rate_hz=p.rate_hz(ns),
                              slots_missed=rb.missed.total, slots_without_pair=rb.no_pair,
                              **rb.missed.as_values('slots_missed'))
                statuses.append(make_status(f'{NODE_NAME}: {ns}', level, message, values,
                                            hardware_id='irlps_cell'))
        self.pub_diag.publish(make_array(self.get_clock().now().to_msg(), statuses))


def main(args=None) -> None:
    run_node(ReceiversNode, args)


if __name__ == '__main__':  # pragma: no cover
    main()
