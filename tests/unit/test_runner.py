"""The common node main(): clean exit 0 on SIGINT/SIGTERM even for a node with no timer, and exit 2
with one clear line on a configuration error."""

import os
import signal
import subprocess
import sys

import pytest
from rclpy.node import Node

from helpers import spin_until

QUIET_NODE = '''
import sys
from rclpy.node import Node
from interfaces_py.errors import ConfigError
from interfaces_py.params import declare, reject_unknown
from interfaces_py.runner import run_node

class Quiet(Node):
    """No timer, no subscription: spin sleeps until something happens."""
    def __init__(self, **kw):
        super().__init__('quiet_node', **kw)
        declare(self, 'rate_hz', 1.0, 'a rate', min_value=0.5)
        reject_unknown(self)

run_node(Quiet, sys.argv)
'''


def _spawn(*ros_args):
    return subprocess.Popen([sys.executable, '-c', QUIET_NODE, '--ros-args', *ros_args],
                            env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_timerless_node_stops_cleanly(ros_context, executor, sig):
    watcher = Node('watcher', context=ros_context)
    executor.add_node(watcher)
    proc = _spawn()
    try:
        spin_until(executor, lambda: 'quiet_node' in watcher.get_node_names(), 20.0,
                   'the node to join the graph')
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out


def test_config_error_exits_2_with_one_clear_line():
    proc = _spawn('-p', 'rate_hz:=0.1')
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert 'configuration error: parameter /quiet_node.rate_hz: 0.1 is below the minimum 0.5' \
        in out
    assert 'Traceback' not in out
    proc = _spawn('-p', 'rate_hzz:=2.0')
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2 and 'unknown parameter(s) rate_hzz' in out
