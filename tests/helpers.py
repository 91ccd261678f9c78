"""Helpers shared by the integration tests: wait on conditions with deadlines, never fixed sleeps."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

DEFAULT_SYSTEM = Path(__file__).resolve().parents[1] / 'config' / 'system_default.yaml'

def spin_until(executor, predicate: Callable[[], bool], timeout_s: float,
               what: str = 'condition') -> None:
    """Spin ``executor`` until ``predicate()`` is true; AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        executor.spin_once(timeout_sec=0.02)


class Collector:
    """Subscription callback that keeps every message it receives."""

    def __init__(self) -> None:
        self.messages: list = []

    def __call__(self, msg) -> None:
        self.messages.append(msg)

    def __len__(self) -> int:
        return len(self.messages)


# Orchestrator subprocesses started by the running test: tests/conftest.py stops any still running
# when the test ends, so that a test failing mid-run does not leave a system publishing into the
# next tests (they share ROS_DOMAIN_ID: its nodes would be theirs).
ORCHESTRATORS: list[subprocess.Popen] = []


def stop_orchestrators(timeout_s: float = 30.0) -> None:
    """SIGINT (the orchestrator's clean stop of every node it started) each registered process
    still running, SIGKILL if it does not exit within ``timeout_s``; forget them all."""
    while ORCHESTRATORS:
        proc = ORCHESTRATORS.pop()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class Run:
    """beams-system run as a subprocess whose output lines are events to wait for."""

    def __init__(self, tmp_path, *args, system=DEFAULT_SYSTEM):
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        self.report = tmp_path / 'report.json'
        self.proc = subprocess.Popen([str(Path(sys.executable).parent / 'beams-system'), 'run',
                                      '--system', str(system), '--report', str(self.report),
                                      '--log-dir', str(tmp_path / 'log'), *args], env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        ORCHESTRATORS.append(self.proc)
        self.lines, self.cond = [], threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            with self.cond:
                self.lines.append(line)
                self.cond.notify_all()

    def wait_for(self, text, timeout_s, count=1):
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while sum(text in line for line in self.lines) < count:
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise AssertionError(f'{text!r} x{count} not seen in {timeout_s} s:\n'
                                         + ''.join(self.lines[-60:]))
                self.cond.wait(min(left, 0.5))

    def kill(self, node_name):
        import psutil

        for child in psutil.Process(self.proc.pid).children(recursive=True):
            if f'__node:={node_name}' in child.cmdline():
                child.send_signal(signal.SIGKILL)
                return child.pid
        raise AssertionError(f'no process for node {node_name}')

    def finish(self, timeout_s=90):
        self.proc.wait(timeout=timeout_s)
        return ''.join(self.lines)


def params_from_file(path, node_key: str) -> dict:
    """The ``ros__parameters`` of ``node_key`` (e.g. '/**/localization') in a ROS params file,
    merged over its ``/**`` section, so in-process tests run a node with its shipped config."""
    import yaml

    doc = yaml.safe_load(open(path))
    params = dict((doc.get('/**') or {}).get('ros__parameters', {}))
    params.update((doc.get(node_key) or {}).get('ros__parameters', {}))
    return params


class DataChooser:
    """``beams_system.fuzz.Chooser`` on hypothesis draws (``st.data()``), so the property tests
    build their messages with the live fuzzer's builders and hypothesis shrinks them field by
    field. Floats come from ``st.floats()``: NaN, ±Inf, ±1.8e308, subnormals, signed zeros."""

    def __init__(self, data) -> None:
        from hypothesis import strategies as st

        self._data, self._st = data, st

    def integer(self, lo: int, hi: int) -> int:
        return self._data.draw(self._st.integers(lo, hi))

    def number(self) -> float:
        return self._data.draw(self._st.floats())

    def finite(self) -> float:
        return self._data.draw(self._st.floats(allow_nan=False, allow_infinity=False))

    def uniform(self, lo: float, hi: float) -> float:
        return self._data.draw(self._st.floats(lo, hi))

    def pick(self, options):
        return self._data.draw(self._st.sampled_from(options))

    def chance(self) -> bool:
        return self._data.draw(self._st.booleans())

    def text(self) -> str:
        return self._data.draw(self._st.text(max_size=40))

    def binary(self, max_size: int) -> bytes:
        return self._data.draw(self._st.binary(max_size=max_size))
