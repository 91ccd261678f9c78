"""One parameter table per node (``<package>.parameters``), shared by the node and the offline
pipeline: the node declares exactly its table, and every parameter reaches the same core settings
through the node (declare, scenario binding, builder) and through ``beams_system.offline``
(resolve against the table, the same builders)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from beams_system import offline
from beams_system.inprocess import node_class, ros_arguments
from beams_system.system_file import load_system
from interfaces_py.errors import ConfigError
from interfaces_py.param_schema import Param, describe

SYSTEM = 'system_default.yaml'


def _node_name(executable: str) -> str:
    return next(s.name for s in load_system(SYSTEM).nodes if s.executable == executable)


# ---------------------------------------------------------------- what each path builds
def _layout(layout) -> list | None:
    return None if layout is None else sorted((k, v.tolist()) for k, v in layout.items())


def _decoder(d) -> tuple:
    return (d.timer_hz, d.ticks_per_turn, d.bit_period_s, d.receiver, d.settings,
            d.turn_rate_correction, d.turn_rate.window)


def _timing(t) -> tuple:
    return (t.timer_hz, t.ticks_per_turn, t.speed_error)


def _built_by_node(executable: str, node) -> tuple:
    """The settings the node built its cores with."""
    if executable == 'localization_node':
        return (node.core.config, node.consistency.config, _layout(node.inputs.receiver_layout),
                node.inputs.receiver_tolerance_m)
    if executable == 'turret_sensor_node':              # source: edges, the decoder
        return _decoder(node.bearings)
    if executable == 'turret_simulator':
        return (_timing(node.timing), node.receiver, node.mount, node.simulator.faults)
    if executable == 'receivers_node':
        return (node.hardware_path, node.cell.receivers.tolist(), node.cell.main_receiver,
                node.receiver_ids.tolist(), node.rate_hz, node.single.lag is not None,
                node.robots[''].offset.tolist())
    if executable == 'robot_sim_node':
        return (node.dt, node.odom_enabled)
    raise KeyError(executable)


def _built_offline(executable: str, system) -> tuple:
    """The same settings as the offline pipeline builds them (offline.simulate's builders)."""
    from beams_sensor.parameters import (bearings_decoder, receiver_model, turret_faults,
                                         turret_mount, turret_timing)
    from irlps_receivers.hardware import load_hardware
    from irlps_receivers.parameters import hardware_path, single_emitter_cell
    from robot_sim.parameters import base_settings

    p = offline.node_parameters(system, executable)
    if executable == 'localization_node':
        core, inputs = offline.localization(system, system.scenario.robot('/'))
        return (core.config, inputs.consistency.config, _layout(inputs.receiver_layout),
                inputs.receiver_tolerance_m)
    if executable == 'turret_sensor_node':
        return _decoder(bearings_decoder(p))
    if executable == 'turret_simulator':
        return (_timing(turret_timing(p, 0.0, 0)), receiver_model(p), turret_mount(p),
                turret_faults(p))
    if executable == 'receivers_node':
        fqn = offline._node_spec(system, executable).fqn
        cell = single_emitter_cell(p, fqn, load_hardware(hardware_path(p)),
                                   np.random.default_rng(0))
        return (hardware_path(p), cell.cell.receivers.tolist(), cell.cell.main_receiver,
                cell.receiver_ids.tolist(), p['rate_hz'], cell.lag is not None,
                list(p['emitter_offset_m']))
    if executable == 'robot_sim_node':
        s = base_settings(p)
        return (s.step_s, s.publish_odom)
    raise KeyError(executable)


def _both(ros_context, system, executable: str):
    """(what the node built, what offline built); a ConfigError of either path is returned as
    its message."""
    spec = offline._node_spec(system, executable)
    try:
        node = node_class(spec)(context=ros_context, cli_args=ros_arguments(spec))
    except ConfigError as exc:
        by_node = f'ConfigError: {exc}'
    else:
        try:
            by_node = _built_by_node(executable, node)
        finally:
            node.destroy_node()
    try:
        by_offline = _built_offline(executable, system)
    except ConfigError as exc:
        by_offline = f'ConfigError: {exc}'
    return by_node, by_offline


# ---------------------------------------------------------------- a changed value of each
def _changed(p: Param, value):
    """A valid value other than ``value`` for parameter ``p``, None when there is no obvious
    one (strings, empty lists: ids, frames, files)."""
    def inside(v: float) -> float:
        if p.max_value is not None and v > p.max_value:
            v = (value + p.max_value) / 2
        if p.min_value is not None and v < p.min_value:
            v = (value + p.min_value) / 2
        return v
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1 if p.max_value is None or value + 1 <= p.max_value else value - 1
    if isinstance(value, float):
        return inside(value * 1.25 if value else 0.01)
    if isinstance(value, list) and value and isinstance(value[0], float):
        return [x + 0.25 for x in value]
    if isinstance(value, list) and value and isinstance(value[0], int):
        return [x + 1 for x in value]
    return None


def _cases():
    for executable in ('localization_node', 'turret_sensor_node', 'turret_simulator',
                       'receivers_node', 'robot_sim_node'):
        for p in offline.SCHEMAS[executable]:
            yield pytest.param(executable, p.name, id=f'{executable}.{p.name}')


# Parameters the node alone uses (input gates, timers, diagnostics, run-time seeds): no core
# setting of the offline pipeline depends on them.
NODE_ONLY = {
    'localization_node': {'max_future_stamp_s', 'max_stamp_age_s', 'stream_timeout_s',
                          'diagnostics_period_s', 'use_beams', 'use_irlps'},
    'turret_sensor_node': {'mount_x', 'mount_y', 'mount_z', 'publish_edges', 'seed',
                           'ground_truth_timeout_s', 'max_catch_up_revolutions',
                           'diagnostics_period_s', 'reflection_rate', 'reflection_gain',
                           'reflection_wall', 'turret_speed_error', 'ground_truth_wait_s',
                           'occluded_beacons'},
    'turret_simulator': {'seed', 'ground_truth_timeout_s', 'max_catch_up_revolutions',
                         'diagnostics_period_s', 'ground_truth_wait_s', 'bit_period_s'},
    'receivers_node': {'slot_s', 'slot_guard_s', 'pose_wait_s', 'seed', 'pose_timeout_s',
                       'coverage_grid_m', 'coverage_margin_m', 'wall_margin_m',
                       'diagnostics_period_s', 'blackout', 'cell_center_m', 'cell_side_m',
                       'ceiling_height_m'},
    'robot_sim_node': {'seed'},
}


# Other values where _changed has none (an empty list, a file).
SPECIAL = {'process_noise_alphas': [1e-4, 2e-5, 1e-4, 1e-6, 1e-6], 'occluded_beacons': [2],
           'hardware_file': str(Path(__file__).parents[2] / 'config/irlps_hardware.yaml')}

# What the node refuses for its ROS side alone (the offline pipeline has no such output).
NODE_ONLY_REFUSALS = {('turret_sensor_node', 'publish_edges')}   # edges out with source: edges


@pytest.mark.parametrize('executable, name', list(_cases()))
def test_every_parameter_reaches_the_same_settings_through_the_node_and_offline(
        ros_context, executable, name):
    base = load_system(SYSTEM)
    node = _node_name(executable)
    current = offline.node_parameters(base, executable)[name]
    value = SPECIAL.get(name, _changed(offline.SCHEMAS[executable][name], current))
    if value is None:
        pytest.skip(f'no generic other value for {name} = {current!r}')
    try:
        system = load_system(SYSTEM, {node: {name: value}})
    except ConfigError as exc:              # the scenario decides it: an explicit value is refused
        assert 'scenario' in str(exc)
        assert name in offline._node_spec(base, executable).bound
        return
    by_node, by_offline = _both(ros_context, system, executable)
    if (executable, name) in NODE_ONLY_REFUSALS:
        assert by_node.startswith('ConfigError') and not isinstance(by_offline, str)
        return
    assert by_node == by_offline
    if isinstance(by_node, str):            # refused, alike: e.g. a main receiver id not in the cell
        return
    unchanged = by_node == _both(ros_context, base, executable)[0]
    if name in offline._node_spec(base, executable).bound:
        assert unchanged                    # the scenario's value stays (the node's yield)
    else:
        assert unchanged == (name in NODE_ONLY[executable]), \
            f'{name}: the built settings {"did not change" if unchanged else "changed"}'


@pytest.mark.parametrize('executable', ['localization_node', 'turret_sensor_node',
                                        'turret_simulator', 'receivers_node'])
def test_the_default_system_builds_the_same_cores_both_ways(ros_context, executable):
    by_node, by_offline = _both(ros_context, load_system(SYSTEM), executable)
    assert not isinstance(by_node, str) and by_node == by_offline


def test_a_changed_default_in_the_table_changes_the_node_and_offline(ros_context, monkeypatch):
    """consistency_window_s is in no parameter file: its default is the table's alone."""
    import dataclasses

    from localization.parameters import LOCALIZATION

    system = load_system(SYSTEM)
    assert 'consistency_window_s' not in offline._given_parameters(
        offline._node_spec(system, 'localization_node'))
    before, _ = _both(ros_context, system, 'localization_node')
    changed = LOCALIZATION.replace('consistency_window_s', default=7.5)
    monkeypatch.setattr(LOCALIZATION, 'params', changed.params)       # the one table, in place
    monkeypatch.setattr(LOCALIZATION, '_by_name', changed._by_name)
    by_node, by_offline = _both(ros_context, system, 'localization_node')
    assert by_node[1].window_s == by_offline[1].window_s == 7.5 != before[1].window_s


def test_offline_refuses_an_unknown_parameter_as_the_node_does(ros_context):
    system = load_system(SYSTEM)
    spec = offline._node_spec(system, 'localization_node')
    spec.parameters['kidnap_windw_s'] = 0.7               # a typo
    by_node, by_offline = _both(ros_context, system, 'localization_node')
    assert by_node == by_offline
    assert by_node.startswith(f'ConfigError: node {spec.fqn}: unknown parameter(s) '
                              'kidnap_windw_s (a typo?)')


@pytest.mark.parametrize('executable', sorted(offline.SCHEMAS))
def test_a_node_declares_exactly_its_table(make_node, executable):
    """Names in table order, descriptors with the table's description and range, the table's
    defaults (a node started without a parameter file)."""
    from interfaces_py.package_files import config_file

    spec = offline._node_spec(load_system(SYSTEM), executable)
    schema = offline.SCHEMAS[executable]
    params = {}
    if executable == 'robot_sim_node':                 # needs a scenario
        params['scenario_file'] = str(config_file('beams_system', 'scenario_default.yaml'))
    node = make_node(node_class(spec), **params)
    declared = [n for n in node.list_parameters([], 0).names
                if n not in ('use_sim_time', 'start_type_description_service')]
    assert declared == list(schema.names)
    defaults = schema.resolve(params, node.get_fully_qualified_name())
    for p in schema:
        value = node.get_parameter(p.name).value
        value = value.tolist() if hasattr(value, 'tolist') else value
        value = list(value) if isinstance(value, tuple) else value
        assert value == defaults[p.name], p.name
        d = node.describe_parameter(p.name)
        assert d.description == describe(p.description, p.min_value, p.max_value, p.choices)
        assert d.read_only == p.read_only


def test_the_table_refuses_what_the_node_refuses():
    from localization.parameters import LOCALIZATION

    with pytest.raises(ConfigError, match=r'parameter /x\.history_length: 31\.0 is above the '
                                          r'maximum 30\.0'):
        LOCALIZATION.resolve({'history_length': 31}, '/x')
    with pytest.raises(ConfigError, match=r'parameter /x\.use_beams: expected bool'):
        LOCALIZATION.resolve({'use_beams': 1}, '/x')
    assert LOCALIZATION.resolve({'use_sim_time': True, 'qos_overrides./a.depth': 3}, '/x') \
        == LOCALIZATION.defaults()


def test_the_tables_and_builders_import_no_ros():
    """The tables live beside the ROS-free cores: the offline pipeline reads them without ROS."""
    import subprocess
    import sys

    code = ('import sys\n'
            'import interfaces_py.param_schema, beams_beacons.parameters, '
            'beams_sensor.parameters, irlps_receivers.parameters, localization.parameters, '
            'robot_sim.parameters\n'
            'ros = sorted(m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "rcl_interfaces", "rosidl_runtime_py"))\n'
            'assert not ros, ros\n')
    subprocess.run([sys.executable, '-c', code], check=True)
