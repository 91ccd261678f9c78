"""One supervised node process: start, forward its log lines with a prefix, restart per policy,
stop with escalating signals.

Each child runs in its own session (process group), so a stop reaches the node and anything it
spawned, and nothing is left orphaned. Stop order: SIGINT (the node's clean path), then SIGTERM,
then SIGKILL, each after its deadline; a node still running after the SIGINT deadline is first
asked for its threads' stacks (SIGUSR1), so the log says where it was stuck. After a SIGKILL --
ours or anyone's -- FastDDS leaves shared-memory segments in /dev/shm; the supervisor cleans them
(``fastdds shm clean``) once the run's processes have stopped.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, TextIO

from .system_file import NodeSpec


@dataclass
class NodeRecord:
    """What the report says about one node."""

    name: str
    starts: int = 0
    restarts: int = 0
    exit_code: int | None = None
    exit_codes: list[int] = field(default_factory=list)
    gave_up: bool = False
    stopped_by_us: bool = False
    downtime_s: float = 0.0


class ManagedProcess:
    """A node process under supervision (not thread-safe: driven by the supervisor loop)."""

    def __init__(self, spec: NodeSpec, env: dict[str, str], out: TextIO = sys.stdout,
                 log_file: TextIO | None = None, clock: Callable[[], float] = time.monotonic,
                 on_killed: Callable[[], None] | None = None) -> None:
        self.spec = spec
        self.env = env
        self.out = out
        self.log_file = log_file
        self.clock = clock
        self.on_killed = on_killed
        self.record = NodeRecord(spec.fqn)
        self.proc: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        self._restart_at: float | None = None
        self._down_since: float | None = None
        self._write_lock = threading.Lock()
        self.prefix = f'[{spec.fqn.lstrip("/")}] '

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        self.proc = subprocess.Popen(self.spec.argv(), env=self.env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, text=True, bufsize=1)
        self.record.starts += 1
        if self._down_since is not None:
            self.record.downtime_s += self.clock() - self._down_since
            self._down_since = None
        self._reader = threading.Thread(target=self._forward, args=(self.proc,), daemon=True)
        self._reader.start()

    def _forward(self, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self._emit(line.rstrip('\n'))

    def _emit(self, line: str) -> None:
        with self._write_lock:
            self.out.write(self.prefix + line + '\n')
            self.out.flush()
            if self.log_file is not None:
                self.log_file.write(self.prefix + line + '\n')

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def supervise(self, stopping: bool) -> None:
        """Called periodically: notice an exit and apply the restart policy."""
        if self.proc is None:
            return
        code = self.proc.poll()
        now = self.clock()
        if code is not None and self._restart_at is None and not self.record.gave_up \
                and self._down_since is None:
            self._join_reader()
            self.record.exit_code = code
            self.record.exit_codes.append(code)
            self._down_since = now
            if code == -signal.SIGKILL and self.on_killed is not None:
                self.on_killed()
            policy = self.spec.restart
            wants = policy.policy == 'always' or (policy.policy == 'on-failure' and code != 0)
            if stopping or not wants:
                self._emit(f'exited with code {code}')
                self.record.gave_up = not stopping and code != 0
                return
            if self.record.restarts >= policy.max_restarts:
                self._emit(f'exited with code {code}; restart limit {policy.max_restarts} '
                           f'reached, giving up')
                self.record.gave_up = True
                return
            delay = min(policy.backoff_s * (2 ** self.record.restarts), policy.backoff_max_s)
            self._emit(f'exited with code {code}; restarting in {delay:.2f} s '
                       f'({self.record.restarts + 1}/{policy.max_restarts})')
            self._restart_at = now + delay
        if self._restart_at is not None and now >= self._restart_at and not stopping:
            self._restart_at = None
            self.record.restarts += 1
            self.start()
            self._emit(f'restarted (pid {self.pid}, restart {self.record.restarts})')

    def stop(self, sigint_timeout_s: float = 5.0, sigterm_timeout_s: float = 3.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL the process group; return the exit code."""
        self._restart_at = None
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.record.stopped_by_us = True
            for sig, timeout in ((signal.SIGINT, sigint_timeout_s),
                                 (signal.SIGTERM, sigterm_timeout_s), (signal.SIGKILL, 5.0)):
                self._signal_group(sig)
                try:
                    self.proc.wait(timeout=timeout)
                    break
                except subprocess.TimeoutExpired:
                    self._emit(f'did not stop on {signal.Signals(sig).name} within {timeout} s')
                    if sig == signal.SIGINT:
                        self._dump_stacks()
            if self.proc.returncode == -signal.SIGKILL and self.on_killed is not None:
                self.on_killed()
            self.record.exit_code = self.proc.returncode
            self.record.exit_codes.append(self.proc.returncode)
        self._signal_group(signal.SIGKILL, quiet=True)  # reap anything the node left behind
        self._join_reader()
        if self._down_since is not None:
            self.record.downtime_s += self.clock() - self._down_since
            self._down_since = None
        return self.proc.returncode

    def _dump_stacks(self, wait_s: float = 0.5) -> None:
        """Ask a stuck node where it is stuck: our node processes print every thread's stack on
        SIGUSR1 (``interfaces_py.runner.dump_stacks_on_sigusr1``) into the log this process
        forwards. Only sent to a process that catches it (``SigCgt`` in /proc): for any other
        program, such as a driver of the user's, SIGUSR1 would be a kill."""
        if not catches_signal(self.proc.pid, signal.SIGUSR1):
            return
        self._emit('its threads\' stacks (SIGUSR1) follow')
        try:
            os.kill(self.proc.pid, signal.SIGUSR1)
            self.proc.wait(timeout=wait_s)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass

    def _signal_group(self, sig: int, quiet: bool = False) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass
        except PermissionError as exc:  # pragma: no cover - not expected for our own children
            if not quiet:
                self._emit(f'cannot signal process group: {exc}')

    def _join_reader(self) -> None:
        if self._reader is not None:
            self._reader.join(timeout=2.0)
            self._reader = None


def catches_signal(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (Linux: the ``SigCgt`` mask of
    /proc/<pid>/status); False when that cannot be read."""
    try:
        with open(f'/proc/{pid}/status') as status:
            for line in status:
                if line.startswith('SigCgt:'):
                    return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except (OSError, ValueError, IndexError):
        pass
    return False


def clean_fastdds_shm(out: TextIO = sys.stdout) -> bool:
    """Run ``fastdds shm clean`` (removes segments of dead participants); True on success."""
    exe = os.path.join(os.path.dirname(sys.executable), 'fastdds')
    if not os.path.exists(exe):
        out.write('[beams-system] fastdds tool not found; /dev/shm not cleaned\n')
        return False
    result = subprocess.run([exe, 'shm', 'clean'], capture_output=True, text=True, timeout=30)
    # Its report ("3 zombie ports cleaned", ...) on the same line, for the log.
    counts = '; '.join(line.strip() for line in result.stdout.splitlines() if 'cleaned' in line)
    out.write(f'[beams-system] fastdds shm clean: exit {result.returncode}'
              + (f' ({counts})' if counts else '') + '\n')
    return result.returncode == 0
