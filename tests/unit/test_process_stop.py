"""A node that does not stop on SIGINT: the supervisor asks it for its threads' stacks (SIGUSR1)
before it escalates, so the log says where it was stuck; a program that does not catch SIGUSR1
(a user's driver, say) is never sent it."""

import io
import os
import signal
import sys
import threading

from beams_system.process import ManagedProcess, catches_signal
from beams_system.system_file import NodeSpec, RestartPolicy

# A real node process whose teardown hangs the way a middleware hang would: destroy_node blocks.
STUCK_IN_TEARDOWN = '''
import sys, threading
from rclpy.node import Node
from interfaces_py.runner import run_node

class StuckAtExit(Node):
    def __init__(self, **kw):
        super().__init__('stuck_node', **kw)
        print('stuck_node ready', flush=True)

    def destroy_node(self):
        threading.Event().wait()          # never set: stuck until killed

run_node(StuckAtExit, sys.argv)
'''

IGNORES_SIGINT = '''
import signal
signal.signal(signal.SIGINT, signal.SIG_IGN)
print('ready', flush=True)
while True:
    signal.pause()                        # an ignored SIGINT does not wake it; SIGTERM ends it
'''


class _Log(io.StringIO):
    """The supervised process's forwarded log, with a wait for a text in it (the forwarding
    thread's writes wake the waiter)."""

    def __init__(self) -> None:
        super().__init__()
        self._written = threading.Condition()

    def write(self, text: str) -> int:
        with self._written:
            n = super().write(text)
            self._written.notify_all()
        return n

    def wait_for(self, text: str, timeout_s: float) -> None:
        with self._written:
            found = self._written.wait_for(lambda: text in self.getvalue(), timeout_s)
        assert found, f'no {text!r} in:\n{self.getvalue()}'


def _process(code: str) -> tuple[ManagedProcess, _Log]:
    spec = NodeSpec(name='stuck_node', package='test', executable='stuck',
                    command=(sys.executable, '-c', code), namespace='/', params_files=(),
                    parameters={}, restart=RestartPolicy(policy='never'))
    out = _Log()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    return ManagedProcess(spec, env, out), out


def test_a_node_stuck_in_teardown_prints_where_before_it_is_killed():
    proc, out = _process(STUCK_IN_TEARDOWN)
    proc.start()
    try:
        out.wait_for('stuck_node ready', 30.0)
        assert catches_signal(proc.pid, signal.SIGUSR1)
        code = proc.stop(sigint_timeout_s=1.0, sigterm_timeout_s=1.0)
    finally:
        proc.stop(0.1, 0.1)
    log = out.getvalue()
    # SIGTERM is ignored during the teardown (a second signal must not interrupt it): SIGKILL.
    assert code == -signal.SIGKILL, log
    assert 'did not stop on SIGINT within 1.0 s' in log
    assert "its threads' stacks (SIGUSR1) follow" in log
    assert 'in destroy_node' in log and 'in shut_down' in log, log


def test_a_program_without_a_sigusr1_handler_is_not_sent_one():
    proc, out = _process(IGNORES_SIGINT)
    proc.start()
    try:
        out.wait_for('ready', 30.0)
        assert not catches_signal(proc.pid, signal.SIGUSR1)
        code = proc.stop(sigint_timeout_s=0.5, sigterm_timeout_s=5.0)
    finally:
        proc.stop(0.1, 0.1)
    log = out.getvalue()
    assert code == -signal.SIGTERM, log      # not -SIGUSR1: it was never sent
    assert 'stacks' not in log


def test_catches_signal_reads_this_process():
    previous = signal.signal(signal.SIGUSR2, lambda *_: None)
    try:
        assert catches_signal(os.getpid(), signal.SIGUSR2)
    finally:
        signal.signal(signal.SIGUSR2, previous)
    assert not catches_signal(os.getpid(), signal.SIGUSR2) or previous not in (
        signal.SIG_DFL, signal.SIG_IGN)
    assert catches_signal(2 ** 22 + 12345, signal.SIGUSR1) is False   # no such process
