"""Fault table row 9 (issue 6): bad configuration is refused at start with a message naming the
parameter or key -- for every node (through its shipped parameter file with one fault in it),
the system file and the scenario file. The process-level exit code 2 of each node is in
tests/unit/test_bad_config_processes.py.

The node cases build the node in-process on a private context (no DDS traffic is needed: the
checks run in the constructor), loading a copy of its shipped params file that has one fault:
a wrong type, an out-of-range value, an unknown key (typo), or a missing file.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from interfaces_py.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'

# node -> (module, class, shipped params file, section of the file, ROS node name)
NODES = {
    'beacon_node': ('beams_beacons.beacon_node', 'BeaconNode', 'beacons.yaml', '/**/beacon_1',
                    'beacon_1'),
    'turret_sensor_node': ('beams_sensor.sensor_node', 'TurretSensorNode', 'turret_sensor.yaml',
                           '/**/turret_sensor_node', 'turret_sensor_node'),
    'receivers_node': ('irlps_receivers.receivers_node', 'ReceiversNode', 'irlps_receivers.yaml',
                       '/**/irlps_receivers', 'irlps_receivers'),
    'localization_node': ('localization.localization_node', 'LocalizationNode',
                          'localization.yaml', '/**/localization', 'localization'),
    'robot_sim_node': ('robot_sim.robot_sim_node', 'RobotSimNode', 'robot_sim.yaml',
                       '/**/robot_sim', 'robot_sim'),
}
# the system file passes scenario_file to these (system_default.yaml: scenario: true)
WITH_SCENARIO = {'localization_node', 'robot_sim_node'}


def write_params(tmp_path: Path, node: str, change: dict, drop: tuple = ()) -> Path:
    """A copy of the node's shipped params file with ``change`` applied to its section."""
    _, _, fname, section, _ = NODES[node]
    doc = yaml.safe_load((CONFIG / fname).read_text())
    params = doc.setdefault(section, {}).setdefault('ros__parameters', {})
    if node in WITH_SCENARIO:
        params.setdefault('scenario_file', str(SCENARIO))
    params.update(change)
    for key in drop:
        params.pop(key, None)
    path = tmp_path / f'{node}.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def build(ros_context, node: str, path: Path):
    import importlib

    module, cls, _, _, name = NODES[node]
    node_cls = getattr(importlib.import_module(module), cls)
    return node_cls(context=ros_context, cli_args=['--ros-args', '-r', f'__node:={name}',
                                                   '--params-file', str(path)])


@pytest.mark.parametrize('node', sorted(NODES))
def test_shipped_params_file_starts(ros_context, tmp_path, node):
    """The control: the unchanged shipped file builds the node (so each refusal below is caused
    by its one fault)."""
    n = build(ros_context, node, write_params(tmp_path, node, {}))
    n.destroy_node()


CASES = [
    # beacon_node
    ('beacon_node', 'wrong type', {'id': 'one'}, r'/beacon_1\.id: expected integer, got string'),
    ('beacon_node', 'out of range', {'power': -1.0},
     r'/beacon_1\.power: -1\.0 is below the minimum'),
    ('beacon_node', 'out of range', {'clock_drift_ppm': 5000.0},
     r'/beacon_1\.clock_drift_ppm: 5000\.0 is above the maximum 1000'),
    ('beacon_node', 'typo', {'positon': [0.0, 0.0, 0.35]},
     r'/beacon_1: unknown parameter\(s\) positon \(a typo\?\)'),
    ('beacon_node', 'bad value', {'position': [1.0, 2.0]},
     r'beacon_1\.position must be 3 finite numbers'),
    ('beacon_node', 'bad value', {'code_index': 7}, r'beacon_1\.code_index: C_7 does not exist'),
    ('beacon_node', 'bad value', {'initial_phase': 1.0},
     r'beacon_1\.initial_phase: 1\.0 s is not in \[0, code period'),
    # turret_sensor_node
    ('turret_sensor_node', 'wrong type', {'timer_hz': 'fast'},
     r'turret_sensor_node\.timer_hz: expected float, got string'),
    ('turret_sensor_node', 'wrong type', {'ticks_per_turn': 62400.5},
     r'turret_sensor_node\.ticks_per_turn: expected integer, got float'),
    ('turret_sensor_node', 'out of range', {'tolerance_bits': 0.6},
     r'turret_sensor_node\.tolerance_bits: 0\.6 is above the maximum 0\.49'),
    ('turret_sensor_node', 'out of range', {'source': 'replay'},
     r"turret_sensor_node\.source: 'replay' is not one of"),
    ('turret_sensor_node', 'out of range', {'min_checksums': -1},
     r'turret_sensor_node\.min_checksums: -1 is below the minimum 0'),
    ('turret_sensor_node', 'wrong type', {'min_checksums': 1.5},
     r'turret_sensor_node\.min_checksums: expected integer, got float'),
    ('turret_sensor_node', 'typo', {'mount_zz': 0.3},
     r'turret_sensor_node: unknown parameter\(s\) mount_zz'),
    # receivers_node
    ('receivers_node', 'wrong type', {'rate_hz': 'fast'},
     r'irlps_receivers\.rate_hz: expected float, got string'),
    ('receivers_node', 'out of range', {'rate_hz': 0.0},
     r'irlps_receivers\.rate_hz: 0\.0 is below the minimum'),
    ('receivers_node', 'typo', {'rate_hzz': 5.0},
     r'irlps_receivers: unknown parameter\(s\) rate_hzz'),
    ('receivers_node', 'bad value', {'receiver_ids': [1, 2, 3]},
     r'irlps_receivers\.receiver_ids: expected 5 distinct ids'),
    ('receivers_node', 'bad value', {'main_receiver_id': 7},
     r'irlps_receivers\.main_receiver_id: 7 is not a receiver id \(1, 2, 3, 4, 5\)'),
    ('receivers_node', 'out of range', {'main_receiver_id': -2},
     r'irlps_receivers\.main_receiver_id: -2 is below the minimum -1'),
    # localization_node
    ('localization_node', 'wrong type', {'history_length': 'long'},
     r'localization\.history_length: expected float, got string'),
    ('localization_node', 'wrong type', {'use_beams': 1},
     r'localization\.use_beams: expected bool, got integer'),
    ('localization_node', 'out of range', {'mahalanobis_gate_probability': 1.5},
     r'localization\.mahalanobis_gate_probability: 1\.5 is above the maximum'),
    ('localization_node', 'typo', {'history_lenght': 2.0},
     r'localization: unknown parameter\(s\) history_lenght'),
    ('localization_node', 'bad value', {'process_noise_alphas': [1e-4, 1e-4, 1e-4, 1e-4]},
     r'localization\.process_noise_alphas: expected 5 numbers, got 4'),
    ('localization_node', 'bad value', {'map_frame': ''},
     r"localization\.map_frame: '' is not a frame id"),
    ('localization_node', 'bad value', {'receiver_ids': [1, 2],
                                        'receiver_positions_m': [0.0, 0.0, 3.0]},
     r'localization\.receiver_positions_m: expected 3 numbers \(x, y, z\) per receiver'),
    ('localization_node', 'bad value', {'receiver_ids': [1, 1],
                                        'receiver_positions_m': [0.0] * 6},
     r'localization\.receiver_ids: ids must be unique'),
    # robot_sim_node
    ('robot_sim_node', 'wrong type', {'rate_hz': 'fast'},
     r'robot_sim\.rate_hz: expected float, got string'),
    ('robot_sim_node', 'wrong type', {'publish_odom': 'yes'},
     r'robot_sim\.publish_odom: expected bool, got string'),
    ('robot_sim_node', 'out of range', {'rate_hz': 0.0},
     r'robot_sim\.rate_hz: 0\.0 is below the minimum 1\.0'),
    ('robot_sim_node', 'typo', {'rate': 50.0}, r'robot_sim: unknown parameter\(s\) rate \(a typo'),
]


@pytest.mark.parametrize('node, kind, change, message', CASES,
                         ids=[f'{c[0]}-{c[1]}-{next(iter(c[2]))}' for c in CASES])
def test_bad_parameter_is_refused_naming_it(ros_context, tmp_path, node, kind, change, message):
    path = write_params(tmp_path, node, change)
    with pytest.raises(ConfigError, match=message):
        build(ros_context, node, path)


def test_receivers_main_receiver_id_fixes_the_cell_main(ros_context, tmp_path):
    """The control of the main_receiver_id refusals: id 5 (the centre, Section VII) is receiver
    index 4 of the cell; -1 (default) leaves the best signal."""
    n = build(ros_context, 'receivers_node', write_params(tmp_path, 'receivers_node',
                                                          {'main_receiver_id': 5}))
    assert n.cell.main_receiver == 4
    assert n.cell.evaluate([0.3, 0.0, 0.5]).main_index.tolist() == [4]
    n.destroy_node()
    n = build(ros_context, 'receivers_node', write_params(tmp_path, 'receivers_node', {}))
    assert n.cell.main_receiver is None
    n.destroy_node()


@pytest.mark.parametrize('node, param, message', [
    ('receivers_node', 'hardware_file', r'no_such\.yaml: cannot read hardware file'),
    ('receivers_node', 'scenario_file', r'no_such\.yaml: scenario file not found'),
    ('localization_node', 'scenario_file',
     r'localization\.scenario_file: .*no_such\.yaml: scenario file not found'),
    ('robot_sim_node', 'scenario_file',
     r'robot_sim\.scenario_file: .*no_such\.yaml: scenario file not found'),
])
def test_missing_file_is_refused(ros_context, tmp_path, node, param, message):
    path = write_params(tmp_path, node, {param: str(tmp_path / 'no_such.yaml')})
    with pytest.raises(ConfigError, match=message):
        build(ros_context, node, path)


def test_robot_sim_without_scenario_names_the_parameter(ros_context, tmp_path):
    path = write_params(tmp_path, 'robot_sim_node', {}, drop=('scenario_file',))
    with pytest.raises(ConfigError, match=r'robot_sim\.scenario_file: required'):
        build(ros_context, 'robot_sim_node', path)


def _bad_file(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize('text, message', [
    ('detector_aera_mm2: 5.1\n', r'unknown key\(s\) detector_aera_mm2 \(a typo\?\)'),
    ('detector_area_mm2: big\n', r'detector_area_mm2'),
    ('detector_fov_half_angle_deg: 200.0\n', r'detector_fov_half_angle_deg'),
])
def test_bad_hardware_file_through_the_receivers_node(ros_context, tmp_path, text, message):
    hw = _bad_file(tmp_path, 'hw.yaml', text)
    path = write_params(tmp_path, 'receivers_node', {'hardware_file': str(hw)})
    with pytest.raises(ConfigError, match=message) as info:
        build(ros_context, 'receivers_node', path)
    assert str(hw) in str(info.value)


@pytest.mark.parametrize('node', ['localization_node', 'robot_sim_node'])
def test_bad_scenario_through_a_node_names_file_and_key(ros_context, tmp_path, node):
    doc = yaml.safe_load(SCENARIO.read_text())
    doc['trajectory']['speed_mps'] = 'fast'
    sc = _bad_file(tmp_path, 'sc.yaml', yaml.safe_dump(doc))
    path = write_params(tmp_path, node, {'scenario_file': str(sc)})
    with pytest.raises(ConfigError, match=r'scenario_file: .*sc\.yaml: trajectory\.speed_mps: '
                                          r'must be a finite number'):
        build(ros_context, node, path)


# ------------------------------------------------------------------------ scenario keys
def _scenario(tmp_path: Path, mutate) -> Path:
    doc = yaml.safe_load(SCENARIO.read_text())
    mutate(doc)
    return _bad_file(tmp_path, 'scenario.yaml', yaml.safe_dump(doc))


def _rename(d: dict, old: str, new: str) -> None:
    d[new] = d.pop(old)


# (tests/unit/test_interfaces_config.py has speed, trajectory typo, duplicate id, beacon x type,
# missing receiver z, waypoint outside, negative noise, code_index vs n_codes, sensors type and
# emitter height; these are the other keys)
@pytest.mark.parametrize('mutate, message', [
    (lambda d: _rename(d, 'trajectory', 'trajectroy'), r'^[^:]+: trajectroy: unknown key'),
    (lambda d: d['table'].update(x_max=-1.0), r'table: x_max must exceed x_min'),
    (lambda d: d['table'].update(x_mx=3.0), r'table\.x_mx: unknown key'),
    (lambda d: d['beams'].update(bit_period_s=2e-3), r'beams\.bit_period_s: must be < 0\.001'),
    (lambda d: d['beams'].update(n_codes='five'), r'beams\.n_codes: must be an integer'),
    (lambda d: d.update(beacons=[]), r'beacons: must be a non-empty list'),
    (lambda d: d['beacons'][0].update(clock_drift_ppm=2e4),
     r'beacons\[0\]\.clock_drift_ppm: must be <= 10000'),
    (lambda d: d['beacons'][0].update(code_index=0), r'beacons\[0\]\.code_index: must be >= 1'),
    (lambda d: d['beacons'][2].update(powr=0.1), r'beacons\[2\]\.powr: unknown key'),
    (lambda d: d['receivers'][0].update(z=0.0), r'receivers\[0\]\.z: must be > 0'),
    (lambda d: d['receivers'][0].update(id=-3), r'receivers\[0\]\.id: must be >= 0'),
    (lambda d: d.update(receivers={'id': 1}), r'receivers: must be a list'),
    (lambda d: d['robot']['initial_pose'].update(yaw='north'),
     r'robot\.initial_pose\.yaw: must be a finite number'),
    (lambda d: d['robot'].update(turret_ofset={'x': 0.0}), r'robot\.turret_ofset: unknown key'),
    (lambda d: d['trajectory'].update(waypoints=[[0.5, 0.5]]),
     r'trajectory\.waypoints: must be a list of at least two'),
    (lambda d: d['trajectory'].update(loop='yes'), r'trajectory\.loop: must be true or false'),
    (lambda d: d['trajectory'].update(max_yaw_rate_rps=0.0),
     r'trajectory\.max_yaw_rate_rps: must be > 0'),
    (lambda d: d['noise'].update(wheels={}), r'noise\.wheels: unknown key'),
    (lambda d: d['noise']['odometry'].update(slip_prob=0.1),
     r'noise\.odometry\.slip_prob: unknown key'),
    (lambda d: d.update(robots={'robot1': {}}), r'robots\.robot1: a robot is keyed by its '
                                                r'namespace'),
    (lambda d: d.update(irlps_slots={'slot_s': 0.05}), r'irlps_slots\.order: missing required'),
    (lambda d: d.update(robots={'/r1': {'initial_pose': {}, 'trajectory': {
        'speed_mps': 0.5, 'waypoints': [[0.5, 0.5], [1.0, 0.5]]}}},
        irlps_slots={'slot_s': 20.0, 'order': ['/r1']}), r'irlps_slots\.slot_s: must be <= 10'),
])
def test_bad_scenario_key_is_named(tmp_path, mutate, message):
    from interfaces_py.scenario import load_scenario

    path = _scenario(tmp_path, mutate)
    with pytest.raises(ConfigError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


# ------------------------------------------------------------------------ system-file keys
GOOD_NODE = '{name: sim, package: robot_sim, executable: robot_sim_node, scenario: true}'


def _system(tmp_path: Path, body: str, scenario: str = str(SCENARIO)) -> Path:
    (tmp_path / 'p.yaml').write_text('/**:\n  ros__parameters: {}\n')
    return _bad_file(tmp_path, 'sys.yaml', f'system:\n  scenario: {scenario}\n{body}')


# (tests/unit/test_system_file.py has the missing file, an unknown package and duplicate names)
@pytest.mark.parametrize('body, message', [
    (f'  nodse:\n    - {GOOD_NODE}\n', r"sys\.yaml:3: system\.nodse: unknown key\. Fix: did you "
                                      r"mean 'nodes'\?"),
    (f'  startup_timeout_s: fast\n  nodes: [{GOOD_NODE}]\n',
     r'sys\.yaml:3: system\.startup_timeout_s: must be a positive number'),
    (f'  startup_timeout_s: -5\n  nodes: [{GOOD_NODE}]\n',
     r'system\.startup_timeout_s: must be a positive number, got -5'),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_nod}\n',
     r"sys\.yaml:4: system\.nodes\[0\]\.executable: package 'robot_sim' has no executable "
     r"'robot_sim_nod'\. Fix: use one of robot_sim_node"),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       restart: {policy: sometimes}}\n',
     r"system\.nodes\[0\]\.restart\.policy: unknown policy 'sometimes'"),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       restart: {max_restarts: -1}}\n',
     r'system\.nodes\[0\]\.restart\.max_restarts: must be an integer >= 0'),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       restart: {backof_s: 1.0}}\n',
     r"system\.nodes\[0\]\.restart\.backof_s: unknown key\. Fix: did you mean 'backoff_s'\?"),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       params_files: [missing.yaml]}\n',
     r'system\.nodes\[0\]\.params_files\[0\]: parameter file .*missing\.yaml not found'),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       namespace: robot 1}\n', r"system\.nodes\[0\]\.namespace: 'robot 1' is not a valid "
                                    r"namespace"),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       per_robot: true}\n', r'system\.nodes\[0\]\.per_robot: per_robot needs system\.robots'),
    ('  nodes:\n    - {name: sim, package: robot_sim, executable: robot_sim_node,\n'
     '       parameters: {rate_hz: {value: 5}}}\n',
     r'system\.nodes\[0\]\.parameters\.rate_hz: unsupported value'),
    ('  nodes:\n    - {name: 1sim, package: robot_sim, executable: robot_sim_node}\n',
     r"system\.nodes\[0\]\.name: '1sim' is not a valid ROS node name"),
    ('  robots: [robot1]\n  nodes:\n    - ' + GOOD_NODE + '\n',
     r"system\.robots: must be a list of namespaces like /robot1"),
])
def test_bad_system_key_is_named_with_its_line(tmp_path, body, message):
    from beams_system.system_file import load_system

    with pytest.raises(ConfigError, match=message):
        load_system(_system(tmp_path, body))


def test_system_scenario_missing_or_bad(tmp_path):
    from beams_system.system_file import load_system

    with pytest.raises(ConfigError, match=r'system\.scenario: scenario file .*nope\.yaml not '
                                          r'found'):
        load_system(_system(tmp_path, f'  nodes: [{GOOD_NODE}]\n', scenario='nope.yaml'))
    sc = _scenario(tmp_path, lambda d: d['trajectory'].update(sped=1.0))
    with pytest.raises(ConfigError, match=r'scenario\.yaml: trajectory\.sped: unknown key'):
        load_system(_system(tmp_path, f'  nodes: [{GOOD_NODE}]\n', scenario=str(sc)))


def test_override_of_an_unknown_node_is_refused(tmp_path):
    from beams_system.system_file import load_system

    path = _system(tmp_path, f'  nodes: [{GOOD_NODE}]\n')
    assert load_system(path, {'sim': {'rate_hz': 5.0}}).nodes[0].parameters['rate_hz'] == 5.0
    with pytest.raises(ConfigError, match=r"parameter override for unknown node 'simm'"):
        load_system(path, {'simm': {'rate_hz': 5.0}})
