"""Issue 15, containment: an unexpected exception inside a callback of a real node, delivered over
real DDS by the executor, never ends the node. It is counted under ``internal_error`` in the
node's /diagnostics at ERROR level, logged once with the message that caused it (throttled), the
message is dropped and the node goes on (the next messages are fused)."""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Log
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from helpers import Collector, params_from_file, spin_until
from interfaces_py import frames, qos, topics
from interfaces_py.conversions import fill_pose, seconds_to_stamp
from interfaces_py.diagnostics import ERROR

from pathlib import Path

CONFIG = Path(__file__).resolve().parents[2] / 'config'
MARK_X = 0.123          # the odometry messages the injected fault fires on


def _odom(t: float, x: float) -> Odometry:
    m = Odometry()
    m.header.stamp = seconds_to_stamp(t)
    m.header.frame_id, m.child_frame_id = frames.ODOM, frames.BASE_LINK
    fill_pose(m.pose.pose, x, 0.0, 0.0)
    return m


def _status(diags: Collector, name: str):
    for arr in reversed(diags.messages):
        for st in arr.status:
            if st.name == name:
                return st
    return None


def test_exception_in_a_subscription_is_contained_counted_and_logged_once(ros_context, executor,
                                                                          make_node):
    from localization.localization_node import LocalizationNode

    p = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
    p.update(diagnostics_period_s=0.1)
    loc = make_node(LocalizationNode, **p)
    probe = Node('containment_probe', context=ros_context)
    executor.add_node(probe)
    pub = probe.create_publisher(Odometry, topics.ODOM, qos.SENSOR_PUB)
    diags, logs = Collector(), Collector()
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    probe.create_subscription(Log, '/rosout', lambda m: logs(m) if m.name == 'localization'
                              else None, QoSProfile(depth=100,
                                                    reliability=ReliabilityPolicy.RELIABLE))
    spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0, 'odom matched')

    real = loc.core.add_odometry

    def faulty(t, x, y, yaw):        # a bug deep in the filter, for some messages only
        if math.isclose(x, MARK_X):
            raise RuntimeError('injected fault')
        return real(t, x, y, yaw)

    loc.core.add_odometry = faulty
    clock = probe.get_clock()

    def send(x: float) -> None:
        pub.publish(_odom(clock.now().nanoseconds * 1e-9, x))

    accepted = lambda: loc.core.counters().get('odometry', {}).get('accepted', 0)  # noqa: E731
    send(0.0)
    spin_until(executor, lambda: accepted() == 1, 5.0, 'a first odometry fused')
    for k in range(5):
        send(MARK_X)
        spin_until(executor, lambda: loc.callback_guard.total == k + 1, 5.0,
                   f'fault {k + 1} contained')      # spin_once would raise were it not
    for k in range(3):
        send(0.01 * (k + 1))
        spin_until(executor, lambda: accepted() == 2 + k, 5.0, 'odometry fused after the faults')
    assert loc.callback_guard.counts == {'odom': 5}

    name = '/localization: pose'
    spin_until(executor, lambda: (st := _status(diags, name)) is not None and
               {kv.key: kv.value for kv in st.values}.get('internal_error') == '5', 5.0,
               'diagnostics reporting the internal errors')
    st = _status(diags, name)
    values = {kv.key: kv.value for kv in st.values}
    assert st.level == bytes([ERROR]), st
    assert values['internal_error.odom'] == '5'
    assert 'RuntimeError: injected fault' in values['internal_error.last']
    assert st.message.startswith('internal error in callbacks (5')
    spin_until(executor, lambda: any('internal error in callback odom' in m.msg
                                     for m in logs.messages), 5.0, 'the log line')
    lines = [m.msg for m in logs.messages if 'internal error in callback odom' in m.msg]
    assert len(lines) == 1, lines                    # 5 faults within the throttle period
    assert f'x={MARK_X}' in lines[0] and 'RuntimeError: injected fault' in lines[0]
    assert lines[0].count('Traceback') == 1


def test_exception_in_a_timer_and_a_parameter_callback_is_contained(ros_context, executor,
                                                                    make_node):
    """Any node, any callback: a timer and a parameter callback added to the turret sensor node
    raise; the parameter change is refused with the reason, the node goes on and reports."""
    from beams_sensor.sensor_node import TurretSensorNode

    turret = make_node(TurretSensorNode, source='edges', diagnostics_period_s=0.1)
    probe = Node('containment_probe2', context=ros_context)
    executor.add_node(probe)
    diags = Collector()
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    ticks = []

    def faulty_timer():
        ticks.append(1)
        raise ValueError('timer fault')

    def faulty_parameters(params):
        raise KeyError('parameter fault')

    turret.create_timer(0.05, faulty_timer)
    turret.add_on_set_parameters_callback(faulty_parameters)
    spin_until(executor, lambda: len(ticks) >= 3, 5.0, 'the faulty timer running on')
    client = probe.create_client(SetParameters, f'/{turret.get_name()}/set_parameters')
    spin_until(executor, lambda: client.service_is_ready(), 10.0, 'parameter service')
    req = SetParameters.Request(parameters=[ParameterMsg(
        name='reflection_rate', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=0.1))])
    future = client.call_async(req)
    spin_until(executor, future.done, 10.0, 'the set_parameters response')
    (result,) = future.result().results
    assert not result.successful and 'internal error: KeyError' in result.reason
    assert turret.fault['reflection_rate'] == 0.0           # refused: nothing changed
    counts = turret.callback_guard.counts
    assert counts['parameters:on_set'] == 1 and counts['timer:faulty_timer'] >= 3

    name = f'{turret.get_name()}: BeAMS turret'

    def reported() -> dict:
        st = _status(diags, name)
        return {} if st is None or st.level != bytes([ERROR]) else \
            {kv.key: kv.value for kv in st.values}
    spin_until(executor, lambda: reported().get('internal_error.parameters:on_set') == '1',
               5.0, 'diagnostics at ERROR counting the parameter fault')
    values = reported()
    assert int(values['internal_error']) >= 4 and int(values['internal_error.timer:faulty_timer'])
    assert values['internal_error.parameters:on_set'] == '1'
