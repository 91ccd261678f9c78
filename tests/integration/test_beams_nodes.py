"""BeAMS nodes over real DDS, in-process: beacon nodes + turret sensor node + a ground-truth source.

Geometry: the EUROBOT-like 3 m x 2 m table of config/scenario_default.yaml, beacons 1..4 at its
four corners (posts 6.2 cm outside), codes C_1..C_4 of the 5-code family. The robot drives a
circle of 0.3 m radius around the table centre while spinning at 0.8 rad/s, with the turret 5 cm
ahead of base_link, so the test exercises the motion model and the mounting offset.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, PointField

from beams_beacons.beacon_node import BeaconNode
from beams_sensor.sensor_node import TurretSensorNode
from helpers import Collector, spin_until
from interfaces_py import frames, layouts, qos, topics
from interfaces_py.conversions import fill_pose, seconds_to_stamp
from interfaces_py.errors import ConfigError
from interfaces_py.pointcloud import pack, unpack

BEACONS = {1: (-0.062, -0.062), 2: (-0.062, 2.062), 3: (3.062, 2.062), 4: (3.062, -0.062)}
HEIGHT = 0.35
MOUNT = (0.05, 0.0, 0.35)
CENTRE, RADIUS, OMEGA_C, YAW0, YAW_RATE = (1.5, 1.0), 0.3, 0.3, 0.5, 0.8


def true_pose(t: float) -> tuple[float, float, float]:
    return (CENTRE[0] + RADIUS * math.cos(OMEGA_C * t), CENTRE[1] + RADIUS * math.sin(OMEGA_C * t),
            YAW0 + YAW_RATE * t)


def true_bearing(beacon_id: int, t: float) -> float:
    """Direction of the beacon from the turret, CCW from the turret x axis (= heading)."""
    x, y, yaw = true_pose(t)
    tx = x + math.cos(yaw) * MOUNT[0] - math.sin(yaw) * MOUNT[1]
    ty = y + math.sin(yaw) * MOUNT[0] + math.cos(yaw) * MOUNT[1]
    bx, by = BEACONS[beacon_id]
    return (math.atan2(by - ty, bx - tx) - yaw) % (2 * math.pi)


class GroundTruth(Node):
    """Publishes the analytic trajectory on ground_truth/odom (map, reliable) at 50 Hz."""

    def __init__(self, context, namespace: str = '') -> None:
        super().__init__('ground_truth_source', context=context, namespace=namespace)
        self.pub = self.create_publisher(Odometry, topics.GROUND_TRUTH, qos.RELIABLE)
        self.create_timer(0.02, self.tick)

    def tick(self) -> None:
        t = self.get_clock().now().nanoseconds * 1e-9
        x, y, yaw = true_pose(t)
        msg = Odometry()
        msg.header.stamp = seconds_to_stamp(t)
        msg.header.frame_id = frames.MAP
        msg.child_frame_id = frames.BASE_LINK
        fill_pose(msg.pose.pose, x, y, yaw)
        vx_w = -RADIUS * OMEGA_C * math.sin(OMEGA_C * t)
        vy_w = RADIUS * OMEGA_C * math.cos(OMEGA_C * t)
        msg.twist.twist.linear.x = math.cos(yaw) * vx_w + math.sin(yaw) * vy_w
        msg.twist.twist.linear.y = -math.sin(yaw) * vx_w + math.cos(yaw) * vy_w
        msg.twist.twist.angular.z = YAW_RATE
        self.pub.publish(msg)


def start_beacons(make_node, ids=(1, 2, 3, 4)) -> list[BeaconNode]:
    return [make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r',
                                                             f'__node:=beacon_{i}']},
                      id=i, position=[*BEACONS[i], HEIGHT], code_index=i, n_codes=5, power=0.08,
                      clock_drift_ppm=float(10 * i - 25), startup_check_s=0.2)
            for i in ids]


def diag_values(msg: DiagnosticArray, node_name: str) -> dict[str, str] | None:
    for st in msg.status:
        if st.name.startswith(node_name):
            return {kv.key: kv.value for kv in st.values}
    return None


def test_beacons_sensor_and_pose_source_give_true_bearings(ros_context, executor, make_node):
    beacons = start_beacons(make_node)
    sensor = make_node(TurretSensorNode, mount_x=MOUNT[0], mount_y=MOUNT[1], mount_z=MOUNT[2],
                       seed=3)
    executor.add_node(GroundTruth(ros_context))
    probe = Node('probe', context=ros_context)
    executor.add_node(probe)
    bearings, diags = Collector(), Collector()
    probe.create_subscription(PointCloud2, topics.BEARINGS, bearings, qos.SENSOR_SUB)
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    spin_until(executor, lambda: all(b.published for b in beacons), 10.0, 'beacons published')

    def ok_counts() -> dict[int, int]:
        counts = {i: 0 for i in BEACONS}
        for m in bearings.messages:
            rec = unpack(layouts.BEARINGS, m)
            for bid in rec['beacon_id'][rec['status'] == layouts.STATUS_OK]:
                counts[int(bid)] = counts.get(int(bid), 0) + 1
        return counts

    spin_until(executor, lambda: min(ok_counts().values()) >= 15, 30.0,
               '15 accepted detections of each of the 4 beacons')
    errors, sigmas = [], []
    period = sensor.timing.turn_period_s
    for m in bearings.messages:
        assert m.header.frame_id == frames.TURRET
        rec = unpack(layouts.BEARINGS, m)
        stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        assert np.all((rec['time'] > -period) & (rec['time'] < 2 * period))
        for r in rec[rec['status'] == layouts.STATUS_OK]:
            bid = int(r['beacon_id'])
            assert bid in BEACONS, f'decoded an id that no beacon has: {bid}'
            truth = true_bearing(bid, stamp + float(r['time']))
            errors.append((float(r['bearing']) - truth + math.pi) % (2 * math.pi) - math.pi)
            sigmas.append(math.sqrt(float(r['variance'])))
            assert math.isclose(math.hypot(r['x'], r['y']), 1.0, rel_tol=1e-5)
    errors, sigmas = np.array(errors), np.array(sigmas)
    # Model sigma of one bearing: AGC first-edge jitter + eq. 22 bound with the AND hypothesis.
    assert np.all((sigmas > math.radians(0.04)) & (sigmas < math.radians(0.08)))
    within3 = np.mean(np.abs(errors) < 3 * sigmas)
    assert within3 >= 0.95, f'only {within3:.3f} of bearings within 3 sigma'
    assert np.all(np.abs(errors) < 5 * sigmas), np.degrees(np.abs(errors).max())
    # A wrong identification would be off by tens of degrees: every beacon pair is > 30 deg
    # apart from anywhere on this circle, so the 5-sigma bound above also proves the ids.

    def diag_ok() -> bool:
        for m in diags.messages:
            v = diag_values(m, sensor.get_name())
            if v and v['beacons_known'] == '4' and v['beacons_seen'] == '1 2 3 4':
                return True
        return False

    spin_until(executor, diag_ok, 5.0, 'diagnostics reporting the 4 beacons')
    v = next(diag_values(m, sensor.get_name()) for m in reversed(diags.messages)
             if diag_values(m, sensor.get_name()))
    assert math.isclose(float(v['turn_rate_hz']), 625_000 / 62_400, rel_tol=1e-5)  # 6 digits
    assert int(v['collisions_rejected']) == 0


def test_edges_mode_decodes_the_published_capture_stream_like_the_simulator(
        ros_context, executor, make_node):
    """A real driver's path: one node simulates and publishes beams/edges; a second node in
    source: edges decodes that stream and must give the very same detections."""
    start_beacons(make_node)
    ns = ['--ros-args', '-r', '__ns:=/robot1']
    sim = make_node(TurretSensorNode, name_kwargs={'cli_args': ns},
                    publish_edges=True, mount_x=MOUNT[0], mount_z=MOUNT[2], seed=5)
    real = make_node(TurretSensorNode, name_kwargs={'cli_args': [
        *ns, '-r', '__node:=turret_from_edges', '-r', 'beams/bearings:=beams/bearings_from_edges']},
        source='edges', mount_x=MOUNT[0], mount_z=MOUNT[2])
    executor.add_node(GroundTruth(ros_context, namespace='/robot1'))
    probe = Node('probe', context=ros_context)
    executor.add_node(probe)
    a, b = Collector(), Collector()
    # Reliable readers: the comparison needs every bearing batch of both paths.
    probe.create_subscription(PointCloud2, '/robot1/beams/bearings', a, qos.RELIABLE)
    probe.create_subscription(PointCloud2, '/robot1/beams/bearings_from_edges', b, qos.RELIABLE)

    def records(col):
        """(record, absolute measurement time) of every detection received."""
        return [(r, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 + float(r['time']))
                for m in col.messages for r in unpack(layouts.BEARINGS, m)]

    def n_ok(col):
        return sum(1 for r, _ in records(col) if r['status'] == layouts.STATUS_OK)

    # The edge path needs the simulated node's ground truth; it only ever sees beams/edges.
    spin_until(executor, lambda: n_ok(b) >= 20 and n_ok(a) >= 40, 30.0,
               'detections on both paths')
    by_rise = {float(r['rising']): (r, t) for r, t in records(a)}
    matched = 0
    for r, t in records(b):
        if r['status'] != layouts.STATUS_OK or float(r['rising']) not in by_rise:
            continue   # best-effort edges may lose the first messages; compare what arrived
        s, ts = by_rise[float(r['rising'])]
        assert int(s['beacon_id']) == int(r['beacon_id'])
        assert float(s['falling']) == float(r['falling'])
        assert float(s['bearing']) == pytest.approx(float(r['bearing']), abs=1e-12)
        assert float(s['variance']) == pytest.approx(float(r['variance']), rel=1e-12)
        assert t == pytest.approx(ts, abs=1e-6)   # same instant, whatever stamp it rides on
        matched += 1
    assert matched >= 15
    assert real.source == 'edges' and sim.source == 'simulate'


def test_invalid_code_and_duplicate_id_are_refused(ros_context, executor, make_node):
    with pytest.raises(ConfigError, match='two consecutive zeros'):
        make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r', '__node:=bad']},
                  id=9, code='110011111110')
    with pytest.raises(ConfigError, match='C_6 does not exist'):
        make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r', '__node:=bad2']},
                  id=6, n_codes=5)
    first = make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r', '__node:=b7']},
                      id=7, code_index=2, position=[1.0, 2.062, HEIGHT], startup_check_s=0.1)
    spin_until(executor, lambda: first.published, 10.0, 'the first beacon 7')
    make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r', '__node:=b7bis']},
              id=7, code_index=3, position=[2.0, 2.062, HEIGHT], startup_check_s=2.0)
    with pytest.raises(ConfigError, match='beacon id 7 is already used'):
        spin_until(executor, lambda: False, 10.0, 'the duplicate beacon to refuse')
    assert first.published


def test_sensor_parameters_are_checked(ros_context, make_node):
    with pytest.raises(ConfigError, match='unknown parameter.*mount_xx'):
        make_node(TurretSensorNode, mount_xx=0.1)
    with pytest.raises(ConfigError, match="'replay' is not one of"):
        make_node(TurretSensorNode, source='replay')
    with pytest.raises(ConfigError, match='publish_edges'):
        make_node(TurretSensorNode, source='edges', publish_edges=True)


def test_statuses_are_published_and_counted_apart(ros_context, make_node):
    """A collision (several codes) and an invalid group (one code, bad durations) are both
    rejected but published with their own status (1, 3) and counted apart in the diagnostics
    values; the decoder's names map onto the layout's codes one to one."""
    from beams_sensor.decoder import STATUS_NAMES, Detection
    assert {layouts.STATUS_NAMES[k] for k in range(4)} == set(STATUS_NAMES)
    sensor = make_node(TurretSensorNode, source='edges', min_checksums=1)
    assert sensor.decoder.min_checksums == 1
    dets = [Detection(2, 'ok', 100, 500, 0.1, 0.05), Detection(None, 'collision', 900, 1400, 0.2,
                                                              0.05),
            Detection(None, 'invalid', 2000, 2400, 0.3, 0.04),
            Detection(None, 'unknown', 3000, 3100, 0.4, 0.01)]
    rec = sensor.bearings.records(dets, 10.0)       # what the node publishes for them
    assert rec['status'].tolist() == [layouts.STATUS_OK, layouts.STATUS_COLLISION,
                                      layouts.STATUS_INVALID, layouts.STATUS_UNKNOWN]
    assert rec['status'].tolist() == [0, 1, 3, 2]
    assert {k: sensor.counts[k] for k in ('detections_ok', 'collisions_rejected',
                                          'invalid_rejected', 'unknown_groups')} == \
        {'detections_ok': 1, 'collisions_rejected': 1, 'invalid_rejected': 1, 'unknown_groups': 1}


def test_malformed_inputs_are_counted_and_dropped(ros_context, executor, make_node):
    sensor = make_node(TurretSensorNode, source='edges', diagnostics_period_s=0.2)
    src = Node('bad_source', context=ros_context)
    executor.add_node(src)
    pub_beacons = src.create_publisher(PointCloud2, topics.BEACONS, qos.LATCHED)
    pub_edges = src.create_publisher(PointCloud2, topics.EDGES, qos.SENSOR_PUB)
    diags = Collector()
    src.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    # A beacons message with a missing field, then edges with ticks out of order.
    wrong = PointCloud2(height=1, width=1, point_step=8, row_step=8, data=bytes(8),
                        fields=[PointField(name='x', offset=0, datatype=PointField.FLOAT64,
                                           count=1)])
    pub_beacons.publish(wrong)
    ev = layouts.EDGES.empty(3)
    ev['tick'] = [100.0, 50.0, 200.0]
    ev['level'] = [1, 0, 1]
    edges_msg = pack(layouts.EDGES, ev, stamp=seconds_to_stamp(1.0), frame_id=frames.TURRET)

    def dropped(key: str) -> int:
        for m in reversed(diags.messages):
            v = diag_values(m, sensor.get_name())
            if v is not None:
                return int(v.get(key, '0'))
        return 0

    spin_until(executor, lambda: (pub_edges.publish(edges_msg),
                                  dropped('edges.dropped.malformed') >= 1)[1], 10.0,
               'the malformed edges to be counted')
    spin_until(executor, lambda: dropped('beacons.dropped.malformed') >= 1, 10.0,
               'the malformed beacons message to be counted')
    assert sensor.beacons == {}
