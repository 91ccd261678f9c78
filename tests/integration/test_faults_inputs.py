"""Fault table rows 1 and 2 (issue 6): malformed, implausible, duplicated and late input messages
injected into the real default system running in one process (real DDS, this run's
ROS_DOMAIN_ID).

One system is shared by the whole module (starting it takes a few seconds): the four beacon nodes,
robot_sim, the turret sensor (simulating, and publishing its capture stream on /beams/edges), a
second turret sensor in ``source: edges`` decoding that stream like a real driver's (its output
remapped to /edges_check/bearings), the IR-LPS receivers and the localization. The simulated
turret publishes on /beams/bearings_raw and a relay in the test forwards to /beams/bearings, so
that row 2 can deliver a batch late or twice.

Row 1: for every input topic, each bad message is published once (after its subscribers matched)
and must be counted exactly once under its reason, first in the node (to pace the cases) and then
in what the node publishes on /diagnostics. Row 2: late, too-old and duplicated bearings batches,
duplicated and out-of-order odometry. Every case ends with the nodes still publishing and the
pose as close to the ground truth as the clean system's (RMSE < 1 cm, see MAX_RMSE_M for the
bounds and why). The tests run in file order on the shared system. The measured figures go to
``$BEAMS_FAULTS_JSON`` (default /tmp/faults_inputs.json) and are printed (pytest -s); the fault
table in docs/faults_inputs.md quotes them.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from collections import defaultdict, deque
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2, PointField

from helpers import params_from_file, spin_until
from interfaces_py import frames, layouts, qos, topics
from interfaces_py.conversions import (fill_pose, odometry_to_pose2d, pose_with_covariance_msg,
                                       pose_with_covariance_to_pose2d, seconds_to_stamp,
                                       stamp_to_seconds)
from interfaces_py.errors import LayoutError
from interfaces_py.pointcloud import pack, unpack
from interfaces_py.scenario import load_scenario

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'
SPEED = 0.5             # m/s, trajectory.speed_mps of the default scenario
# The pose must stay as good as the clean system's: position RMSE under 1 cm, and no single pose
# off by more than 2 cm (a clean 12 s run measured RMSE 0.2-0.4 cm per second of driving and a
# worst pose of 1.14 cm, so the worst pose is not held to 1 cm). Consecutive poses may not differ by
# more than the motion between their stamps plus 1 cm (clean run: 5.3 mm at most): fusing a late
# batch at its arrival time instead of its stamp would be off by v x lag = 25 cm for 0.5 s.
MAX_RMSE_M = 0.01
MAX_ERROR_M = 0.02
MAX_STEP_EXCESS_M = 0.01
FIGURES: dict = {'row1': [], 'row2': {}}


# ------------------------------------------------------------------------------ the system
class Relay:
    """Forwards /beams/bearings_raw to /beams/bearings; can hold one batch back (or every batch
    of the next ``hold_span_s``: the turret publishes each detection as soon as it is decoded,
    so a revolution is several messages) or send one twice (row 2)."""

    def __init__(self, node) -> None:
        self.pub = node.create_publisher(PointCloud2, topics.BEARINGS, qos.SENSOR_PUB)
        node.create_subscription(PointCloud2, '/beams/bearings_raw', self._on_batch,
                                 qos.RELIABLE)
        node.create_timer(0.005, self._release)
        self.hold_for: float | None = None
        self.hold_span_s = 0.0
        self._holding: tuple[float, float] | None = None     # (until, delay)
        self.duplicate = False
        self.held: list[tuple[float, PointCloud2]] = []
        self.released: list[PointCloud2] = []
        self.forwarded = 0

    def _on_batch(self, msg: PointCloud2) -> None:
        now = time.monotonic()
        if self.hold_for is not None:
            self._holding = (now + self.hold_span_s, self.hold_for)
            self.hold_for = None
        if self._holding is not None:
            until, delay = self._holding
            self.held.append((now + delay, msg))
            if now >= until:
                self._holding = None
            return
        self.pub.publish(msg)
        self.forwarded += 1
        if self.duplicate:
            self.duplicate = False
            self.pub.publish(msg)
            self.released.append(msg)

    def _release(self) -> None:
        now = time.monotonic()
        for item in [h for h in self.held if h[0] <= now]:
            self.held.remove(item)
            self.pub.publish(item[1])
            self.released.append(item[1])


class System:
    """The nodes, the injector node (publishers, relay, collectors) and the executor."""

    def __init__(self, context, executor, nodes: dict, injector) -> None:
        self.context, self.executor, self.nodes, self.injector = context, executor, nodes, injector
        self.loc = nodes['localization']
        self.truth: list[tuple[float, float, float, float]] = []
        self.poses: list[tuple[float, float, float, float, float]] = []   # t, x, y, yaw, arrival
        self.odom: list[Odometry] = []
        self.edges: deque[PointCloud2] = deque(maxlen=200)  # the real capture stream
        self.collect_edges = True
        self.diag: dict[str, dict[str, str]] = {}
        n = injector
        n.create_subscription(Odometry, topics.GROUND_TRUTH, self._on_truth, qos.RELIABLE)
        n.create_subscription(Odometry, topics.ODOM, self._on_odom, qos.SENSOR_SUB)
        n.create_subscription(PointCloud2, topics.EDGES, self._on_edges, qos.SENSOR_SUB)
        n.create_subscription(PoseWithCovarianceStamped, topics.POSE, self._on_pose,
                              qos.RELIABLE)
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.RELIABLE)
        self.pub = {
            'bearings': n.create_publisher(PointCloud2, topics.BEARINGS, qos.SENSOR_PUB),
            'dpoa': n.create_publisher(PointCloud2, topics.DPOA, qos.SENSOR_PUB),
            'beacons': n.create_publisher(PointCloud2, topics.BEACONS, qos.LATCHED),
            'edges': n.create_publisher(PointCloud2, topics.EDGES, qos.SENSOR_PUB),
            'odom': n.create_publisher(Odometry, topics.ODOM, qos.SENSOR_PUB),
            'initialpose': n.create_publisher(PoseWithCovarianceStamped, topics.INITIAL_POSE,
                                              qos.RELIABLE),
            'ground_truth': n.create_publisher(Odometry, topics.GROUND_TRUTH, qos.RELIABLE),
        }
        self.relay = Relay(n)

    # -- collectors (the injected messages are filtered out: they are not the truth) ----------
    def now(self) -> float:
        return self.injector.get_clock().now().nanoseconds * 1e-9

    def _on_truth(self, msg: Odometry) -> None:
        try:
            p = odometry_to_pose2d(msg)
        except LayoutError:
            return
        if msg.header.frame_id == frames.MAP and abs(p.t - self.now()) < 0.5 and \
                (not self.truth or p.t > self.truth[-1][0]):
            self.truth.append((p.t, p.x, p.y, p.yaw))

    def _on_odom(self, msg: Odometry) -> None:
        try:
            p = odometry_to_pose2d(msg)
        except LayoutError:
            return
        if msg.header.frame_id == frames.ODOM and abs(p.t - self.now()) < 0.5 and (
                not self.odom or p.t > stamp_to_seconds(self.odom[-1].header.stamp)):
            self.odom.append(msg)

    def _on_edges(self, msg: PointCloud2) -> None:
        if self.collect_edges:
            self.edges.append(msg)

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        p = pose_with_covariance_to_pose2d(msg)
        self.poses.append((p.t, p.x, p.y, p.yaw, time.monotonic()))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    # -- helpers -------------------------------------------------------------------------------
    def spin_until(self, predicate, timeout_s: float, what: str) -> None:
        spin_until(self.executor, predicate, timeout_s, what)

    def spin_for_poses(self, n: int, timeout_s: float = 10.0) -> None:
        k = len(self.poses)
        self.spin_until(lambda: len(self.poses) >= k + n, timeout_s, f'{n} more poses')

    def errors(self, t_from: float) -> np.ndarray:
        """Position error [m] of every pose stamped after t_from (truth interpolated)."""
        tr = np.array(self.truth)
        est = np.array([p[:3] for p in self.poses if p[0] >= t_from and p[0] <= tr[-1, 0]])
        x = np.interp(est[:, 0], tr[:, 0], tr[:, 1])
        y = np.interp(est[:, 0], tr[:, 0], tr[:, 2])
        return np.hypot(est[:, 1] - x, est[:, 2] - y)

    def true_pose(self) -> tuple[float, float, float, float]:
        return self.truth[-1]


def _start(context, executor) -> System:
    from beams_beacons.beacon_node import BeaconNode
    from beams_sensor.sensor_node import TurretSensorNode
    from irlps_receivers.receivers_node import ReceiversNode
    from localization.localization_node import LocalizationNode
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from robot_sim.robot_sim_node import RobotSimNode

    def make(cls, cli_args=(), **params):
        node = cls(context=context, cli_args=['--ros-args', *cli_args] if cli_args else None,
                   parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        executor.add_node(node)
        return node

    sc = load_scenario(SCENARIO)
    nodes = {}
    for b in sc.beacons:
        nodes[f'beacon_{b.id}'] = make(BeaconNode, ['-r', f'__node:=beacon_{b.id}'], id=b.id,
                                       position=[b.x, b.y, b.z], code_index=b.code_index,
                                       n_codes=sc.n_codes, power=b.power_w_sr,
                                       clock_drift_ppm=b.clock_drift_ppm, startup_check_s=0.0,
                                       seed=100 + b.id)
    sim = params_from_file(CONFIG / 'robot_sim.yaml', '/**/robot_sim')
    sim.update(scenario_file=str(SCENARIO), seed=11)
    nodes['robot_sim'] = make(RobotSimNode, **sim)
    p = params_from_file(CONFIG / 'turret_sensor.yaml', '/**/turret_sensor_node')
    p.update(seed=12, diagnostics_period_s=0.2, publish_edges=True)
    nodes['turret'] = make(TurretSensorNode, ['-r', 'beams/bearings:=/beams/bearings_raw'], **p)
    nodes['turret_edges'] = make(TurretSensorNode, ['-r', '__node:=turret_edges', '-r',
                                                    'beams/bearings:=/edges_check/bearings'],
                                 source='edges', diagnostics_period_s=0.2)
    p = params_from_file(CONFIG / 'irlps_receivers.yaml', '/**/irlps_receivers')
    p.update(seed=13, diagnostics_period_s=0.2)
    nodes['receivers'] = make(ReceiversNode, **p)
    p = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
    p.update(scenario_file=str(SCENARIO), diagnostics_period_s=0.2)
    nodes['localization'] = make(LocalizationNode, **p)
    injector = Node('fault_injector', context=context)
    executor.add_node(injector)
    return System(context, executor, nodes, injector)


@pytest.fixture(scope='module')
def system():
    """The running default system, shared by the module (on this run's ROS_DOMAIN_ID)."""
    from beams_system.inprocess import ros_session

    with ros_session(int(os.environ['ROS_DOMAIN_ID'])) as (context, executor):
        s = _start(context, executor)
        s.spin_until(lambda: len(s.poses) > 0 and s.loc.core.status == 'tracking', 20.0,
                     'the first fused pose')
        s.spin_until(lambda: len(s.edges) >= 3 and len(s.odom) >= 20
                     and s.nodes['turret_edges'].counts['detections_ok'] > 10, 10.0,
                     'the edge stream decoded by the edges-mode turret')
        s.spin_for_poses(50)
        try:
            yield s
        finally:
            out = Path(os.environ.get('BEAMS_FAULTS_JSON', '/tmp/faults_inputs.json'))
            out.write_text(json.dumps(FIGURES, indent=1))


# ------------------------------------------------------------------------------ counters
def counters(s: System) -> dict[tuple[str, str], int]:
    """White-box drop counters of every node: {(node, reason): n}."""
    out: dict[tuple[str, str], int] = defaultdict(int)
    for source, c in s.loc.drops.items():
        for reason, n in c.by_reason.items():
            out[('localization', f'{source}.dropped.{reason}')] = n
    for reason, n in s.nodes['receivers'].drops.by_reason.items():
        out[('receivers', f'ground_truth.dropped.{reason}')] = n
    for name in ('turret', 'turret_edges', *(f'beacon_{i}' for i in (1, 2, 3, 4))):
        for source, c in s.nodes[name].drops.items():
            for reason, n in c.by_reason.items():
                out[(name, f'{source}.dropped.{reason}')] = n
    return out


DIAG_NAME = {'localization': '/localization: pose', 'turret': 'turret_sensor_node: BeAMS turret',
             'turret_edges': 'turret_edges: BeAMS turret', 'receivers': 'irlps_receivers: cell'}


def injected(n: int = 1) -> None:
    FIGURES['injected_messages'] = FIGURES.get('injected_messages', 0) + n


def inject(s: System, source: str, case: str, msg, expect: dict[tuple[str, str], int],
           table: str = 'row1') -> dict:
    """Publish one bad message and wait until every expected counter moved by exactly its
    amount (and nothing else counted a drop, except the natural 'before_zero_reference'
    of the edges decoder); returns the figure row."""
    pub = s.pub[source]
    s.spin_until(lambda: pub.get_subscription_count() >= 1, 5.0, f'a subscriber of {source}')
    before = counters(s)
    n_poses = len(s.poses)
    received = dict(s.loc.received)
    pub.publish(msg)
    injected()
    if source in received:
        s.spin_until(lambda: s.loc.received[source] > received[source], 5.0,
                     f'{source}/{case} received')
    s.spin_until(lambda: all(counters(s)[k] - before[k] >= n for k, n in expect.items()), 5.0,
                 f'{source}/{case}: {expect}')
    s.spin_for_poses(3)      # and the localization still publishes
    after = counters(s)
    moved = {k: after[k] - before[k] for k in after if after[k] != before[k]
             and k[1] != 'edges.dropped.before_zero_reference'}
    assert moved == expect, f'{source}/{case}: counters moved {moved}, expected {expect}'
    row = {'topic': source, 'case': case, 'counted': {f'{k[0]}: {k[1]}': v for k, v in
                                                      expect.items()},
           'poses_during': len(s.poses) - n_poses}
    FIGURES.setdefault(table, []).append(row)
    return row


def check_diagnostics(s: System, keys: list[tuple[str, str]]) -> None:
    """/diagnostics of each node reports the drop counters the node holds."""
    want = {k: v for k, v in counters(s).items() if k in keys}

    def published() -> bool:
        for (node, key), n in want.items():
            if node not in DIAG_NAME:
                continue
            got = s.diag.get(DIAG_NAME[node], {}).get(key)
            if got is None or int(got) < n:
                return False
        return True

    s.spin_until(published, 5.0, f'/diagnostics reporting {want}')


def check_pose(s: System, t_from: float, label: str) -> dict:
    """The node keeps publishing (25 more poses) and its poses since t_from are as close to the
    truth as the clean system's; returns the figures."""
    s.spin_for_poses(25)
    err = s.errors(t_from)
    assert len(err) > 10
    rmse, worst = float(np.sqrt(np.mean(err ** 2))), float(err.max())
    assert rmse < MAX_RMSE_M, f'{label}: position RMSE {rmse * 100:.2f} cm'
    assert worst < MAX_ERROR_M, f'{label}: max position error {worst * 100:.2f} cm'
    assert s.loc.core.status == 'tracking'
    excess = _max_step_excess(s, t_from)
    assert excess < MAX_STEP_EXCESS_M, \
        f'{label}: pose jump {excess * 1000:.2f} mm beyond the motion'
    return {'poses': int(err.size), 'rmse_m': rmse, 'max_error_m': worst,
            'max_step_beyond_motion_m': excess}


# ------------------------------------------------------------------------------ messages
def _stamp(t: float):
    return seconds_to_stamp(t)


def malformed_variants(layout, records, stamp, frame_id: str, *, retyped: str,
                       missing: str) -> dict[str, PointCloud2]:
    """The four structural faults of one PointCloud2: a missing field, a field with the wrong
    datatype, truncated data, oversized data."""
    good = pack(layout, records, stamp=stamp, frame_id=frame_id)
    out = {}
    m = copy.deepcopy(good)
    m.fields = [f for f in good.fields if f.name != missing]
    out['missing_field'] = m
    m = copy.deepcopy(good)
    m.fields = [PointField(name=f.name, offset=f.offset, count=1,
                           datatype=(PointField.FLOAT32 if f.datatype != PointField.FLOAT32
                                     else PointField.FLOAT64) if f.name == retyped
                           else f.datatype) for f in good.fields]
    out['wrong_datatype'] = m
    m = copy.deepcopy(good)
    m.data = bytes(good.data)[:-3]
    out['truncated'] = m
    m = copy.deepcopy(good)
    m.data = bytes(good.data) + bytes(layout.dtype.itemsize)
    out['oversized'] = m
    return out


def bearing_records(ids, n: int | None = None) -> np.ndarray:
    ids = list(ids)
    rec = layouts.BEARINGS.empty(len(ids))
    rec['beacon_id'] = ids
    rec['bearing'] = np.linspace(0.5, 2.5, len(ids))
    rec['x'], rec['y'] = np.cos(rec['bearing']), np.sin(rec['bearing'])
    rec['window'] = 0.05
    rec['rising'], rec['falling'] = 1000.0, 1500.0
    rec['variance'] = 1e-6
    rec['status'] = layouts.STATUS_OK
    rec['time'] = 0.05
    return rec


def dpoa_records(s: System, receivers, reference: int = 5) -> np.ndarray:
    layout = {r.id: (r.x, r.y, r.z) for r in load_scenario(SCENARIO).receivers}
    rec = layouts.DPOA.empty(len(receivers))
    for i, (rid, xyz) in enumerate(receivers):
        rec['receiver_id'][i] = rid
        rec['x'][i], rec['y'][i], rec['z'][i] = xyz if xyz is not None else layout[rid]
    rec['reference_id'] = reference
    rec['ref_x'], rec['ref_y'], rec['ref_z'] = layout[reference]
    rec['dpoa'] = 0.01
    rec['range_difference'] = 0.1
    rec['snr_eff_db'] = 70.0
    rec['variance'] = 2e-6
    rec['reference_variance'] = 1e-6
    rec['time'] = 0.0
    return rec


def odom_copy(msg: Odometry, **changes) -> Odometry:
    m = copy.deepcopy(msg)
    for k, v in changes.items():
        if k == 't':
            m.header.stamp = _stamp(v)
        elif k == 'frame_id':
            m.header.frame_id = v
        elif k == 'child_frame_id':
            m.child_frame_id = v
        elif k == 'x':
            m.pose.pose.position.x = v
        elif k == 'qw':
            m.pose.pose.orientation.w = v
    return m


# ------------------------------------------------------------------------------ row 1
def test_row1_bearings_and_dpoa_into_localization(system):
    s = system
    t_start = s.now()
    L = 'localization'
    # /beams/bearings (layout BEARINGS, frame beams_turret)
    now = s.now()
    for case, msg in malformed_variants(layouts.BEARINGS, bearing_records([1]), _stamp(now),
                                        frames.TURRET, retyped='bearing',
                                        missing='variance').items():
        inject(s, 'bearings', case, msg, {(L, 'bearings.dropped.malformed'): 1})
    nan = bearing_records([1, 2])
    nan['bearing'][0] = math.nan
    nan['variance'][1] = math.inf
    cases = [
        ('nan_inf', pack(layouts.BEARINGS, nan, stamp=_stamp(s.now()), frame_id=frames.TURRET),
         {(L, 'bearings.dropped.nonfinite_record'): 2}),
        ('empty_batch', pack(layouts.BEARINGS, layouts.BEARINGS.empty(0), stamp=_stamp(s.now()),
                             frame_id=frames.TURRET), {(L, 'bearings.dropped.empty_batch'): 1}),
        ('wrong_frame', pack(layouts.BEARINGS, bearing_records([1]), stamp=_stamp(s.now()),
                             frame_id=frames.BASE_LINK), {(L, 'bearings.dropped.wrong_frame'): 1}),
        ('future_stamp', pack(layouts.BEARINGS, bearing_records([1]),
                              stamp=_stamp(s.now() + 60.0), frame_id=frames.TURRET),
         {(L, 'bearings.dropped.future_stamp'): 1}),
        ('past_stamp', pack(layouts.BEARINGS, bearing_records([1]), stamp=_stamp(s.now() - 60.0),
                            frame_id=frames.TURRET), {(L, 'bearings.dropped.stale_stamp'): 1}),
        ('unknown_beacon_id', pack(layouts.BEARINGS, bearing_records([42]),
                                   stamp=_stamp(s.now()), frame_id=frames.TURRET),
         {(L, 'bearings.dropped.unknown_beacon_id'): 1}),
    ]
    for case, msg, expect in cases:
        inject(s, 'bearings', case, msg, expect)

    # /irlps/dpoa (layout DPOA, frame map); the localization knows the scenario's 5 receivers
    assert sorted(s.loc.receiver_layout) == [1, 2, 3, 4, 5]
    for case, msg in malformed_variants(layouts.DPOA, dpoa_records(s, [(1, None)]),
                                        _stamp(s.now()), frames.MAP, retyped='range_difference',
                                        missing='reference_variance').items():
        inject(s, 'dpoa', case, msg, {(L, 'dpoa.dropped.malformed'): 1})
    nan = dpoa_records(s, [(1, None), (2, None)])
    nan['range_difference'][0] = math.nan
    nan['snr_eff_db'][1] = -math.inf

    def dpoa(rec, dt=0.0, frame=frames.MAP):
        return pack(layouts.DPOA, rec, stamp=_stamp(s.now() + dt), frame_id=frame)

    misplaced = dpoa_records(s, [(1, (0.0, -0.45, 3.0))])      # receiver 1 is at y = -0.5
    bad_ref = dpoa_records(s, [(1, None)])
    bad_ref['ref_x'] += 0.02                                   # reference 2 cm off
    cases = [
        ('nan_inf', dpoa(nan), {(L, 'dpoa.dropped.nonfinite_record'): 2}),
        ('empty_batch', dpoa(layouts.DPOA.empty(0)), {(L, 'dpoa.dropped.empty_batch'): 1}),
        ('wrong_frame', dpoa(dpoa_records(s, [(1, None)]), frame=frames.ODOM),
         {(L, 'dpoa.dropped.wrong_frame'): 1}),
        ('future_stamp', dpoa(dpoa_records(s, [(1, None)]), 60.0),
         {(L, 'dpoa.dropped.future_stamp'): 1}),
        ('past_stamp', dpoa(dpoa_records(s, [(1, None)]), -60.0),
         {(L, 'dpoa.dropped.stale_stamp'): 1}),
        ('unknown_receiver_id', dpoa(dpoa_records(s, [(99, (1.0, 1.0, 3.0)),
                                                      (98, (2.0, 1.0, 3.0))])),
         {(L, 'dpoa.dropped.unknown_receiver'): 2}),
        ('misplaced_receiver', dpoa(misplaced), {(L, 'dpoa.dropped.unknown_receiver'): 1}),
        ('misplaced_reference', dpoa(bad_ref), {(L, 'dpoa.dropped.unknown_receiver'): 1}),
    ]
    for case, msg, expect in cases:
        inject(s, 'dpoa', case, msg, expect)
    check_diagnostics(s, list(counters(s)))
    FIGURES.setdefault('pose', {})['bearings_dpoa'] = check_pose(s, t_start,
                                                                        'bearings/dpoa')


def test_row1_drops_are_logged_throttled_per_reason(system):
    """A burst of one fault is counted in full but logged once per 2 s; another fault in the
    same burst window still gets its own line (one rclpy throttle per source and reason)."""
    from rcl_interfaces.msg import Log
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    s = system
    L = 'localization'
    lines: list[str] = []
    s.injector.create_subscription(Log, '/rosout', lambda m: lines.append(m.msg)
                                   if m.name == 'localization' else None,
                                   QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
    bad = bearing_records([1])
    bad['variance'] = -1.0          # a reason no earlier test logged: invalid_record

    def marker(reason: str, text: str, msg) -> None:
        s.pub['bearings' if reason == 'invalid_record' else 'dpoa'].publish(msg)
        injected()
        s.spin_until(lambda: any(text in ln for ln in lines), 5.0, f'the {reason} log line')

    marker('invalid_record', '(invalid_record)',
           pack(layouts.BEARINGS, bad, stamp=_stamp(s.now()), frame_id=frames.TURRET))
    start = len(lines)
    t0 = time.monotonic()
    key = (L, 'dpoa.dropped.invalid_variance')       # no earlier test logged this one either
    before = counters(s)[key]
    bad = dpoa_records(s, [(1, None)])
    bad['variance'] = 0.5e-6                         # below its reference_variance (1e-6)
    for k in range(10):
        s.pub['dpoa'].publish(pack(layouts.DPOA, bad, stamp=_stamp(s.now()), frame_id=frames.MAP))
        injected()
        s.spin_until(lambda: counters(s)[key] >= before + k + 1, 2.0, f'bad message {k + 1}')
    mixed = dpoa_records(s, [(1, None), (2, None)])
    mixed['reference_id'][1] = 4
    marker('mixed_references', '(mixed_references)',
           pack(layouts.DPOA, mixed, stamp=_stamp(s.now()), frame_id=frames.MAP))
    burst_s = time.monotonic() - t0
    logged = sum('(invalid_variance)' in ln for ln in lines[start:])
    assert counters(s)[key] == before + 10
    assert burst_s < 2.0, burst_s       # the whole burst inside one throttle period
    assert logged == 1, lines[start:]
    FIGURES['throttle'] = {'invalid_variance_messages': 10, 'log_lines': logged,
                           'burst_s': round(burst_s, 3)}


def test_row1_odometry_and_initialpose_into_localization(system):
    s = system
    t_start = s.now()
    L = 'localization'
    last = s.odom[-1]
    t_last = stamp_to_seconds(last.header.stamp)
    cases = [
        ('nan', odom_copy(last, x=math.nan), {(L, 'odom.dropped.nonfinite'): 1}),
        ('bad_quaternion', odom_copy(last, qw=3.0), {(L, 'odom.dropped.malformed'): 1}),
        ('wrong_frame', odom_copy(last, frame_id=frames.MAP), {(L, 'odom.dropped.wrong_frame'): 1}),
        ('wrong_child_frame', odom_copy(last, child_frame_id='wheel'),
         {(L, 'odom.dropped.wrong_frame'): 1}),
        ('future_stamp', odom_copy(last, t=s.now() + 60.0), {(L, 'odom.dropped.future_stamp'): 1}),
        ('past_stamp', odom_copy(last, t=s.now() - 60.0), {(L, 'odom.dropped.stale_stamp'): 1}),
    ]
    for case, msg, expect in cases:
        inject(s, 'odom', case, msg, expect)
    assert t_last > 0
    tx, x, y, yaw = s.true_pose()
    cov = np.diag([1e-4, 1e-4, 1e-3])

    def ip(t, frame=frames.MAP, c=cov, **kw):
        m = pose_with_covariance_msg(t, frame, x, y, yaw, c)
        if 'qw' in kw:
            m.pose.pose.orientation.w = kw['qw']
        if 'x' in kw:
            m.pose.pose.position.x = kw['x']
        return m

    cases = [
        ('nan', ip(s.now(), x=math.nan), {(L, 'initialpose.dropped.nonfinite'): 1}),
        ('bad_quaternion', ip(s.now(), qw=2.0), {(L, 'initialpose.dropped.malformed'): 1}),
        ('wrong_frame', ip(s.now(), frames.ODOM), {(L, 'initialpose.dropped.wrong_frame'): 1}),
        ('future_stamp', ip(s.now() + 60.0), {(L, 'initialpose.dropped.future_stamp'): 1}),
        ('past_stamp', ip(s.now() - 60.0), {(L, 'initialpose.dropped.stale_stamp'): 1}),
        ('covariance_not_pd', ip(s.now(), c=np.diag([1e-4, -1e-4, 1e-3])),
         {(L, 'initialpose.dropped.covariance_not_positive_definite'): 1}),
    ]
    for case, msg, expect in cases:
        inject(s, 'initialpose', case, msg, expect)
    assert s.loc.core.counters().get('initialpose', {}).get('accepted', 0) == 0
    check_diagnostics(s, list(counters(s)))
    FIGURES.setdefault('pose', {})['odom_initialpose'] = check_pose(s, t_start,
                                                                           'odom/initialpose')


def test_row1_beacons_into_localization_turrets_and_beacons(system):
    s = system
    t_start = s.now()
    b1 = s.nodes['beacon_1'].record()
    stamp_b1 = s.nodes['beacon_1'].stamp

    def rec(bid=8, x=1.0, y=1.0):
        r = b1.copy()
        r['beacon_id'], r['x'], r['y'] = bid, x, y
        return r

    every = ('localization', 'turret', 'turret_edges')

    def both(loc_reason, turret_reason, n=1, beacons=False):
        out = {('localization', f'beacons.dropped.{loc_reason}'): n,
               ('turret', f'beacons.dropped.{turret_reason}'): n,
               ('turret_edges', f'beacons.dropped.{turret_reason}'): n}
        if beacons:    # the beacon nodes watch the map for their own id too
            out.update({(f'beacon_{i}', f'beacons.dropped.{loc_reason}'): n
                        for i in (1, 2, 3, 4)})
        return out

    for case, msg in malformed_variants(layouts.BEACONS, rec(), _stamp(s.now()), frames.MAP,
                                        retyped='x', missing='code_bits').items():
        inject(s, 'beacons', case, msg, both('malformed', 'malformed', beacons=True))
    nan = rec()
    nan['power'] = math.nan
    conflict = rec(bid=1, x=1.0, y=1.0)         # beacon 1's id and code, somewhere else
    cases = [
        ('nan_inf', pack(layouts.BEACONS, nan, stamp=_stamp(s.now()), frame_id=frames.MAP),
         both('nonfinite_record', 'nonfinite_record', beacons=True)),
        ('empty_batch', pack(layouts.BEACONS, layouts.BEACONS.empty(0), stamp=_stamp(s.now()),
                             frame_id=frames.MAP), both('empty_batch', 'empty_batch',
                                                        beacons=True)),
        ('wrong_frame', pack(layouts.BEACONS, rec(), stamp=_stamp(s.now()),
                             frame_id=frames.ODOM), both('wrong_frame', 'wrong_frame',
                                                         beacons=True)),
        ('future_stamp', pack(layouts.BEACONS, rec(), stamp=_stamp(s.now() + 60.0),
                              frame_id=frames.MAP), both('future_stamp', 'future_stamp',
                                                         beacons=True)),
        ('conflicting_beacon_id', pack(layouts.BEACONS, conflict, stamp=_stamp(s.now()),
                                       frame_id=frames.MAP),
         both('conflicting_beacon_id', 'conflicting_beacon_id')),
        # A latched beacon record is stamped when its beacon started: an old stamp is normal.
        ('past_stamp_accepted', pack(layouts.BEACONS, b1, stamp=stamp_b1, frame_id=frames.MAP),
         {}),
    ]
    for case, msg, expect in cases:
        inject(s, 'beacons', case, msg, expect)
    assert s.loc.core.beacon_map[1] == pytest.approx((b1['x'][0], b1['y'][0]))
    assert len(s.loc.core.beacon_map) == 4
    for name in ('turret', 'turret_edges'):
        assert sorted(s.nodes[name].beacons) == [1, 2, 3, 4]
        assert s.nodes[name].beacons[1][1].x == pytest.approx(b1['x'][0])
    check_diagnostics(s, [k for k in counters(s) if k[0] in every])
    FIGURES.setdefault('pose', {})['beacons'] = check_pose(s, t_start, 'beacons')


def test_row1_edges_into_the_edges_mode_turret(system):
    s = system
    t_start = s.now()
    E = 'turret_edges'
    real = next(m for m in reversed(s.edges) if m.width >= 10)   # a chunk with windows
    s.collect_edges = False          # from here on /beams/edges also carries the injections
    ev = unpack(layouts.EDGES, real)
    for case, msg in malformed_variants(layouts.EDGES, ev, real.header.stamp, frames.TURRET,
                                        retyped='tick', missing='level').items():
        inject(s, 'edges', case, msg, {(E, 'edges.dropped.malformed'): 1})
    nan = ev.copy()
    nan['tick'][1] = math.nan

    def edges(events, dt=0.0, frame=frames.TURRET, stamp=None):
        return pack(layouts.EDGES, events, stamp=stamp or _stamp(s.now() + dt), frame_id=frame)

    ok_before = s.nodes[E].counts['detections_ok']
    cases = [
        ('nan_tick', edges(nan), {(E, 'edges.dropped.malformed'): 1}),
        ('empty_batch', edges(layouts.EDGES.empty(0)), {(E, 'edges.dropped.empty_batch'): 1}),
        ('wrong_frame', edges(ev, frame=frames.BASE_LINK), {(E, 'edges.dropped.wrong_frame'): 1}),
        ('future_stamp', edges(ev, 60.0), {(E, 'edges.dropped.future_stamp'): 1}),
        ('past_stamp', edges(ev, -60.0), {(E, 'edges.dropped.stale_stamp'): 1}),
        # a message delivered again later: its ticks go back
        ('duplicate_late', edges(ev, stamp=real.header.stamp),
         {(E, 'edges.dropped.out_of_order'): 1}),
    ]
    for case, msg, expect in cases:
        inject(s, 'edges', case, msg, expect)
    # ticks far ahead of what the stamps allow (a corrupted counter): one such message must not
    # lock the real stream out
    jump = ev.copy()
    jump['tick'] += 625_000 * 3600.0
    inject(s, 'edges', 'tick_jump', edges(jump, -0.1), {(E, 'edges.dropped.tick_jump'): 1})
    s.spin_until(lambda: s.nodes[E].counts['detections_ok'] > ok_before + 40, 10.0,
                 'the edges-mode turret still decoding the real stream')
    check_diagnostics(s, [k for k in counters(s) if k[0] == E])
    FIGURES['edges_mode_detections_ok_after'] = s.nodes[E].counts['detections_ok'] - ok_before
    FIGURES.setdefault('pose', {})['edges'] = check_pose(s, t_start, 'edges')


def test_row1_edge_stream_restart_is_followed(system):
    """A driver restart resets its timer: after a silence (> BearingsDecoder.RESTART_S) a stream whose
    ticks went back is taken as new, decoding re-anchors and goes on (no lock-out, no crash)."""
    from beams_sensor.sensor_node import TurretSensorNode
    from rclpy.parameter import Parameter

    s = system
    node = TurretSensorNode(context=s.context, cli_args=[
        '--ros-args', '-r', '__ns:=/restart_check', '-r', '__node:=turret_restart'],
        parameter_overrides=[Parameter('source', value='edges')])
    s.executor.add_node(node)
    pub = s.injector.create_publisher(PointCloud2, '/restart_check/beams/edges', qos.SENSOR_PUB)
    s.edges.clear()
    s.collect_edges = True
    # The simulator publishes the stream in chunks (what the ground truth covers, ~5 a turn):
    # 16 revolutions of it, split at the zero references.
    def revolutions():
        starts = [k for k, m in enumerate(s.edges) if np.any(
            unpack(layouts.EDGES, m)['kind'] == layouts.EDGE_ZERO_REFERENCE)]
        return [list(s.edges)[a:b] for a, b in zip(starts, starts[1:])]
    s.spin_until(lambda: len(node.beacons) == 4 and pub.get_subscription_count() >= 1
                 and len(revolutions()) >= 16, 10.0, 'fresh capture messages')
    s.collect_edges = False
    stream = revolutions()

    def feed(revs, shift_s: float = 0.0) -> None:
        for m in (m for rev in revs for m in rev):
            if shift_s:                   # the same capture, stamped by a driver running now
                m = copy.deepcopy(m)
                m.header.stamp = seconds_to_stamp(stamp_to_seconds(m.header.stamp) + shift_s)
            n = node.counts['edge_messages']
            pub.publish(m)
            injected()
            s.spin_until(lambda: node.counts['edge_messages'] > n or node.drops.total, 3.0,
                         'the message decoded')

    feed(stream[-6:])                  # the newest revolutions
    ok_before = node.counts['detections_ok']
    assert ok_before > 0 and node.drops.total == 0
    t_last = node.bearings.last_accepted_s
    s.spin_until(lambda: node._clock_s() - t_last > node.bearings.RESTART_S, 3.0, 'a silence')
    # The "restarted" driver: older ticks (its timer started again), stamped as a driver that
    # came back publishes them, the last one now (the recorded stamps would be seconds old).
    # They stay after the last accepted stamp: six revolutions span 0.6 s < the silence.
    restarted = stream[-16:-10]
    last = stamp_to_seconds(restarted[-1][-1].header.stamp)
    feed(restarted, shift_s=node._clock_s() - last)
    assert node.counts.get('edges_stream_restarts') == 1
    assert node.counts['detections_ok'] > ok_before + 8
    assert node.drops.total == 0, node.drops.as_values()
    FIGURES['edges_restart'] = {'restarts': 1, 'detections_ok_after':
                                node.counts['detections_ok'] - ok_before}
    s.executor.remove_node(node)
    node.destroy_node()


def test_row1_ground_truth_into_the_simulators(system):
    s = system
    t_start = s.now()
    T, R = 'turret', 'receivers'
    gt = Odometry()
    t, x, y, yaw = s.true_pose()
    gt.header.frame_id, gt.child_frame_id = frames.MAP, frames.BASE_LINK
    fill_pose(gt.pose.pose, x, y, yaw)
    gt.header.stamp = _stamp(t)
    cases = [
        ('nan', odom_copy(gt, x=math.nan, t=s.now()),
         {(T, 'ground_truth.dropped.nonfinite'): 1, (R, 'ground_truth.dropped.nonfinite'): 1}),
        ('bad_quaternion', odom_copy(gt, qw=5.0, t=s.now()),
         {(T, 'ground_truth.dropped.malformed'): 1, (R, 'ground_truth.dropped.malformed'): 1}),
        ('wrong_frame', odom_copy(gt, frame_id=frames.ODOM, t=s.now()),
         {(T, 'ground_truth.dropped.wrong_frame'): 1,
          (R, 'ground_truth.dropped.wrong_frame'): 1}),
        ('out_of_order', odom_copy(gt, t=s.now() - 0.5),
         {(T, 'ground_truth.dropped.out_of_order'): 1,
          (R, 'ground_truth.dropped.out_of_order'): 1}),
        ('past_stamp', odom_copy(gt, t=s.now() - 60.0),
         {(T, 'ground_truth.dropped.stale_stamp'): 1,
          (R, 'ground_truth.dropped.out_of_order'): 1}),
        ('future_stamp', odom_copy(gt, t=s.now() + 60.0),
         {(T, 'ground_truth.dropped.future_stamp'): 1,
          (R, 'ground_truth.dropped.future_stamp'): 1}),
    ]
    for case, msg, expect in cases:
        inject(s, 'ground_truth', case, msg, expect)
    check_diagnostics(s, [k for k in counters(s) if k[0] in (T, R)])
    n = s.loc.core.counters()['range_difference'].get('accepted', 0)
    s.spin_until(lambda: s.loc.core.counters()['range_difference'].get('accepted', 0) > n + 5,
                 5.0, 'DPOA batches still fused after the bad ground truth')
    FIGURES.setdefault('pose', {})['ground_truth'] = check_pose(s, t_start,
                                                                       'ground truth')


# ------------------------------------------------------------------------------ row 2
def _max_step_excess(s: System, t_from: float) -> float:
    """Largest consecutive pose difference beyond what the robot can move in between [m]."""
    poses = np.array([p[:3] for p in s.poses if p[0] >= t_from])
    dt = np.diff(poses[:, 0])
    step = np.hypot(np.diff(poses[:, 1]), np.diff(poses[:, 2]))
    return float(np.max(step - SPEED * np.abs(dt)))


def test_row2_late_bearings_batch_is_fused_by_replay(system):
    s = system
    t_start = s.now()
    core = s.loc.core
    before = counters(s)
    rewinds = core.counters()['events']['rewinds']
    released = len(s.relay.released)
    s.relay.hold_span_s = 0.1        # a revolution's messages,
    s.relay.hold_for = 0.5           # 5 revolutions late, well inside history_length (2 s)
    injected()
    s.spin_until(lambda: len(s.relay.released) > released and not s.relay.held
                 and s.relay._holding is None, 5.0, 'the late batches')
    s.relay.hold_span_s = 0.0
    late = s.relay.released[released:]
    t_late = min(stamp_to_seconds(m.header.stamp) for m in late)
    times = np.concatenate([stamp_to_seconds(m.header.stamp) + r['time'][
        r['status'] == layouts.STATUS_OK] for m in late
        for r in [unpack(layouts.BEARINGS, m)]])                        # each bearing's instant
    assert times.size >= 3

    def late_entries():
        return [e for e in core.history() if e.kind == 'bearing'
                and np.min(np.abs(times - e.t)) < 1e-9]

    s.spin_until(lambda: len(late_entries()) == times.size, 3.0,
                 'the late bearings in the filter history')
    lag = core.latest_time - t_late
    assert 0.3 < lag < core.config.history_s, lag
    entries = late_entries()
    # inserted at their own instants, in time order, and judged against the state there
    assert all(e.outcome in ('accepted', 'gated') for e in entries)
    assert sum(e.outcome == 'accepted' for e in entries) >= times.size - 1
    assert core.counters()['events']['rewinds'] > rewinds
    after = counters(s)
    assert after == before, 'a late batch within the history must not be dropped'
    FIGURES['row2']['late_batch'] = {
        'lag_s': lag, 'rewinds': core.counters()['events']['rewinds'] - rewinds,
        'late_bearings': int(times.size),
        'late_bearings_accepted': sum(e.outcome == 'accepted' for e in entries),
        **check_pose(s, t_start, 'late batch')}


def test_row2_too_old_and_duplicated_bearings_are_dropped(system):
    s = system
    t_start = s.now()
    L = 'localization'
    released = len(s.relay.released)
    before = counters(s)
    s.relay.hold_for = 2.6           # beyond history_length (2 s), within max_stamp_age_s (5 s)
    injected()
    s.spin_until(lambda: len(s.relay.released) > released, 6.0, 'the too-old batch')
    s.spin_until(lambda: counters(s)[(L, 'bearings.dropped.too_old')]
                 > before[(L, 'bearings.dropped.too_old')], 3.0, 'the too-old drop')
    released = len(s.relay.released)
    s.relay.duplicate = True
    injected()
    s.spin_until(lambda: len(s.relay.released) > released, 3.0, 'the duplicated batch')
    s.spin_until(lambda: counters(s)[(L, 'bearings.dropped.duplicate')]
                 > before[(L, 'bearings.dropped.duplicate')], 3.0, 'the duplicate drop')
    after = counters(s)
    moved = {k: after[k] - before[k] for k in after if after[k] != before[k]}
    assert moved == {(L, 'bearings.dropped.too_old'): 1, (L, 'bearings.dropped.duplicate'): 1}
    check_diagnostics(s, list(moved))
    FIGURES['row2']['too_old_and_duplicate'] = {'counted': {k[1]: v for k, v in moved.items()},
                                                **check_pose(s, t_start, 'too old / duplicate')}


def test_row2_duplicated_and_out_of_order_odometry(system):
    s = system
    t_start = s.now()
    L = 'localization'
    core = s.loc.core
    resets = core.counters()['events'].get('time_jumps', 0)
    s.spin_for_poses(5)

    def fused_last():     # the last odometry message the localization fused (not one it lost)
        return next((m for m in reversed(s.odom)
                     if stamp_to_seconds(m.header.stamp) == s.loc.inputs.last_odometry_t), None)

    s.spin_until(lambda: fused_last() is not None, 5.0, 'an odometry message both received')
    last = fused_last()
    older = next(m for m in reversed(s.odom)
                 if stamp_to_seconds(m.header.stamp) < stamp_to_seconds(last.header.stamp) - 0.3)
    much_older = next(m for m in reversed(s.odom) if stamp_to_seconds(m.header.stamp)
                      < stamp_to_seconds(last.header.stamp) - 1.5)
    rows = [
        inject(s, 'odom', 'duplicate_stamp', copy.deepcopy(last),
               {(L, 'odom.dropped.duplicate'): 1}, 'row2_odometry'),
        # a message sent again later is a duplicate too (its stamp was fused)
        inject(s, 'odom', 'duplicate_0.3s_late', copy.deepcopy(older),
               {(L, 'odom.dropped.duplicate'): 1}, 'row2_odometry'),
        # a sample never seen, stamped between two fused ones 0.3 s back: out of order
        inject(s, 'odom', 'out_of_order_0.3s',
               odom_copy(older, t=stamp_to_seconds(older.header.stamp) + 0.005),
               {(L, 'odom.dropped.out_of_order'): 1}, 'row2_odometry'),
        # more than 1 s back: the filter core would take it for a time jump and reset itself;
        # the node refuses it instead (only its clock jumping back resets the filter)
        inject(s, 'odom', 'out_of_order_1.5s',
               odom_copy(much_older, t=stamp_to_seconds(much_older.header.stamp) + 0.005),
               {(L, 'odom.dropped.out_of_order'): 1}, 'row2_odometry'),
    ]
    assert core.counters()['events'].get('time_jumps', 0) == resets
    check_diagnostics(s, [(L, 'odom.dropped.duplicate'), (L, 'odom.dropped.out_of_order')])
    FIGURES['row2']['odometry'] = {'cases': [r['case'] for r in rows], 'filter_resets': 0,
                                   **check_pose(s, t_start, 'odometry')}


def test_whole_run_accuracy(system):
    """Over the whole module (every injection above), the pose stayed within 1 cm."""
    s = system
    FIGURES['whole_run'] = {**check_pose(s, s.poses[0][0] + 1.0, 'whole run'),
                            'duration_s': float(s.poses[-1][0] - s.poses[0][0])}
    print('\nfault rows 1-2 figures:', json.dumps(FIGURES, indent=1))
