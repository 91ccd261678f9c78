"""Two real rclpy nodes in one process, over real DDS: a bearings batch crosses unchanged, with the
REP-2003 QoS pair (reliable publisher, best-effort SensorDataQoS subscriber)."""

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from helpers import Collector, spin_until
from interfaces_py import frames, layouts, qos, topics
from interfaces_py.conversions import seconds_to_stamp
from interfaces_py.pointcloud import pack, unpack


def test_bearings_batch_between_two_nodes(ros_context, executor):
    talker = Node('talker', context=ros_context)
    listener = Node('listener', context=ros_context)
    executor.add_node(talker)
    executor.add_node(listener)
    got = Collector()
    listener.create_subscription(PointCloud2, topics.BEARINGS, got, qos.SENSOR_SUB)
    pub = talker.create_publisher(PointCloud2, topics.BEARINGS, qos.SENSOR_PUB)

    batch = layouts.BEARINGS.empty(3)
    batch['beacon_id'] = [1, 2, -1]
    batch['bearing'] = [0.1, 3.0, 6.2]
    batch['x'], batch['y'] = np.cos(batch['bearing']), np.sin(batch['bearing'])
    batch['status'] = [layouts.STATUS_OK, layouts.STATUS_OK, layouts.STATUS_UNKNOWN]
    batch['time'] = [0.0, 0.05, 0.09]
    msg = pack(layouts.BEARINGS, batch, stamp=seconds_to_stamp(100.25), frame_id=frames.TURRET)

    spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0, 'the subscriber match')
    # Best effort may lose a sample while the match completes: publish until one arrives.
    spin_until(executor, lambda: (pub.publish(msg), len(got) > 0)[1], 10.0, 'the batch')
    received = got.messages[0]
    assert received.header.frame_id == frames.TURRET
    assert received.header.stamp.sec == 100 and received.header.stamp.nanosec == 250_000_000
    back = unpack(layouts.BEARINGS, received)
    assert back['beacon_id'].tolist() == [1, 2, -1]
    np.testing.assert_allclose(back['bearing'], [0.1, 3.0, 6.2])
    assert back['status'].tolist() == [0, 0, 2]


def test_latched_beacon_map_reaches_a_late_subscriber(ros_context, executor):
    """Several latched publishers (one per beacon node) and a subscriber that joins after them:
    the subscriber must get every beacon, which a reader depth of 1 would not guarantee."""
    pubs = []
    for i in range(4):
        node = Node(f'beacon_{i}', context=ros_context)
        executor.add_node(node)
        pub = node.create_publisher(PointCloud2, topics.BEACONS, qos.LATCHED)
        rec = layouts.BEACONS.empty(1)
        rec['beacon_id'] = i
        pub.publish(pack(layouts.BEACONS, rec, stamp=seconds_to_stamp(1.0), frame_id=frames.MAP))
        pubs.append(pub)
    late = Node('late', context=ros_context)
    executor.add_node(late)
    got = Collector()
    late.create_subscription(PointCloud2, topics.BEACONS, got, qos.LATCHED_SUB)
    ids = lambda: {int(unpack(layouts.BEACONS, m)['beacon_id'][0]) for m in got.messages}  # noqa
    spin_until(executor, lambda: ids() == {0, 1, 2, 3}, 15.0, 'all four latched beacons')
