"""The IR-LPS receivers node over real DDS: a true-pose source in the same process, DPOA batches
whose range differences match the geometry, the latched coverage grid, diagnostics and refusals."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from helpers import Collector, spin_until
from interfaces_py import layouts, qos, topics
from interfaces_py.conversions import yaw_to_quaternion
from interfaces_py.errors import ConfigError
from interfaces_py.pointcloud import unpack
from irlps_receivers import dpoa
from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.coverage import coverage_map
from irlps_receivers.hardware import default_hardware
from irlps_receivers.receivers_node import ReceiversNode

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.integration


class PoseSource:
    """Publishes ground_truth/odom at a fixed pose, with increasing stamps, on every call."""

    def __init__(self, node: Node, x: float, y: float, yaw: float) -> None:
        self.node = node
        self.pub = node.create_publisher(Odometry, topics.GROUND_TRUTH, qos.RELIABLE)
        self.x, self.y, self.yaw = x, y, yaw

    def message(self) -> Odometry:
        msg = Odometry()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = 'map'
        msg.pose.pose.position.x, msg.pose.pose.position.y = self.x, self.y
        q = yaw_to_quaternion(self.yaw)
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = q
        return msg

    def publish(self) -> None:
        self.pub.publish(self.message())


def _setup(make_node, executor, ros_context, **params):
    node = make_node(ReceiversNode, **params)
    probe = Node('irlps_probe', context=ros_context)
    executor.add_node(probe)
    return node, probe


def test_dpoa_batches_match_the_geometry_within_3_sigma(make_node, executor, ros_context):
    # Robot at (1.2, 0.8), yaw 0.3 rad; emitter 0.1 m ahead of base_link, 0.5 m high:
    # emitter = (1.2 + 0.1 cos 0.3, 0.8 + 0.1 sin 0.3, 0.5) = (1.29553, 0.82955, 0.5).
    node, probe = _setup(make_node, executor, ros_context, seed=11, rate_hz=50.0,
                         emitter_offset_m=[0.1, 0.0, 0.5])
    source = PoseSource(probe, 1.2, 0.8, 0.3)
    got = Collector()
    probe.create_subscription(PointCloud2, topics.DPOA, got, qos.SENSOR_SUB)
    spin_until(executor, lambda: node.pub_dpoa.get_subscription_count() > 0
               and source.pub.get_subscription_count() > 0, 10.0, 'the DDS matches')
    spin_until(executor, lambda: (source.publish(), len(got) >= 40)[1], 20.0, '40 DPOA batches')

    emitter = np.array([1.2 + 0.1 * math.cos(0.3), 0.8 + 0.1 * math.sin(0.3), 0.5])
    receivers = square_cell((1.5, 1.0), 3.0, 3.0)
    hw = default_hardware()
    state = ReceiverCell(hw, receivers).evaluate(emitter)
    main = int(state.main_index[0])
    pairs = np.flatnonzero(state.pair_mask[0])
    assert main == 4 and pairs.size >= 2          # centre receiver RP5 is the best signal here
    truth = np.linalg.norm(receivers - emitter, axis=1)
    batches = [unpack(layouts.DPOA, m) for m in got.messages[:40]]
    errors = []
    for b in batches:
        assert b['receiver_id'].tolist() == (pairs + 1).tolist()   # ids 1..5, above threshold only
        assert set(b['reference_id'].tolist()) == {main + 1}
        np.testing.assert_allclose(b['ref_x'], receivers[main, 0])
        np.testing.assert_allclose(np.column_stack([b['x'], b['y'], b['z']]), receivers[pairs])
        np.testing.assert_allclose(b['snr_eff_db'], state.snr_eff_db[0, pairs])
        np.testing.assert_allclose(b['variance'], state.range_difference_var_m2[0, pairs])
        np.testing.assert_allclose(b['reference_variance'], state.reference_var_m2[0])
        np.testing.assert_allclose(b['range_difference'], b['dpoa'] * hw.metres_per_radian)
        errors.append(b['range_difference'] - (truth[pairs] - truth[main]))
    errors = np.array(errors)                      # (40 batches, pairs)
    sigma = np.sqrt(state.range_difference_var_m2[0, pairs])
    assert np.all(sigma < 0.02)                    # near the centre: below 2 cm per pair
    # Every record within 3 sigma of |p - r_i| - |p - r_main| (the gain-mismatch bias, ~2 mm at
    # most, is included in the 3 sigma budget: sigma is ~6 mm here).
    assert np.all(np.abs(errors) < 3.0 * sigma), np.abs(errors / sigma).max()
    # The mean of 40 batches sits on the truth plus the model's deterministic bias of eq. (14).
    bias = dpoa.systematic_error(state.true_phase_rad[0, pairs],
                                 dpoa.EstimatorErrors.from_hardware(hw)) * hw.metres_per_radian
    assert np.all(np.abs(errors.mean(axis=0) - bias) < 3.0 * sigma / math.sqrt(len(errors)))
    # And the published variance is honest: mean squared normalised error near 1.
    chi2 = np.mean(((errors - bias) / sigma) ** 2)
    assert 0.6 < chi2 < 1.5, chi2


class MovingSource(PoseSource):
    """Drives along +x at ``speed`` m/s from ``x0`` at the source clock's start time."""

    def __init__(self, node: Node, x0: float, y: float, speed: float) -> None:
        super().__init__(node, x0, y, 0.0)
        self.x0, self.speed = x0, speed
        self.t0 = node.get_clock().now().nanoseconds * 1e-9

    def message(self) -> Odometry:
        msg = super().message()
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        msg.pose.pose.position.x = self.x0 + self.speed * (t - self.t0)
        return msg


def test_moving_robot_dpoas_trail_by_the_f4_lag(make_node, executor, ros_context):
    """Section V-B: a first-order F4 makes each range difference trail by tau * d(rd)/dt,
    tau = 1/(2 pi 32 Hz) = 4.97 ms; at 2 m/s along y = 1.0 that is up to ~5 mm here."""
    node, probe = _setup(make_node, executor, ros_context, seed=5, rate_hz=50.0)
    source = MovingSource(probe, 0.6, 1.0, 2.0)
    got = Collector()
    probe.create_subscription(PointCloud2, topics.DPOA, got, qos.SENSOR_SUB)
    spin_until(executor, lambda: node.pub_dpoa.get_subscription_count() > 0
               and source.pub.get_subscription_count() > 0, 10.0, 'the DDS matches')
    source.t0 = probe.get_clock().now().nanoseconds * 1e-9
    spin_until(executor, lambda: (source.publish(), len(got) >= 40)[1], 20.0, '40 DPOA batches')

    receivers = square_cell((1.5, 1.0), 3.0, 3.0)
    tau = 1.0 / (2.0 * math.pi * 32.0)
    lagged_err, geometric_err, lag_expected, sigmas = [], [], [], []
    first = None
    for msg in got.messages:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        first = t if first is None else first
        if t - first < 20 * tau:                   # let the filter's start-up transient decay
            continue
        b = unpack(layouts.DPOA, msg)
        p = np.array([0.6 + 2.0 * (t - source.t0), 1.0, 0.5])
        d = np.linalg.norm(receivers - p, axis=1)
        rate = 2.0 * (p[0] - receivers[:, 0]) / d              # dD_i/dt for a motion along +x
        i, r = b['receiver_id'] - 1, b['reference_id'] - 1
        truth = d[i] - d[r]
        lag = tau * (rate[i] - rate[r])
        sigma = np.sqrt(b['variance'])
        lagged_err.append((b['range_difference'] - (truth - lag)) / sigma)
        geometric_err.append(b['range_difference'] - truth)
        lag_expected.append(-lag)
        sigmas.append(sigma)
    z = np.concatenate(lagged_err)
    assert z.size >= 60
    assert np.all(np.abs(z) < 3.0)                 # every record within 3 sigma of the lagged truth
    assert 0.6 < np.mean(z ** 2) < 1.5             # and its variance as published
    # The lag is really there: the errors against the instantaneous geometry follow -tau d(rd)/dt
    # (slope ~1 within its standard error) and this lag is well above the noise of the fit.
    g, e, s = (np.concatenate(v) for v in (geometric_err, lag_expected, sigmas))
    slope = float(np.dot(g, e) / np.dot(e, e))
    se = math.sqrt(float(np.dot(e * e, s * s))) / float(np.dot(e, e))
    print(f'lag slope {slope:.3f} +- {se:.3f} over {g.size} records')
    assert abs(slope - 1.0) < 4 * se and se < 0.25, (slope, se)


def test_coverage_grid_is_latched_and_matches_the_model(make_node, executor, ros_context):
    node, probe = _setup(make_node, executor, ros_context, coverage_grid_m=0.1)
    grids = Collector()
    probe.create_subscription(OccupancyGrid, topics.COVERAGE, grids, qos.LATCHED_SUB)  # late
    spin_until(executor, lambda: len(grids) > 0, 10.0, 'the latched coverage grid')
    grid = grids.messages[0]
    expected = coverage_map(default_hardware(), square_cell((1.5, 1.0), 3.0, 3.0),
                            emitter_height_m=0.5, grid_m=0.1)
    assert (grid.info.height, grid.info.width) == expected.shape == (30, 30)
    assert grid.header.frame_id == 'map'
    assert math.isclose(grid.info.resolution, 0.1, rel_tol=1e-6)
    assert (grid.info.origin.position.x, grid.info.origin.position.y) == (0.0, -0.5)
    assert list(grid.data) == expected.ci.ravel().tolist()
    assert min(grid.data) >= 0 and max(grid.data) <= 5


def test_diagnostics_report_ci_and_dropped_malformed_poses(make_node, executor, ros_context):
    node, probe = _setup(make_node, executor, ros_context, rate_hz=20.0,
                         diagnostics_period_s=0.2)
    source = PoseSource(probe, 0.3, 0.0, 0.0)      # near corner RP1: CI < 5
    diags = Collector()
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    spin_until(executor, lambda: source.pub.get_subscription_count() > 0, 10.0, 'the match')
    bad = source.message()
    bad.pose.pose.position.x = float('nan')
    source.pub.publish(bad)
    bad = source.message()
    bad.pose.pose.orientation.w = 3.0              # not a unit quaternion
    source.pub.publish(bad)
    bad = source.message()
    bad.header.frame_id = 'odom'                   # ground truth must be in map
    source.pub.publish(bad)

    def values():
        for arr in reversed(diags.messages):
            for st in arr.status:
                if st.name.startswith('irlps_receivers') and any(
                        kv.key == 'ci_at_robot' for kv in st.values):
                    return {kv.key: kv.value for kv in st.values}
        return None

    def ready():
        source.publish()
        v = values()
        return v is not None and int(v.get('ground_truth.dropped_total', 0)) >= 3
    spin_until(executor, ready, 15.0, 'diagnostics with the CI and 3 drops')
    v = values()
    state = ReceiverCell(default_hardware(), square_cell((1.5, 1.0), 3.0, 3.0)).evaluate(
        [0.3, 0.0, 0.5])
    assert int(v['ci_at_robot']) == int(state.coverage_index[0])
    assert int(v['main_receiver_id']) == int(state.main_index[0]) + 1
    assert int(v['ground_truth.dropped.nonfinite']) == 1
    assert int(v['ground_truth.dropped.malformed']) == 1
    assert int(v['ground_truth.dropped.wrong_frame']) == 1
    assert 0.0 < float(v['publish_rate_hz']) <= 20.0 * 1.2    # at most the 20 Hz timer
    assert v['pairs'] == str(int(state.pair_mask[0].sum()))


def test_unknown_parameter_is_refused(ros_context):
    from rclpy.parameter import Parameter
    with pytest.raises(ConfigError, match='rate_hzz'):
        ReceiversNode(context=ros_context, parameter_overrides=[Parameter('rate_hzz', value=5.0)])


def test_impossible_parameters_are_refused(ros_context):
    from rclpy.parameter import Parameter
    with pytest.raises(ConfigError, match='receiver_positions_m'):
        ReceiversNode(context=ros_context, parameter_overrides=[
            Parameter('receiver_positions_m', value=[0.0, 0.0, 3.0, 1.0])])
    with pytest.raises(ConfigError, match='emitter_offset_m'):
        ReceiversNode(context=ros_context, parameter_overrides=[
            Parameter('emitter_offset_m', value=[0.0, 0.0, 3.5])])
    with pytest.raises(ConfigError, match='no_such_file'):
        ReceiversNode(context=ros_context, parameter_overrides=[
            Parameter('hardware_file', value='/nonexistent/no_such_file.yaml')])


def test_params_file_matches_the_declared_parameters(ros_context):
    """config/irlps_receivers.yaml loads in a robot namespace with no unknown key."""
    path = REPO / 'config' / 'irlps_receivers.yaml'
    node = ReceiversNode(context=ros_context, namespace='/robot1',
                         cli_args=['--ros-args', '--params-file', str(path)])
    try:
        assert node.get_parameter('rate_hz').value == 10.0
        np.testing.assert_allclose(np.reshape(node.get_parameter('receiver_positions_m').value,
                                              (-1, 3)), square_cell((1.5, 1.0), 3.0, 3.0))
        assert node.pub_dpoa.topic_name == '/robot1/irlps/dpoa'
        assert node.pub_cov.topic_name == '/irlps/coverage'
    finally:
        node.destroy_node()
