"""Parameters and the scenario file: bad values are refused with the parameter / key named."""

import textwrap

import pytest
import yaml

from interfaces_py.errors import ConfigError
from interfaces_py.scenario import load_scenario

from pathlib import Path

DEFAULT = Path(__file__).resolve().parents[2] / 'config' / 'scenario_default.yaml'


def test_default_scenario_loads():
    sc = load_scenario(DEFAULT)
    assert [b.id for b in sc.beacons] == [1, 2, 3, 4]
    assert [b.code_index for b in sc.beacons] == [1, 2, 3, 4]
    assert len(sc.receivers) == 5
    assert sc.trajectory.speed_mps == 0.5
    assert sc.emitter_height_m == 0.5
    assert sc.noise['odometry']['linear_std_per_m'] == 0.01


def _write(tmp_path, mutate):
    doc = yaml.safe_load(DEFAULT.read_text())
    mutate(doc)
    p = tmp_path / 'scenario.yaml'
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.mark.parametrize('mutate, message', [
    (lambda d: d['trajectory'].update(speed_mps=-0.5), r'trajectory.speed_mps: must be > 0'),
    (lambda d: d['trajectory'].update(sped=1), r'trajectory.sped: unknown key'),
    (lambda d: d['beacons'][1].update(id=1), r'beacons\[1\].id: duplicate id 1'),
    (lambda d: d['beacons'][0].update(x='left'), r'beacons\[0\].x: must be a finite number'),
    (lambda d: d['receivers'][2].pop('z'), r'receivers\[2\].z: missing required key'),
    (lambda d: d['trajectory']['waypoints'].append([5.0, 1.0]),
     r'trajectory.waypoints\[6\]: \[5.0, 1.0\] is outside the table'),
    (lambda d: d['noise']['odometry'].update(linear_std_per_m=-1),
     r'noise.odometry.linear_std_per_m: must be >= 0'),
    (lambda d: d['beams'].update(n_codes=3), r'beacons\[3\].code_index: must be <= beams.n_codes'),
    (lambda d: d.update(sensors={'beams': 'yes'}), r'sensors.beams: must be true or false'),
    (lambda d: d['robot']['emitter_offset'].update(z=3.5),
     r'robot.emitter_offset.z: emitter at 3.5 m must be below every receiver'),
])
def test_bad_scenario_refused_with_key(tmp_path, mutate, message):
    path = _write(tmp_path, mutate)
    with pytest.raises(ConfigError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_missing_and_invalid_scenario_files(tmp_path):
    with pytest.raises(ConfigError, match='scenario file not found'):
        load_scenario(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('beacons: [\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_scenario(bad)


# -- parameters (need a node, but no DDS traffic) ------------------------------------------------

class _ParamNode:
    """Builds a bare rclpy node with overrides on a private context."""

    def __init__(self, ros_context, **overrides):
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        self.node = Node('param_test', context=ros_context,
                         parameter_overrides=[Parameter(k, value=v) for k, v in
                                              overrides.items()])


def test_declare_accepts_int_for_float_and_checks_range(ros_context):
    from interfaces_py.params import declare

    n = _ParamNode(ros_context, rate_hz=50).node
    assert declare(n, 'rate_hz', 10.0, 'rate', min_value=1.0) == 50.0
    assert isinstance(declare(n, 'other', 2.5, 'x'), float)
    n2 = _ParamNode(ros_context, rate_hz=0.5).node
    with pytest.raises(ConfigError, match=r'param_test.rate_hz: 0.5 is below the minimum 1.0'):
        declare(n2, 'rate_hz', 10.0, 'rate', min_value=1.0)
    n.destroy_node()
    n2.destroy_node()


@pytest.mark.parametrize('default, given, message', [
    (1.0, 'fast', r"expected float, got string 'fast'"),
    (True, 1, r'expected bool, got integer 1'),
    (3, 2.5, r'expected integer, got float 2.5'),
    ([1.0, 2.0], ['a'], r'expected list of float'),
    ('simulate', 'dream', r"'dream' is not one of \['simulate', 'edges'\]"),
])
def test_declare_refuses_wrong_types(ros_context, default, given, message):
    from interfaces_py.params import declare

    n = _ParamNode(ros_context, p=given).node
    choices = ['simulate', 'edges'] if isinstance(default, str) else None
    with pytest.raises(ConfigError, match=message):
        declare(n, 'p', default, 'a parameter', choices=choices)
    n.destroy_node()


def test_reject_unknown_names_the_typo(ros_context):
    from interfaces_py.params import declare, reject_unknown

    n = _ParamNode(ros_context, rate_hz=5.0, rate_hzz=6.0).node
    declare(n, 'rate_hz', 1.0, 'rate')
    with pytest.raises(ConfigError, match=r'unknown parameter\(s\) rate_hzz \(a typo\?\). '
                                          r'Known parameters: rate_hz'):
        reject_unknown(n)
    n.destroy_node()


def test_multi_robot_section_and_slots(tmp_path):
    def mutate(d):
        d['robots'] = {
            '/robot1': {'initial_pose': {'x': 0.5, 'y': 0.5, 'yaw': 0.0},
                        'trajectory': {'speed_mps': 0.5, 'waypoints': [[0.5, 0.5], [2.5, 0.5]]}},
            '/robot2': {'initial_pose': {'x': 2.5, 'y': 1.5, 'yaw': 3.14},
                        'emitter_offset': {'x': 0.05, 'y': 0.0, 'z': 0.45},
                        'trajectory': {'speed_mps': 0.4, 'waypoints': [[2.5, 1.5], [0.5, 1.5]]}},
        }
        d['irlps_slots'] = {'slot_s': 0.05, 'order': ['/robot1', '/robot2']}
    sc = load_scenario(_write(tmp_path, mutate))
    assert sc.robot('/robot2').trajectory.speed_mps == 0.4
    assert sc.robot('robot2').emitter_offset.z == 0.45
    assert sc.robot('/robot1').turret_offset.z == 0.35       # inherited from robot:
    assert sc.irlps_slots.order == ('/robot1', '/robot2')
    with pytest.raises(ConfigError, match='no robot for namespace /robot3'):
        sc.robot('/robot3')
    # a single-robot scenario serves any namespace with its top-level robot
    assert load_scenario(DEFAULT).robot('/').trajectory.speed_mps == 0.5


def test_slot_order_must_name_robots(tmp_path):
    def mutate(d):
        d['irlps_slots'] = {'slot_s': 0.05, 'order': ['/robotX']}
    with pytest.raises(ConfigError, match=r"irlps_slots.order\[0\]: '/robotX' is not a robot"):
        load_scenario(_write(tmp_path, mutate))
