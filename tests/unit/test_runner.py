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


SLOW_IMPORT_MODULE = '''
import sys
print('importing', flush=True)
# A module still importing when the SIGINT comes (rclpy, numpy and scipy take a second or more):
# it goes on when the test, having sent the SIGINT, writes a line (a KeyboardInterrupt from the
# signal would land here, inside the import).
sys.stdin.readline()
from rclpy.node import Node

class SlowNode(Node):
    def __init__(self, **kw):
        super().__init__('slow_node', **kw)
        print('node built', flush=True)
'''


def test_sigint_while_the_node_module_imports_is_a_clean_stop(tmp_path):
    """A node executable (``lazy_main``) has its stop handler before the node's imports: a
    SIGINT then ends the process with exit 0 and no node, not a KeyboardInterrupt traceback."""
    (tmp_path / 'slow_node_module.py').write_text(SLOW_IMPORT_MODULE)
    code = ('from interfaces_py.runner import lazy_main\n'
            "lazy_main('slow_node_module', 'SlowNode')()\n")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               PYTHONPATH=f'{tmp_path}{os.pathsep}{os.environ.get("PYTHONPATH", "")}')
    proc = subprocess.Popen([sys.executable, '-c', code], env=env, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout.readline().strip() == 'importing'
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate('the import goes on\n', timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and 'node built' not in out, out


def test_shut_down_really_destroys_the_node_on_the_events_executor(ros_context, executor):
    """The EventsExecutor holds every subscription of its nodes "in use": ``destroy_node`` alone
    only defers their destruction, and the node's DDS entities lived on until the interpreter's
    exit tore the executor down (measured: still in the graph 5 s later). ``shut_down`` stops
    the executor first, so the node leaves the graph when it is destroyed."""
    import time

    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import String

    from interfaces_py.runner import make_executor, shut_down, spin_for

    observer = Node('teardown_observer', context=ros_context)
    executor.add_node(observer)
    context = Context()
    rclpy.init(context=context)
    try:
        victim = Node('teardown_victim', context=context)
        victim.create_subscription(String, 'teardown_chatter', lambda _: None, 10)
        events = make_executor(context)
        assert type(events).__name__ == 'EventsExecutor'
        events.add_node(victim)
        spin_for(events, 0.1)
        spin_until(executor, lambda: 'teardown_victim' in observer.get_node_names(), 20.0,
                   'the victim node in the graph')
        previous = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
        try:
            shut_down(victim, events)
        finally:
            signal.signal(signal.SIGINT, previous[0])
            signal.signal(signal.SIGTERM, previous[1])
        deadline = time.monotonic() + 2.0
        while 'teardown_victim' in observer.get_node_names():
            assert time.monotonic() < deadline, 'the destroyed node is still in the graph'
            executor.spin_once(timeout_sec=0.05)
    finally:
        rclpy.try_shutdown(context=context)
