"""Several robots on the same beacons and the same IR-LPS cell.

In-process: one receivers node serving two robots in time slots over real DDS -- each robot's
DPOAs on its own topic, read inside its own slot, at 1 / (2 slot_s), matching its own geometry
(the moving one with its F4 lag); the slot plan in /diagnostics; bad plans refused.
Through the orchestrator: config/two_robots.yaml runs, exits 0, and both robots localize.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from helpers import Collector, spin_until
from interfaces_py import layouts, qos, topics
from interfaces_py.conversions import stamp_to_seconds, yaw_to_quaternion
from interfaces_py.errors import ConfigError
from interfaces_py.pointcloud import unpack
from irlps_receivers import dpoa
from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.hardware import default_hardware
from irlps_receivers.receivers_node import ReceiversNode

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
pytestmark = pytest.mark.integration

RECEIVERS = square_cell((1.5, 1.0), 3.0, 3.0)         # the default cell: corners + centre
TAU = 1.0 / (2.0 * math.pi * 32.0)                    # F4 time constant, 4.97 ms


class TwoRobotTruth:
    """Publishes /r1/ground_truth/odom (circling (1.5, 1.0) at 2 m/s on a 0.6 m radius) and
    /r2/ground_truth/odom (parked at (2.2, 1.4)) at 100 Hz, like two robot_sim nodes."""

    RADIUS, SPEED = 0.6, 2.0

    def __init__(self, node: Node, robots: tuple[str, ...] = ('/r1', '/r2')) -> None:
        self.node = node
        self.pubs = {ns: node.create_publisher(Odometry, f'{ns}/{topics.GROUND_TRUTH}',
                                               qos.RELIABLE) for ns in robots}
        self.t0 = node.get_clock().now().nanoseconds * 1e-9
        self.sent: list[float] = []
        node.create_timer(0.01, self.publish)

    def position(self, ns: str, t: float) -> tuple[float, float]:
        if ns == '/r2':
            return 2.2, 1.4
        a = self.SPEED / self.RADIUS * (t - self.t0)
        return 1.5 + self.RADIUS * math.cos(a), 1.0 + self.RADIUS * math.sin(a)

    def velocity(self, t: float) -> tuple[float, float]:
        a = self.SPEED / self.RADIUS * (t - self.t0)
        return -self.SPEED * math.sin(a), self.SPEED * math.cos(a)

    def steady(self, t0: float, t1: float, max_gap_s: float = 0.025) -> bool:
        """True when the samples covering [t0, t1] came at most ``max_gap_s`` apart. The
        receivers node interpolates linearly between samples: across a stall of this test's
        executor (100+ ms seen) the chord of the 0.6 m circle is centimetres off the arc."""
        sent = np.array(self.sent)
        i, j = np.searchsorted(sent, t0) - 1, np.searchsorted(sent, t1) + 1
        return i >= 0 and j <= sent.size and np.diff(sent[i:j]).max() <= max_gap_s

    def publish(self) -> None:
        now = self.node.get_clock().now()
        t = now.nanoseconds * 1e-9
        self.sent.append(t)
        for ns, pub in self.pubs.items():
            msg = Odometry()
            msg.header.stamp = now.to_msg()
            msg.header.frame_id = 'map'
            msg.pose.pose.position.x, msg.pose.pose.position.y = self.position(ns, t)
            q = yaw_to_quaternion(0.0)
            o = msg.pose.pose.orientation
            o.x, o.y, o.z, o.w = q
            pub.publish(msg)


def _two_robot_cell(make_node, executor, ros_context, seed, probe_name, slot_s=0.05):
    """A receivers node serving /r1 and /r2 in slots of slot_s, and a probe node collecting both
    robots' DPOA batches and the diagnostics, once the DDS matches are up."""
    node = make_node(ReceiversNode, seed=seed, robot_namespaces=['/r1', '/r2'], slot_s=slot_s,
                     diagnostics_period_s=0.2)
    probe = Node(probe_name, context=ros_context)
    executor.add_node(probe)
    got = {ns: Collector() for ns in ('/r1', '/r2')}
    for ns, c in got.items():
        probe.create_subscription(PointCloud2, f'{ns}/{topics.DPOA}', c, qos.SENSOR_SUB)
    diags = Collector()
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    spin_until(executor, lambda: all(rb.pub.get_subscription_count() > 0
                                     for rb in node.robots.values()), 10.0, 'the DDS matches')
    return node, probe, got, diags


def test_one_cell_serves_two_robots_in_time_slots(make_node, executor, ros_context):
    slot = 0.05
    node, probe, got, diags = _two_robot_cell(make_node, executor, ros_context, 3, 'multi_probe',
                                              slot)
    assert node.robots['/r1'].pub.topic_name == '/r1/irlps/dpoa'
    truth = TwoRobotTruth(probe)
    spin_until(executor, lambda: min(len(c) for c in got.values()) >= 27, 15.0,
               '27 DPOA batches per robot')

    hw = default_hardware()
    cell = ReceiverCell(hw, RECEIVERS)
    errors, k_m = dpoa.EstimatorErrors.from_hardware(hw), hw.metres_per_radian
    z = {'/r1': [], '/r2': []}
    lag_fit = []                                   # (error vs geometry, expected -lag, sigma)
    unsteady = 0
    for ns, c in got.items():
        stamps = []
        for msg in c.messages[2:]:                 # the first: F4 started on a partial history
            b = unpack(layouts.DPOA, msg)
            t_start = stamp_to_seconds(msg.header.stamp)
            if ns == '/r1' and not truth.steady(t_start, t_start + slot):
                unsteady += 1                      # the test's pose stream stalled: skip
                stamps.append(t_start + float(b['time'][0]))
                continue
            k = round(t_start / slot)
            # header.stamp = the start of one of this robot's slots (slot k of robot
            # order[k mod 2]); the readout 1 ms before the slot's end.
            assert abs(t_start - k * slot) < 1e-6
            assert ('/r1', '/r2')[k % 2] == ns
            np.testing.assert_allclose(b['time'], slot - 0.001, atol=1e-9)
            t = t_start + float(b['time'][0])
            stamps.append(t)
            x, y = truth.position(ns, t)
            p = np.array([x, y, 0.5])
            d = np.linalg.norm(RECEIVERS - p, axis=1)
            i, r = b['receiver_id'] - 1, b['reference_id'] - 1
            sigma = np.sqrt(b['variance'])
            state = cell.evaluate(p)
            # The deterministic error of eq. (14) (gain mismatch, offsets): up to ~2 mm.
            bias = dpoa.systematic_error(state.true_phase_rad[0, i], errors) * k_m
            if ns == '/r1':                        # moving: trails by tau d(rd)/dt (Sec. V-B)
                v = np.array([*truth.velocity(t), 0.0])
                rate = (p - RECEIVERS) @ v / d         # dD_i/dt
                lag = TAU * (rate[i] - rate[r])
                lag_fit.append((b['range_difference'] - bias - (d[i] - d[r]), -lag, sigma))
            else:
                lag = 0.0
                assert set(b['reference_id'].tolist()) == {int(state.main_index[0]) + 1}
            z[ns].append((b['range_difference'] - bias - (d[i] - d[r] - lag)) / sigma)
        # One batch per cycle of 2 slots: consecutive readouts 0.1 s apart, 10 Hz per robot.
        gaps = np.diff(stamps)
        np.testing.assert_allclose(np.median(gaps), 2 * slot, atol=1e-6)
        assert np.all(np.abs(gaps / (2 * slot) - np.round(gaps / (2 * slot))) < 1e-4)
    assert unsteady <= 5, unsteady
    for ns, zs in z.items():
        zs = np.concatenate(zs)
        assert zs.size >= 40, ns                   # 20-25 batches x 2-4 pairs (CI 3-5)
        # Each record on its own robot's geometry: within 4.5 sigma (~110 records per run:
        # P(any beyond) < 1e-3; a record of the other robot would be metres off, 100s of sigma).
        assert np.all(np.abs(zs) < 4.5), (ns, np.abs(zs).max())
        print(f'{ns}: mean z^2 {np.mean(zs ** 2):.3f} over {zs.size}')
        assert 0.5 < np.mean(zs ** 2) < 1.6, (ns, np.mean(zs ** 2))
    # The moving robot's lag is there although the F4 saw the other robot before each slot:
    # errors against the instantaneous geometry regress on -tau d(rd)/dt with slope ~1.
    g, e, s = (np.concatenate(v) for v in zip(*lag_fit))
    slope = float(np.dot(g, e) / np.dot(e, e))
    se = math.sqrt(float(np.dot(e * e, s * s))) / float(np.dot(e, e))
    print(f'lag slope {slope:.3f} +- {se:.3f} over {g.size} records')
    assert abs(slope - 1.0) < 4 * se and se < 0.35, (slope, se)

    def cell_values():
        for arr in reversed(diags.messages):
            for st in arr.status:
                if st.name == 'irlps_receivers: cell':
                    return {kv.key: kv.value for kv in st.values}
        return None
    spin_until(executor, lambda: cell_values() is not None and any(
        st.name == 'irlps_receivers: /r2' for arr in diags.messages for st in arr.status),
        5.0, 'the slot plan and per-robot diagnostics')
    v = cell_values()
    assert v['mode'] == 'time_slots' and v['slot_order'] == '/r1 /r2'
    assert float(v['slot_s']) == pytest.approx(0.05) and float(v['cycle_s']) == pytest.approx(0.1)
    assert float(v['planned_rate_hz./r1']) == pytest.approx(10.0)
    assert 8.0 < float(v['publish_rate_hz./r1']) < 12.0
    assert 8.0 < float(v['publish_rate_hz./r2']) < 12.0


def test_a_silent_robot_costs_the_other_nothing(make_node, executor, ros_context):
    """/r2's robot_sim never starts: its slots are given up at once (no pose at all), /r1 keeps
    its one batch per cycle, and the diagnostics say what is missing."""
    slot = 0.05
    node = make_node(ReceiversNode, seed=4, robot_namespaces=['/r1', '/r2'], slot_s=slot,
                     diagnostics_period_s=0.2)
    probe = Node('silent_probe', context=ros_context)
    executor.add_node(probe)
    got = Collector()
    probe.create_subscription(PointCloud2, f'/r1/{topics.DPOA}', got, qos.SENSOR_SUB)
    diags = Collector()
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    spin_until(executor, lambda: node.robots['/r1'].pub.get_subscription_count() > 0, 10.0,
               'the DDS match')
    TwoRobotTruth(probe, robots=('/r1',))
    spin_until(executor, lambda: len(got) >= 12, 10.0, '12 DPOA batches of /r1')
    stamps = [stamp_to_seconds(m.header.stamp) for m in got.messages[1:]]
    np.testing.assert_allclose(np.diff(stamps), 2 * slot, atol=1e-6)   # not one slot lost

    def status(name):
        for arr in reversed(diags.messages):
            for st in arr.status:
                if st.name == name:
                    return st, {kv.key: kv.value for kv in st.values}
        return None, None
    spin_until(executor, lambda: status('irlps_receivers: /r2')[0] is not None
               and int(status('irlps_receivers: /r1')[1]['batches_published']) >= 10, 5.0,
               'the diagnostics of /r2 and of /r1 after 10 batches')
    st2, v2 = status('irlps_receivers: /r2')
    st1, v1 = status('irlps_receivers: /r1')
    assert st2.level == DiagnosticStatus.WARN and st2.message == 'no pose received yet'
    assert int(v2['batches_published']) == 0
    # Slots alternate: as many /r2 slots given up as /r1 slots measured, give or take one (which
    # came first, and the diagnostics of one instant).
    assert abs(int(v2['slots_missed.no_pose']) - int(v1['batches_published'])) <= 1, (v1, v2)
    assert int(v1['slots_missed']) == 0


def test_slot_plan_and_layout_from_the_scenario(ros_context):
    from rclpy.parameter import Parameter

    from interfaces_py.scenario import load_scenario
    path = REPO / 'config' / 'scenario_two_robots.yaml'
    sc = load_scenario(path)
    node = ReceiversNode(context=ros_context, parameter_overrides=[
        Parameter('robot_namespaces', value=['/robot1', '/robot2']),
        Parameter('scenario_file', value=str(path)),
        Parameter('slot_s', value=0.5)])           # the scenario's plan wins over the parameter
    try:
        assert node.plan.slot_s == pytest.approx(0.1)
        assert node.plan.order == ('/robot1', '/robot2')
        assert node.plan.rate_hz('/robot2') == pytest.approx(5.0)
        np.testing.assert_allclose(node.cell.receivers,
                                   [[r.x, r.y, r.z] for r in sc.receivers])
        np.testing.assert_allclose(node.robots['/robot2'].offset, [0.0, 0.0, 0.5])
        assert node.robots['/robot2'].pub.topic_name == '/robot2/irlps/dpoa'
    finally:
        node.destroy_node()


@pytest.mark.parametrize('params, match', [
    ({'robot_namespaces': ['robot1']}, r'robot_namespaces\[0\]: .*not a robot namespace'),
    ({'robot_namespaces': ['/r1', '/r1']}, r'robot_namespaces\[1\]: /r1 is listed twice'),
    ({'robot_namespaces': ['/r1', '/r2'], 'slot_order': ['/r1', '/r3']},
     r'slot_order: /r3 not in .*robot_namespaces'),
    ({'robot_namespaces': ['/r1', '/r2'], 'slot_order': ['/r1', '/r1']},
     r'slot_order: robot\(s\) /r2 have no slot'),
    # 20 ms - 1 ms guard = 3.8 tau: e^-3.8 = 2.2e-2 of the previous DPOA left at the readout.
    ({'robot_namespaces': ['/r1', '/r2'], 'slot_s': 0.02}, r'slot_s: 0.02 s is too short'),
    ({'robot_namespaces': ['/r1'], 'slot_s': 0.05, 'slot_guard_s': 0.05},
     r'slot_guard_s: 0.05 s must be shorter'),
])
def test_bad_slot_plans_are_refused(ros_context, params, match):
    from rclpy.parameter import Parameter
    with pytest.raises(ConfigError, match=match):
        ReceiversNode(context=ros_context,
                      parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_scenario_without_the_robot_is_refused(ros_context):
    from rclpy.parameter import Parameter
    with pytest.raises(ConfigError, match=r'robots: no robot for namespace /robot9'):
        ReceiversNode(context=ros_context, parameter_overrides=[
            Parameter('robot_namespaces', value=['/robot9']),
            Parameter('scenario_file',
                      value=str(REPO / 'config' / 'scenario_two_robots.yaml'))])


def test_report_warmup_counts_from_the_later_start():
    """A localization that starts 4 s after the simulator (11 processes on 2 cores) converges
    after its own start: the report's 2 s warm-up runs from its first estimate."""
    from beams_system.evaluation import TrackEvaluator
    ev = TrackEvaluator(warmup_s=2.0)
    for k in range(11):                              # truth from t = 0 to 10 s, x = t
        ev.add_truth(float(k), float(k), 0.0, 0.0)
    cov = np.eye(3) * 1e-4
    for k in range(8, 21):                           # estimates from t = 4 s, every 0.5 s
        t = 0.5 * k
        err = 0.10 if t < 5.0 else 0.01              # 10 cm while converging, then 1 cm
        ev.add_estimate(t, t + err, 0.0, 0.0, cov, t)
    s = ev.summary(10.0)
    # Scored from 4 + 2 = 6 s: the 9 estimates at 6.0 .. 10.0 s, all 1 cm off.
    assert s['poses_scored'] == 9
    assert s['position_rmse_m'] == pytest.approx(0.01)


def test_two_robot_system_through_the_orchestrator(tmp_path):
    """beams-system run --system config/two_robots.yaml: exit 0, both robots localize.

    The bound is 1 cm of position RMSE per robot. Measured over 30 s runs (docs/multi_robot.md):
    the single-robot default reaches 0.27-0.32 cm, each of the two robots 0.34-0.37 cm in steady
    state and up to 0.55 cm with the localization's start-up transient, which weighs more in a
    12 s run. 1 cm (the issue's accuracy target) keeps a ~2x margin over that worst figure; a
    robot fed the other robot's DPOAs or bearings, or left on odometry, is off by far more."""
    report = tmp_path / 'report.json'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([str(BIN / 'beams-system'), 'run', '--system',
                           str(REPO / 'config' / 'two_robots.yaml'), '--duration', '12',
                           '--report', str(report), '--log-dir', str(tmp_path / 'log')],
                          env=env, capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    r = json.loads(report.read_text())
    assert r['ok'] is True and set(r['robots']) == {'/robot1', '/robot2'}
    for ns, s in r['robots'].items():
        print(f"{ns}: RMSE {s['position_rmse_m'] * 100:.3f} cm, bearings "
              f"{s['bearings_received']}, dpoa {s['dpoa_received']}")
        assert s['poses_scored'] > 100, (ns, s)
        assert s['position_rmse_m'] < 0.01, (ns, s)
        assert s['bearings_received'] > 50, (ns, s)     # ~10 revolutions/s x >= 3 beacons
        assert s['dpoa_received'] > 20, (ns, s)         # its slots: 5 batches/s x 3-4 pairs
    for name, n in r['nodes'].items():
        assert n['restarts'] == 0 and n['exit_code'] == 0, (name, n)
    assert {'/robot1/localization', '/robot2/localization', '/irlps_receivers',
            '/robot1/turret_sensor_node', '/robot2/turret_sensor_node'} <= set(r['nodes'])


def test_blackout_stops_every_robots_dpoas_and_comes_back(make_node, executor, ros_context):
    """Fault injection (issue 6, row 3): ``blackout`` set at run time -- no receiver gets any
    emitter, so no robot gets a DPOA, the diagnostics say so; cleared, both robots get theirs
    again. Read-only parameters stay refused at run time."""
    from rclpy.parameter import Parameter
    node, probe, got, diags = _two_robot_cell(make_node, executor, ros_context, 5,
                                              'blackout_probe')
    TwoRobotTruth(probe)
    spin_until(executor, lambda: min(len(c) for c in got.values()) >= 3, 10.0, 'DPOAs')
    assert node.set_parameters([Parameter('blackout', value=True)])[0].successful
    assert not node.set_parameters([Parameter('blackout', value=1)])[0].successful
    assert not node.set_parameters([Parameter('slot_s', value=0.2)])[0].successful
    measured = node.slots_measured
    spin_until(executor, lambda: node.slots_measured >= measured + 6, 5.0, '6 dark slots')
    counts = {ns: len(c) for ns, c in got.items()}
    spin_until(executor, lambda: node.slots_measured >= measured + 8, 5.0, '2 more dark slots')
    # Counted after 6 dark slots (nothing left in flight): no batch in the 2 dark slots after.
    assert all(len(c) - counts[ns] == 0 for ns, c in got.items())

    def r1_status():
        for arr in reversed(diags.messages):
            for st in arr.status:
                if st.name == 'irlps_receivers: /r1':
                    return st
        return None
    spin_until(executor, lambda: r1_status() is not None and r1_status().message.startswith(
        'blackout'), 5.0, 'the blackout in the diagnostics')
    assert r1_status().level == DiagnosticStatus.WARN
    assert node.set_parameters([Parameter('blackout', value=False)])[0].successful
    counts = {ns: len(c) for ns, c in got.items()}
    spin_until(executor, lambda: all(len(c) >= counts[ns] + 3 for ns, c in got.items()), 5.0,
               'DPOAs again for both robots')
