"""beams-topic list / echo against a real publisher (the CLI runs as a subprocess)."""

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from interfaces_py import frames, layouts, qos, topics
from interfaces_py.pointcloud import pack

BIN = Path(sys.executable).parent


def test_list_and_echo_decode_bearings(ros_context, executor):
    node = Node('fake_turret', context=ros_context)
    executor.add_node(node)
    pub = node.create_publisher(PointCloud2, topics.BEARINGS, qos.SENSOR_PUB)
    batch = layouts.BEARINGS.empty(2)
    batch['beacon_id'] = [3, 4]
    batch['bearing'] = [1.25, 4.5]
    batch['x'], batch['y'] = np.cos(batch['bearing']), np.sin(batch['bearing'])

    def publish():
        pub.publish(pack(layouts.BEARINGS, batch, stamp=node.get_clock().now().to_msg(),
                         frame_id=frames.TURRET))
    node.create_timer(0.05, publish)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
    spinner = threading.Thread(target=spin)
    spinner.start()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    try:
        # a budget, not a wait: the list ends once the graph (another node in it) is stable
        listed = subprocess.run([str(BIN / 'beams-topic'), 'list', '--wait', '30'], env=env,
                                capture_output=True, text=True, timeout=60)
        echo = subprocess.run([str(BIN / 'beams-topic'), 'echo', '/beams/bearings', '--count',
                               '2', '--timeout', '30'], env=env, capture_output=True, text=True,
                              timeout=60)
    finally:
        stop.set()
        spinner.join()
    assert listed.returncode == 0, listed.stderr
    assert '/beams/bearings [sensor_msgs/msg/PointCloud2] publishers=1' in listed.stdout
    assert echo.returncode == 0, echo.stderr
    assert "frame 'beams_turret', 2 bearings record(s)" in echo.stdout
    header = [line for line in echo.stdout.splitlines() if 'beacon_id' in line][0]
    assert header.split() == list(layouts.BEARINGS.names)
    rows = [line.split() for line in echo.stdout.splitlines()]
    rows = [r for r in rows if len(r) == 11 and r[3] in ('3', '4')]
    assert {r[3] for r in rows} == {'3', '4'} and '1.25' in {r[4] for r in rows}
