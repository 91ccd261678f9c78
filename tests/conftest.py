"""Test harness: one ROS_DOMAIN_ID per test run, localhost-only discovery, a private rclpy Context
per test (rclpy's own tests do the same) with an executor built on it and a teardown that always
shuts down."""

from __future__ import annotations

import os
import random
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'tests'))

# Set before rclpy is imported anywhere in the run: DDS must stay on loopback, and parallel runs on
# one machine must not cross-talk (ROS_DOMAIN_ID 0..232 is valid; 233 overflows the port formula).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'BEAMS_TEST_DOMAIN_ID' not in os.environ:
    os.environ['BEAMS_TEST_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 232))
# A fresh seed per run for the randomised tests (random site, fuzzing), printed in the header;
# set BEAMS_TEST_RANDOM_SEED to replay a run. Workers inherit it, so they collect the same tests.
os.environ.setdefault('BEAMS_TEST_RANDOM_SEED', str(random.SystemRandom().randrange(1000, 10 ** 6)))
# pytest-xdist workers (gw0, gw1, ...) inherit the run's id: each takes the next one, so the
# workers of one run do not see each other's nodes either.
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0').lstrip('gw') or 0)
os.environ['ROS_DOMAIN_ID'] = str(1 + (int(os.environ['BEAMS_TEST_DOMAIN_ID']) - 1 + _WORKER)
                                  % 232)
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='beams-test-roslog-'))


def pytest_report_header(config):
    return (f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]} (+1 per worker) '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
            f'BEAMS_TEST_RANDOM_SEED={os.environ["BEAMS_TEST_RANDOM_SEED"]}')


@pytest.fixture(autouse=True)
def _no_orchestrator_outlives_its_test():
    """Stop the orchestrator subprocesses a test left running (it failed before stopping them)."""
    yield
    from helpers import stop_orchestrators
    stop_orchestrators()


@pytest.fixture
def domain_id() -> int:
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture
def ros_context(domain_id):
    """A private, initialised rclpy Context; always shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def executor(ros_context):
    """A SingleThreadedExecutor on the test's context; nodes added to it are destroyed after."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()


@pytest.fixture
def make_node(ros_context, executor):
    """Build a node on the test context and add it to the executor: make_node(Cls, **params)."""
    from rclpy.parameter import Parameter

    def _make(cls, *, name_kwargs: dict | None = None, **params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        node = cls(context=ros_context, parameter_overrides=overrides, **(name_kwargs or {}))
        executor.add_node(node)
        return node

    return _make
