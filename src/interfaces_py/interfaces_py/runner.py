"""The one ``main()`` body of every node process.

Measured on this machine (DESIGN.md section 1): rclpy's default signal handlers make a node exit 1
or -2 with tracebacks; initialising with ``SignalHandlerOptions.NO`` and turning SIGINT/SIGTERM into
a stop request checked by the spin loop gives a clean stop (exit 0) every time, provided the spin
loop returns to Python regularly (a node with no timer would otherwise sleep in C through the
signal). A ``ConfigError`` at start-up (or raised
from a callback) is reported as one clear line and the process exits 2, so the orchestrator can
tell a configuration problem from a crash.
"""

from __future__ import annotations

import faulthandler
import signal
import sys

from .errors import ConfigError

EXIT_CONFIG_ERROR = 2


class _StopRequest:
    """Set by SIGINT/SIGTERM, checked by the spin loop. The handler must not raise: an exception
    thrown from a signal handler can land inside rclpy's message conversion (a RuntimeError in
    take_message, exit 1) instead of in our loop."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum, frame) -> None:  # noqa: ARG002 - signal handler signature
        self.signal = signum


def lazy_main(module: str, class_name: str):
    """A node executable's ``main(args=None)`` (setup.py console_scripts) that installs the stop
    handler *before* it imports the node's module. Importing rclpy, numpy and scipy takes a
    second or more; a SIGINT in that time used to end the process with a KeyboardInterrupt
    traceback from inside an import (exit -2), which the orchestrator counts as a failed node.
    Now it is a clean stop: exit 0, no node built."""

    def main(args=None) -> None:
        stop = stop_on_signals()
        dump_stacks_on_sigusr1()
        import importlib

        node_cls = getattr(importlib.import_module(module), class_name)
        run_node(node_cls, args, stop=stop)

    main.__doc__ = f'Run {module}.{class_name} as a node process.'
    main.node_module, main.node_class_name = module, class_name   # for inprocess.node_class
    return main


def run_node(node_cls, args=None, stop: '_StopRequest | None' = None, **node_kwargs) -> None:
    """Initialise rclpy, build ``node_cls(**node_kwargs)``, spin it until interrupted, clean up.
    ``stop``: the stop request installed before the imports (``lazy_main``); a stop already
    requested means no node is built."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    if stop is None:
        stop = stop_on_signals()
        dump_stacks_on_sigusr1()
    if stop.signal is not None:       # stopped while the node's modules were being imported
        sys.exit(0)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    code = 0
    try:
        node = node_cls(**node_kwargs)
        executor = make_executor()
        executor.add_node(node)
        # Back in Python at least every 100 ms: with rclpy's own signal handling switched off, a
        # wait with no timer due blocks in C and a Python signal handler would never get to run.
        while rclpy.ok() and stop.signal is None:
            spin_for(executor, 0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        name = node.get_name() if node is not None else node_cls.__name__
        rclpy.logging.get_logger(name).fatal(f'configuration error: {exc}')
        print(f'[{name}] configuration error: {exc}', file=sys.stderr, flush=True)
        code = EXIT_CONFIG_ERROR
    finally:
        shut_down(node, executor)
    sys.exit(code)


EXECUTOR_ENV = 'BEAMS_EXECUTOR'


def make_executor(context=None):
    """The executor a process spins: rclpy's EventsExecutor (``BEAMS_EXECUTOR=events``, the
    default) or its SingleThreadedExecutor (``BEAMS_EXECUTOR=single``).

    Why the events executor: the SingleThreadedExecutor rebuilds its wait set in Python for every
    callback, a quarter to a third of each node's CPU at ~100 callbacks/s; measured on the default
    system (bench/bench_load.py, README "Performance") the events executor cuts the node processes'
    CPU by a third and the bearings -> pose latency with it. It is marked experimental in Jazzy,
    and it cannot pass a subscription's MessageInfo (rclpy 7.1.6: a callback taking (msg, info)
    fails inside the executor): no callback of this project takes one. The in-process tests spin
    the same nodes on a SingleThreadedExecutor, so both executors run the same code."""
    import os

    from rclpy.executors import SingleThreadedExecutor

    choice = os.environ.get(EXECUTOR_ENV, 'events')
    if choice not in ('events', 'single'):
        raise ConfigError(f'environment {EXECUTOR_ENV}={choice!r}: expected events or single')
    if choice == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:                      # an rclpy without it
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin_for(executor, seconds: float) -> None:
    """Run ``executor``'s callbacks for ``seconds``, then return.

    Why not a loop of ``spin_once``: each ``spin_once`` call handles one callback and returns to
    Python (the loop, ``rclpy.ok()``, the executor's own set-up per call); measured on this
    machine (README, "Where the live CPU goes") that is ~40–60 µs per message on the events
    executor. ``spin_until_future_complete`` with a future that never completes stays inside the
    executor until the timeout, handling every callback due meanwhile. A fresh future per call:
    the executor adds a done-callback to it each time."""
    from rclpy.task import Future

    executor.spin_until_future_complete(Future(), timeout_sec=seconds)


def stop_on_signals() -> '_StopRequest':
    """SIGINT/SIGTERM set the returned request's ``signal`` (a flag the spin loop polls: the
    handler never raises, an exception from a handler could land inside rclpy)."""
    stop = _StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    return stop


STACK_DUMP_SIGNAL = signal.SIGUSR1


def dump_stacks_on_sigusr1() -> None:
    """SIGUSR1 prints every thread's Python stack to stderr, from C, so it works while the main
    thread is stuck inside the middleware. The orchestrator sends it to a node that did not stop
    on SIGINT in time, before it escalates: the log then says where the node was stuck."""
    faulthandler.register(STACK_DUMP_SIGNAL, file=sys.stderr, all_threads=True, chain=False)


def shut_down(node=None, executor=None) -> None:
    """The end of a node process: ignore further SIGINT/SIGTERM (a second Ctrl-C must not
    interrupt the teardown), stop the executor, destroy ``node`` if there is one, shut rclpy
    down. The executor goes first: the EventsExecutor holds every subscription of its nodes "in
    use", so ``destroy_node`` alone only defers their destruction, and the node's DDS entities
    lived on until the interpreter's exit tore the executor down (measured: the node still in
    the graph 5 s after ``destroy_node``; tests/unit/test_runner.py)."""
    import rclpy

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
