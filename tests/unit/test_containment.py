"""The callback guard of interfaces_py.containment (issue 15): counts, throttles, passes decisions."""

from __future__ import annotations

import inspect

import pytest

from interfaces_py.containment import CallbackGuard, ContainedNode, describe_input
from interfaces_py.diagnostics import ERROR, OK, WARN
from interfaces_py.errors import ConfigError


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _guard():
    lines: list[str] = []
    clock = Clock()
    return CallbackGuard(lines.append, throttle_s=5.0, clock=clock), lines, clock


def test_an_exception_is_counted_logged_with_its_input_and_contained():
    guard, lines, _ = _guard()

    def cb(msg):
        return 1 / msg

    wrapped = guard.wrap(cb, 'odom')
    assert wrapped(2) == 0.5
    assert wrapped(0) is None                    # contained: the input is dropped
    assert guard.counts == {'odom': 1} and guard.total == 1
    (line,) = lines
    assert 'internal error in callback odom' in line and 'ZeroDivisionError' in line
    assert 'input: 0' in line and 'Traceback' in line


def test_logging_is_throttled_per_callback_but_every_error_counted():
    guard, lines, clock = _guard()
    bad = guard.wrap(lambda m: 1 / 0, 'odom')
    other = guard.wrap(lambda m: [][1], 'beams/bearings')
    for _ in range(10):
        bad(None)
    other(None)                                  # another callback is not hidden by the flood
    assert guard.counts == {'odom': 10, 'beams/bearings': 1}
    assert len(lines) == 2
    clock.t = 6.0
    bad(None)
    assert len(lines) == 3 and '[9 more in this callback since the last report]' in lines[-1]


def test_signature_kept_for_rclpy_arity_detection():
    guard, _, _ = _guard()

    def with_info(msg, info):
        return None

    def msg_only(msg):
        return None

    # rclpy binds one argument, then two, to decide whether to pass the message info
    inspect.signature(guard.wrap(msg_only, 'a')).bind(object())
    with pytest.raises(TypeError):
        inspect.signature(guard.wrap(with_info, 'b')).bind(object())
    inspect.signature(guard.wrap(with_info, 'b')).bind(object(), object())


def test_decisions_pass_through():
    """A ConfigError from a callback is a deliberate stop (exit 2 by the runner); KeyboardInterrupt
    is the stop request: neither is contained."""
    guard, lines, _ = _guard()

    def refuse(msg):
        raise ConfigError('beacon id 1 is already used')

    def interrupt(msg):
        raise KeyboardInterrupt

    with pytest.raises(ConfigError):
        guard.wrap(refuse, 'x')(None)
    with pytest.raises(KeyboardInterrupt):
        guard.wrap(interrupt, 'x')(None)
    assert guard.total == 0 and not lines


def test_on_error_value_and_diagnostics_report():
    guard, _, _ = _guard()
    wrapped = guard.wrap(lambda params: 1 / 0, 'parameters:on_set',
                         on_error=lambda exc, args: ('refused', type(exc).__name__, args))
    assert wrapped([1]) == ('refused', 'ZeroDivisionError', ([1],))
    values: dict = {'dropped_total': 0}
    level, message = guard.report(WARN, 'tracking', values)
    assert level == ERROR and message.startswith('internal error in callbacks (1, last: '
                                                 'parameters:on_set: ZeroDivisionError')
    assert message.endswith('; tracking')
    assert values['internal_error'] == 1 and values['internal_error.parameters:on_set'] == 1
    clean, _, _ = _guard()
    values = {}
    assert clean.report(OK, 'ok', values) == (OK, 'ok') and values == {'internal_error': 0}


def test_describe_input_bounds_a_point_cloud():
    from sensor_msgs.msg import PointCloud2

    msg = PointCloud2(width=1000, data=bytes(100_000))
    text = describe_input(msg)
    assert 'width=1000' in text and '100000 bytes' in text and len(text) < 1000


def test_every_node_of_the_system_is_contained():
    from beams_beacons.beacon_node import BeaconNode
    from beams_sensor.sensor_node import TurretSensorNode
    from beams_system.monitor import SystemMonitor
    from irlps_receivers.receivers_node import ReceiversNode
    from localization.localization_node import LocalizationNode
    from robot_sim.robot_sim_node import RobotSimNode

    for cls in (BeaconNode, TurretSensorNode, ReceiversNode, LocalizationNode, RobotSimNode,
                SystemMonitor):
        assert issubclass(cls, ContainedNode), cls
