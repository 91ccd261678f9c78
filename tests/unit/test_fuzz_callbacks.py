"""Issue 15, property-based: every subscribed message type into every node's real callbacks.

The nodes of the default system are built in-process on one private rclpy Context (real nodes,
their shipped parameters, nothing spun: each callback is called directly with a constructed
message, as the executor would). The messages come from the live fuzzer's builders
(``beams_system.fuzz``) driven by hypothesis draws (``helpers.DataChooser``), so any float (NaN,
±Inf, ±1.8e308, subnormals), any string for a frame, any stamp, any covariance (asymmetric,
negative definite) and any PointCloud2 layout can appear; hypothesis shrinks a failure to the
smallest message.

Two properties per topic, over every node subscribing to it:

- a *defective* message (at least one defect of the topic's catalogue) is dropped by each node
  with a counted reason (its drop counter total grows) and changes no state;
- *any* message (every field anything) never raises and never leaves a NaN/Inf in a node's state
  nor in what it publishes; the node's timers (turret revolution, receivers readout, robot_sim
  tick, diagnostics) run after each message, so what a message left behind is exercised too.

The callbacks are called raw (not through the containment net), so an exception fails the test
with its traceback instead of being counted as an ``internal_error``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from beams_system import fuzz
from helpers import DataChooser, params_from_file
from interfaces_py import frames, layouts, topics
from interfaces_py.conversions import fill_pose, pose_with_covariance_msg, seconds_to_stamp
from interfaces_py.pointcloud import nonfinite_fields, pack, unpack
from interfaces_py.scenario import load_scenario
from interfaces_py.wire import decoder_for

# numpy's overflow / invalid-value warnings are failures here: the numerics must never overflow
pytestmark = pytest.mark.filterwarnings('error::RuntimeWarning')

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'
# examples per property and topic; BEAMS_FUZZ_EXAMPLES=2000 for a longer hunt by hand
EXAMPLES = settings(max_examples=int(os.environ.get('BEAMS_FUZZ_EXAMPLES', '60')), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _now() -> float:
    return time.time()


# ------------------------------------------------------------------------------ the nodes
class Nodes:
    """The default system's nodes on one context, primed with valid inputs so that the deep paths
    (an initialised filter, a beacon map, a ground-truth history) are reached."""

    def __init__(self, context) -> None:
        from beams_beacons.beacon_node import BeaconNode
        from beams_sensor.sensor_node import TurretSensorNode
        from beams_system.monitor import SystemMonitor
        from irlps_receivers.receivers_node import ReceiversNode
        from localization.localization_node import LocalizationNode
        from rclpy.parameter import Parameter
        from robot_sim.robot_sim_node import RobotSimNode

        def make(cls, name, **params):
            return cls(context=context, cli_args=['--ros-args', '-r', f'__node:={name}'],
                       parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])

        sc = load_scenario(SCENARIO)
        self.scenario = sc
        loc = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
        self.loc = make(LocalizationNode, 'fuzz_localization', scenario_file=str(SCENARIO),
                        **loc)
        # no receiver layout: DPOA positions reach the filter unchecked
        self.loc_bare = make(LocalizationNode, 'fuzz_localization_bare', **loc)
        turret = params_from_file(CONFIG / 'turret_sensor.yaml', '/**/turret_sensor_node')
        turret.update(seed=3)
        self.turret = make(TurretSensorNode, 'fuzz_turret', **turret)
        self.turret_edges = make(TurretSensorNode, 'fuzz_turret_edges', source='edges')
        rx = params_from_file(CONFIG / 'irlps_receivers.yaml', '/**/irlps_receivers')
        rx.update(seed=4)
        self.receivers = make(ReceiversNode, 'fuzz_receivers', **rx)
        self.robot = make(RobotSimNode, 'fuzz_robot_sim', scenario_file=str(SCENARIO), seed=5)
        b = sc.beacons[0]
        self.beacon = make(BeaconNode, 'fuzz_beacon_1', id=b.id, position=[b.x, b.y, b.z],
                           code_index=b.code_index, n_codes=sc.n_codes, startup_check_s=0.0,
                           seed=6)
        self.monitor = SystemMonitor(context=context)
        self.all = [self.loc, self.loc_bare, self.turret, self.turret_edges, self.receivers,
                    self.robot, self.beacon, self.monitor]
        self.published: list[tuple[str, object]] = []
        for node in self.all:
            for pub in node.publishers:
                pub.publish = self._capture(pub, pub.publish)
        self._prime()

    def _capture(self, pub, publish):
        """Keep what ``pub`` publishes, as a message: the nodes publish their sensor-rate
        outputs serialized (interfaces_py.wire), decoded back here for the checks."""
        topic, decode = pub.topic_name, decoder_for(pub.msg_type, pub.topic_name)

        def wrapped(msg):
            self.published.append((topic, decode(msg) if isinstance(msg, bytes) else msg))
            return publish(msg)
        return wrapped

    def _prime(self) -> None:
        sc = self.scenario
        beacons = layouts.BEACONS.empty(len(sc.beacons))
        from beams_beacons.codes import beams_code, code_to_bits
        for k, b in enumerate(sc.beacons):
            bits, n = code_to_bits(beams_code(b.code_index, sc.n_codes))
            beacons[k] = (b.x, b.y, b.z, b.id, bits, n, sc.bit_period_s, b.power_w_sr, 0.0, 0.0)
        msg = pack(layouts.BEACONS, beacons, stamp=seconds_to_stamp(_now() - 10.0),
                   frame_id=frames.MAP)
        for cb in (self.loc._on_beacons, self.loc_bare._on_beacons, self.turret._on_beacons,
                   self.turret_edges._on_beacons, self.monitor._beacons):
            cb(msg)
        assert len(self.loc.core.beacon_map) == 4 and len(self.turret.beacons) == 4
        t = _now()
        x, y, yaw = sc.initial_pose
        for loc in (self.loc, self.loc_bare):
            loc._on_odom(odometry(t - 0.02, frames.ODOM, 0.0, 0.0, 0.0))
            loc._on_odom(odometry(t, frames.ODOM, 0.0, 0.0, 0.0))
            # stamp 0: "now"
            loc._on_initial_pose(pose_with_covariance_msg(0.0, frames.MAP, x, y, yaw,
                                                          np.diag([1e-4, 1e-4, 1e-3])))
            assert loc.core.initialised
        self.fresh_ground_truth(monitor=True)

    def fresh_ground_truth(self, monitor: bool = False) -> None:
        """A valid true pose now, so the simulators have a fresh pose to simulate from."""
        x, y, yaw = self.scenario.initial_pose
        gt = odometry(_now(), frames.MAP, x, y, yaw)
        self.turret._on_ground_truth(gt)
        self.receivers._on_pose(self.receivers.robots[''], gt)
        if monitor:
            self.monitor._truth('/', gt)

    def last_stamps(self) -> dict[str, float]:
        """Per pose input, the oldest of the newest stamps its nodes accepted: an 'old_stamp'
        defect is older than what each of them has."""
        rb = self.receivers.robots['']
        gt = (self.turret.pose.last_time, rb.latest[1], self.monitor.tracks['/'].truth[-1][0])
        return {topics.GROUND_TRUTH: min(gt),
                topics.ODOM: min(self.loc.inputs.last_odometry_t, self.loc_bare.inputs.last_odometry_t)}

    def run_timers(self) -> None:
        """What each node does between messages, on whatever the messages left behind."""
        self.fresh_ground_truth()
        self.turret._simulate()
        self.receivers._on_timer()
        self.robot._tick()
        for node, diag in ((self.loc, '_publish_diagnostics'), (self.loc_bare,
                           '_publish_diagnostics'), (self.turret, '_publish_diagnostics'),
                           (self.turret_edges, '_publish_diagnostics'),
                           (self.receivers, '_on_diagnostics'), (self.robot,
                           '_publish_diagnostics'), (self.beacon, '_publish_diagnostics')):
            getattr(node, diag)()


def odometry(t: float, frame: str, x: float, y: float, yaw: float):
    from nav_msgs.msg import Odometry

    m = Odometry()
    m.header.stamp = seconds_to_stamp(t)
    m.header.frame_id, m.child_frame_id = frame, frames.BASE_LINK
    fill_pose(m.pose.pose, x, y, yaw)
    return m


@pytest.fixture(scope='module')
def nodes():
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    n = Nodes(context)
    try:
        yield n
    finally:
        for node in n.all:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


# ------------------------------------------------------------------------------ consumers
# Per topic: (label, how to call the node's callback, its drop counter total, a snapshot of the
# state the message could change). ``counted`` False: that node only counts what concerns it
# (a beacon node watches its own id; the monitor scores, it does not diagnose).
def consumers(n: Nodes, topic: str) -> list[tuple]:
    loc_src = {topics.ODOM: 'odom', topics.INITIAL_POSE: 'initialpose',
               topics.BEARINGS: 'bearings', topics.DPOA: 'dpoa', topics.BEACONS: 'beacons'}
    out = []
    if topic in loc_src:
        src = loc_src[topic]
        for loc in (n.loc, n.loc_bare):
            cb = getattr(loc, f'_on_{src.replace("initialpose", "initial_pose")}')
            out.append((loc.get_name(), cb, lambda loc=loc, s=src: loc.drops[s].total,
                        lambda loc=loc: loc_snapshot(loc), True))
    if topic == topics.GROUND_TRUTH:
        rb = n.receivers.robots['']
        out += [('turret', n.turret._on_ground_truth, lambda: n.turret.drops.total,
                 lambda: (n.turret.pose.last_time, len(n.turret.pose)), True),
                ('receivers', lambda m: n.receivers._on_pose(rb, m),
                 lambda: n.receivers.drops.total,
                 lambda: None if rb.latest is None else (rb.latest[1], tuple(rb.latest[2])),
                 True),
                ('monitor', lambda m: n.monitor._truth('/', m), lambda: n.monitor.malformed,
                 lambda: len(n.monitor.tracks['/'].truth), True)]
    if topic == 'ground_truth/teleport':
        out.append(('robot_sim', n.robot._teleport, lambda: n.robot.drops.total,
                    lambda: n.robot.base.state, True))
    if topic == topics.BEACONS:
        for t in (n.turret, n.turret_edges):
            out.append((t.get_name(), t._on_beacons, lambda t=t: t.drops.total,
                        lambda t=t: dict(t.beacons), True))
        out += [('beacon_1', n.beacon._on_beacons, lambda: n.beacon.drops.total,
                 lambda: (n.beacon.published, n.beacon.position), False),
                ('monitor', n.monitor._beacons, lambda: n.monitor.malformed,
                 lambda: dict(n.monitor.beacons), False)]
    if topic in (topics.BEARINGS, topics.DPOA):
        cb = n.monitor._bearings if topic == topics.BEARINGS else n.monitor._dpoa
        out.append(('monitor', lambda m, cb=cb: cb('/', m), lambda: n.monitor.malformed,
                    lambda: None, False))
    if topic == topics.EDGES:
        t = n.turret_edges
        out.append(('turret_edges', t._on_edges, lambda: t.drops.total,
                    lambda: (t.bearings.stream_state, t.counts['revolutions']), True))
    return out


def loc_snapshot(loc) -> tuple:
    core = loc.core
    pose = core.pose()
    return (core.initialised, core.status,
            None if pose is None else (pose[0], tuple(pose[1]), tuple(pose[2].ravel())),
            tuple(sorted(core.beacon_map.items())),
            tuple(o.t for o in core.odometry_history()[-3:]), len(core.history()))


# ------------------------------------------------------------------------------ finiteness
def assert_state_finite(n: Nodes) -> None:
    for loc in (n.loc, n.loc_bare):
        core = loc.core
        if core.initialised:
            t, x, P = core.pose()
            assert np.all(np.isfinite(x)) and np.all(np.isfinite(P)), (loc.get_name(), x, P)
            assert np.all(np.diag(P) >= 0), P
            for e in core.history():
                assert np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P)), e
        assert all(np.all(np.isfinite(p)) for p in (o.pose for o in core.odometry_history()))
        assert all(math.isfinite(v) for xy in core.beacon_map.values() for v in xy)
    for t in (n.turret, n.turret_edges):
        for _, e in t.beacons.values():
            assert all(math.isfinite(v) for v in (e.x, e.y, e.z, e.phase_s, e.power_w_sr,
                                                   e.bit_period_s)), e
        assert all(math.isfinite(v) for row in t.pose._rows for v in row)
    rb = n.receivers.robots['']
    assert rb.latest is None or np.all(np.isfinite(rb.latest[2]))
    s = n.robot.base.state
    assert all(math.isfinite(v) for v in (s.x, s.y, s.yaw)), s


_POSE_TOPICS = ('localization/pose', 'localization/odometry', 'beams/triangulated_pose',
                'irlps/position', 'ground_truth/odom', '/odom')


def assert_published_finite(n: Nodes) -> None:
    """Every pose the nodes published is finite; every DPOA record and every 'ok' bearing too."""
    for topic, msg in n.published:
        if topic.endswith(_POSE_TOPICS):
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            vals = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, *msg.pose.covariance]
            assert all(math.isfinite(v) for v in vals), (topic, msg)
        elif topic.endswith('irlps/dpoa'):
            assert not nonfinite_fields(unpack(layouts.DPOA, msg)), msg
        elif topic.endswith('beams/bearings'):
            rec = unpack(layouts.BEARINGS, msg)
            assert not nonfinite_fields(rec[rec['status'] == layouts.STATUS_OK]), rec
    n.published.clear()


# ------------------------------------------------------------------------------ the properties
FUZZED = [topics.ODOM, topics.GROUND_TRUTH, topics.INITIAL_POSE, 'ground_truth/teleport',
          topics.BEARINGS, topics.DPOA, topics.BEACONS, topics.EDGES]


def _targets(n: Nodes, bare: bool = False) -> fuzz.FuzzTargets:
    sc = n.scenario
    return fuzz.FuzzTargets(now=_now, beacon_ids=frozenset(n.loc.core.beacon_map),
                            receivers=None if bare else {r.id: (r.x, r.y, r.z)
                                                         for r in sc.receivers},
                            table=tuple(sc.table), last_stamp=n.last_stamps())


@pytest.mark.parametrize('topic', FUZZED)
@EXAMPLES
@given(data=st.data())
def test_defective_message_is_dropped_counted_and_changes_nothing(nodes, topic, data):
    n = nodes
    tp = fuzz.TOPICS[topic]
    targets = _targets(n)
    msg, defects = fuzz.make_message(DataChooser(data), tp, targets, defective=True)
    assert defects
    for label, call, dropped, snapshot, counted in consumers(n, topic):
        if label == 'fuzz_localization_bare' and 'unknown_receiver' in defects:
            continue        # without a receiver layout that is no defect
        before, state = dropped(), snapshot()
        call(msg)
        if counted:
            assert dropped() > before, f'{label}: {defects} not counted'
        assert snapshot() == state, f'{label}: {defects} changed the state'
    assert_state_finite(n)
    assert_published_finite(n)


@pytest.mark.parametrize('topic', FUZZED)
@EXAMPLES
@given(data=st.data())
def test_any_message_never_raises_nor_leaves_nan(nodes, topic, data):
    n = nodes
    ch = DataChooser(data)
    tp = fuzz.TOPICS[topic]
    msg, _ = fuzz.make_message(ch, tp, _targets(n, bare=ch.chance()), defective=ch.chance())
    for label, call, dropped, snapshot, counted in consumers(n, topic):
        call(msg)
    n.run_timers()
    assert_state_finite(n)
    assert_published_finite(n)


# content defects of a beacons record (not the layout, frame or stamp of the message, nor its id)
_RECORD_DEFECTS = ('nonfinite_record', 'invalid_code', 'invalid_power', 'invalid_bit_period',
                   'invalid_phase', 'position_out_of_range', 'invalid_drift')


@EXAMPLES
@given(data=st.data())
def test_a_corrupted_record_never_makes_a_running_beacon_give_way(nodes, data):
    """Every record carries this beacon's id and an older stamp (as from a beacon that "started
    first", which a running beacon gives way to): a corrupted one is ignored and counted, it
    never ends the node (ConfigError, exit 2)."""
    n = nodes
    ch = DataChooser(data)
    tp = dataclasses.replace(fuzz.TOPICS[topics.BEACONS], defects=_RECORD_DEFECTS)
    msg, defects = fuzz.make_message(ch, tp, _targets(n), defective=True)
    rec = unpack(layouts.BEACONS, msg)
    rec['beacon_id'] = n.beacon.beacon_id
    msg = fuzz._cloud(ch, layouts.BEACONS, rec, seconds_to_stamp(1.0), frames.MAP)
    before = n.beacon.drops.total
    n.beacon._on_beacons(msg)
    assert n.beacon.published
    assert n.beacon.drops.total > before, defects
