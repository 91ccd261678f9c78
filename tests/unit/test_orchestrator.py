"""The orchestrator as a user runs it: a subprocess on a tiny system file."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from helpers import ORCHESTRATORS

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
TINY = REPO / 'tests' / 'data' / 'system_tiny.yaml'


def _env():
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


class Orchestrator:
    """The orchestrator subprocess, with its output read by a thread so that tests can wait for
    a line (an event) with a deadline instead of sleeping."""

    def __init__(self, args, tmp_path):
        self.proc = subprocess.Popen([str(BIN / 'beams-system'), 'run', '--system', str(TINY),
                                      '--log-dir', str(tmp_path / 'log')] + args, env=_env(),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        ORCHESTRATORS.append(self.proc)
        self.lines = []
        self.changed = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            with self.changed:
                self.lines.append(line)
                self.changed.notify_all()
        with self.changed:
            self.lines.append(None)  # end of output
            self.changed.notify_all()

    def wait_for(self, text, timeout_s, after=0):
        """Wait for a line with ``text`` among the lines from index ``after`` on; its index."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while True:
                found = next((i for i, line in enumerate(self.lines[after:], after)
                              if line is not None and text in line), None)
                if found is not None:
                    return found
                left = deadline - time.monotonic()
                if left <= 0 or (self.lines and self.lines[-1] is None):
                    raise AssertionError(f'no line with {text!r} within {timeout_s} s:\n'
                                         + self.output())
                self.changed.wait(left)

    def finish(self, timeout_s=60):
        self.proc.wait(timeout=timeout_s)
        self.reader.join(timeout=10)
        return self.output()

    def output(self):
        return ''.join(line for line in self.lines if line is not None)

    @property
    def pid(self):
        return self.proc.pid


def _children(pid):
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def test_runs_and_stops_by_itself(tmp_path):
    report = tmp_path / 'report.json'
    orch = Orchestrator(['--duration', '2', '--report', str(report)], tmp_path)
    orch.wait_for('started /robot_sim', 30)
    pids = [c.pid for c in _children(orch.pid)]
    assert pids
    out = orch.finish()
    assert orch.proc.returncode == 0, out
    assert '[robot_sim]' in out          # node log lines are forwarded with a prefix
    r = json.loads(report.read_text())
    assert r['ok'] is True
    assert r['duration_s'] >= 2.0
    assert r['nodes']['/robot_sim'] == {'restarts': 0, 'exit_code': 0, 'exit_codes': [0],
                                        'gave_up': False, 'downtime_s': 0.0}
    assert '/odom' in r['topics_seen'] and '/ground_truth/odom' in r['topics_seen']
    for pid in pids:                       # no orphan left behind
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == 'zombie'


def test_sigint_stops_every_child_cleanly(tmp_path):
    report = tmp_path / 'report.json'
    orch = Orchestrator(['--report', str(report)], tmp_path)
    orch.wait_for('system up', 30)
    kids = _children(orch.pid)
    assert kids
    orch.proc.send_signal(signal.SIGINT)
    out = orch.finish()
    assert orch.proc.returncode == 0, out
    r = json.loads(report.read_text())
    assert r['stop_reason'] == 'SIGINT'
    assert r['nodes']['/robot_sim']['exit_code'] == 0
    for k in kids:
        assert not psutil.pid_exists(k.pid) or k.status() == psutil.STATUS_ZOMBIE


def test_killed_node_is_restarted_and_counted(tmp_path):
    report = tmp_path / 'report.json'
    # Stopped by SIGINT once the restarted process runs (a clean stop: exit code 0), instead of
    # idling to the end of a fixed duration; --duration is only a bound.
    orch = Orchestrator(['--duration', '60', '--report', str(report)], tmp_path)
    orch.wait_for('system up', 30)
    victim = [c for c in _children(orch.pid) if 'robot_sim_node' in ' '.join(c.cmdline())][0]
    victim.send_signal(signal.SIGKILL)
    orch.wait_for('restarting in', 20)
    restarted = orch.wait_for('restarted (pid', 20)
    # The restarted node logs its scenario from its constructor, after its SIGINT handler is in
    # place (interfaces_py.runner.run_node): a SIGINT from then on is its clean stop.
    orch.wait_for('[robot_sim]: scenario ', 20, after=restarted)
    orch.proc.send_signal(signal.SIGINT)
    out = orch.finish()
    r = json.loads(report.read_text())
    node = r['nodes']['/robot_sim']
    assert node['restarts'] == 1, out
    assert node['exit_codes'][0] == -signal.SIGKILL
    assert node['exit_code'] == 0          # the restarted process stopped cleanly at the end
    # The dead process's /dev/shm segments were cleaned, once, after every process had stopped.
    assert r['forced_kills'] == 1 and r['fastdds_shm_cleanups'] == 1
    assert orch.proc.returncode == 0, out


@pytest.mark.parametrize('mutation, expected', [
    (lambda d: d.replace('executable: robot_sim_node', 'executable: robot_sim_nod'),
     r"system.nodes\[0\].executable: package 'robot_sim' has no executable 'robot_sim_nod'. "
     r"Fix: use one of robot_sim_node"),
    (lambda d: d.replace('      scenario: true\n',
                         '      scenario: true\n      params_files: [missing.yaml]\n'),
     r'system.nodes\[0\].params_files\[0\]: parameter file .*missing.yaml not found'),
    (lambda d: d.replace('restart:', 'restrat:'),
     r"system.nodes\[0\].restrat: unknown key. Fix: did you mean 'restart'\?"),
    (lambda d: d.replace('policy: on-failure', 'policy: sometimes'),
     r"restart.policy: unknown policy 'sometimes'"),
    (lambda d: d.replace('startup_timeout_s: 30', 'startup_timeout_s: -1'),
     r'system.startup_timeout_s: must be a positive number'),
])
def test_broken_system_file_is_refused_before_anything_starts(tmp_path, mutation, expected):
    import re

    broken = tmp_path / 'system.yaml'
    text = TINY.read_text().replace('../../config/', str(REPO / 'config') + '/')
    broken.write_text(mutation(text))
    result = subprocess.run([str(BIN / 'beams-system'), 'run', '--system', str(broken)],
                            env=_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert re.search(expected, result.stderr), result.stderr
    assert str(broken) in result.stderr and re.search(r'system.yaml:\d+:', result.stderr)
    assert 'nothing was started' in result.stderr
    assert 'started' not in result.stdout
