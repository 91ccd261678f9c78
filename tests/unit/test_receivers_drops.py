"""The receivers node reports a dropped true pose like every node (``interfaces_py.drop_log``):
counted per robot under ``ground_truth.dropped.<reason>`` and logged, naming the robot."""

from __future__ import annotations

import pytest
from nav_msgs.msg import Odometry

from interfaces_py import drop_log, frames
from interfaces_py.conversions import fill_pose, seconds_to_stamp


class _Recorder:
    """Stands in for the rclpy loggers DropLog asks for: keeps every warning."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str, **_) -> None:
        self.lines.append(text)


def _pose(node, frame: str = frames.MAP, x: float = 1.0) -> Odometry:
    m = Odometry()
    m.header.stamp = seconds_to_stamp(node.get_clock().now().nanoseconds * 1e-9)
    m.header.frame_id = frame
    fill_pose(m.pose.pose, x, 1.0, 0.0)
    m.pose.pose.position.z = 0.0
    return m


@pytest.fixture
def logged(monkeypatch) -> _Recorder:
    """The drop warnings logged from now on (call after the node is built)."""
    rec = _Recorder()
    monkeypatch.setattr(drop_log.rclpy.logging, 'get_logger', lambda name: rec)
    return rec


def test_each_robot_counts_and_logs_its_own_dropped_poses(make_node, request):
    from irlps_receivers.receivers_node import ReceiversNode

    node = make_node(ReceiversNode, robot_namespaces=['/robot1', '/robot2'])
    logged = request.getfixturevalue('logged')
    r1, r2 = node.robots['/robot1'], node.robots['/robot2']
    node._on_pose(r2, _pose(node, frames.ODOM))            # the truth lives in map
    node._on_pose(r2, _pose(node, x=float('nan')))
    node._on_pose(r1, _pose(node))                          # a good one
    values = {n: node._robot_values(rb)[2] for n, rb in node.robots.items()}
    assert values['/robot2']['ground_truth.dropped.wrong_frame'] == 1
    assert values['/robot2']['ground_truth.dropped.nonfinite'] == 1
    assert values['/robot2']['ground_truth.dropped_total'] == 2
    assert values['/robot1']['ground_truth.dropped_total'] == 0
    assert len(logged.lines) == 2
    assert all(line.startswith('/robot2/ground_truth: dropped 1 (') for line in logged.lines)


def test_one_robot_keeps_its_counter_on_the_node(make_node, request):
    from irlps_receivers.receivers_node import ReceiversNode

    node = make_node(ReceiversNode)
    logged = request.getfixturevalue('logged')
    node._on_pose(node.robots[''], _pose(node, frames.ODOM))
    assert node.drops.by_reason == {'wrong_frame': 1}
    assert node._robot_values(node.robots[''])[2]['ground_truth.dropped.wrong_frame'] == 1
    assert logged.lines and logged.lines[0].startswith('ground_truth: dropped 1 (wrong_frame)')
