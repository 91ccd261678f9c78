"""One source of truth: what a scenario decides for each node, how the orchestrator enforces it
(explicit contradictions refused naming both places, nodes without anything to model not
started) and what ``beams-system check`` shows."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from beams_system.cli import format_check, main as system_main
from beams_system.sites import random_site, write_site
from beams_system.system_file import load_system
from interfaces_py import scenario_binding
from interfaces_py.errors import ConfigError
from interfaces_py.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SYSTEMS = [CONFIG / 'system_default.yaml', CONFIG / 'two_robots.yaml', CONFIG / 'four_robots.yaml']


def _site(tmp_path: Path, seed: int, **changes) -> Path:
    doc = random_site(seed)
    for key, value in changes.items():
        doc[key] = value
    return write_site(doc, tmp_path / f'site_{seed}.yaml')


def _by_exe(spec, exe):
    return [n for n in spec.nodes if n.executable == exe]


@pytest.mark.parametrize('seed', range(12))
def test_any_generated_site_swapped_into_the_default_system_is_consistent(tmp_path, seed):
    """Every node that models the world gets the scenario, and the values two nodes must share
    (turret mount, emitter offset, receivers, beacons) are the scenario's in both."""
    path = _site(tmp_path, seed)
    sc = load_scenario(path)
    spec = load_system(CONFIG / 'system_default.yaml', None, path)
    for n in spec.nodes:
        if n.executable in scenario_binding.BY_EXECUTABLE:
            assert n.parameters['scenario_file'] == str(path.resolve())
    (turret,) = _by_exe(spec, 'turret_sensor_node')
    (loc,) = _by_exe(spec, 'localization_node')
    t = sc.turret_offset
    assert [turret.bound[k].value for k in ('mount_x', 'mount_y', 'mount_z')] == [t.x, t.y, t.z]
    assert loc.bound['turret_offset'].value[:2] == [t.x, t.y]
    e = sc.emitter_offset
    assert loc.bound['emitter_offset'].value == [e.x, e.y, e.z]
    beacons = _by_exe(spec, 'beacon_node')
    assert sorted(n.parameters['id'] for n in beacons) == sorted(b.id for b in sc.beacons)
    for n in beacons:
        b = sc.beacon(n.parameters['id'])
        assert n.parameters['position'] == [b.x, b.y, b.z]
        assert n.parameters['code_index'] == b.code_index
    receivers = _by_exe(spec, 'receivers_node')
    if len(sc.receivers) >= 2:
        (rx,) = receivers
        assert rx.bound['receiver_ids'].value == loc.bound['receiver_ids'].value
        assert rx.bound['receiver_positions_m'].value == loc.bound['receiver_positions_m'].value
        assert rx.bound['emitter_offset_m'].value == loc.bound['emitter_offset'].value
        assert '/irlps/dpoa' in spec.expect_topics
    else:
        # No IR-LPS cell to simulate: the receivers node is not started, nothing waits for it.
        assert receivers == []
        assert spec.skipped and 'receiver' in spec.skipped[0][1]
        assert '/irlps/dpoa' not in spec.expect_topics


@pytest.mark.parametrize('system', SYSTEMS, ids=lambda p: p.stem)
def test_every_system_file_binds_every_node_that_models_the_world(system):
    spec = load_system(system)
    for n in spec.nodes:
        if n.executable in scenario_binding.BY_EXECUTABLE or n.executable == 'beacon_node':
            assert n.bound or n.notes, f'{n.fqn} takes nothing from the scenario'
    for n in _by_exe(spec, 'turret_sensor_node'):
        rb = spec.scenario.robot(n.namespace)
        assert n.bound['mount_x'].value == rb.turret_offset.x
        assert f'{rb.key}.turret_offset.x' in n.bound['mount_x'].source


def test_explicit_param_contradicting_the_scenario_is_refused_naming_both(tmp_path):
    path = _site(tmp_path, 4)
    sc = load_scenario(path)
    with pytest.raises(ConfigError) as err:
        load_system(CONFIG / 'system_default.yaml', {'turret_sensor_node': {'mount_x': 0.3}},
                    path)
    text = str(err.value)
    assert '--param turret_sensor_node.mount_x=0.3' in text
    assert f'{path.name}: robot.turret_offset.x' in text and f'{sc.turret_offset.x:g}' in text
    # The same value as the scenario's is no contradiction.
    load_system(CONFIG / 'system_default.yaml',
                {'turret_sensor_node': {'mount_x': sc.turret_offset.x}}, path)


def test_system_file_parameter_contradicting_the_scenario_names_its_line(tmp_path):
    doc = yaml.safe_load((CONFIG / 'system_default.yaml').read_text())
    for nd in doc['system']['nodes']:
        nd['params_files'] = [str(CONFIG / p) for p in nd.get('params_files', [])]
        if nd['name'] == 'localization':
            nd['parameters'] = {'emitter_offset': [0.1, 0.0, 0.5]}
    doc['system']['scenario'] = str(CONFIG / 'scenario_default.yaml')
    path = tmp_path / 'sys.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ConfigError, match=r'sys\.yaml:\d+: system\.nodes\[\d\]\.parameters\.'
                                          r'emitter_offset: /localization\.emitter_offset = '
                                          r'\[0\.1, 0, 0\.5\] contradicts the scenario.*'
                                          r'scenario_default\.yaml: robot\.emitter_offset'):
        load_system(path)


def test_a_beacon_parameter_contradicting_the_scenario_is_refused():
    with pytest.raises(ConfigError, match=r"--param beacon.power=0.5: beacon_1\.power = 0\.5 "
                                          r"contradicts.*"
                                          r'beacons\[0\]\.power_w_sr'):
        load_system(CONFIG / 'system_default.yaml', {'beacon': {'power': 0.5}})


def test_scenario_false_opts_a_node_out(tmp_path):
    doc = yaml.safe_load((CONFIG / 'system_default.yaml').read_text())
    for nd in doc['system']['nodes']:
        nd['params_files'] = [str(CONFIG / p) for p in nd.get('params_files', [])]
        if nd['name'] == 'turret_sensor_node':
            nd['scenario'] = False                  # e.g. a real driver configured by hand
            nd['parameters'] = {'mount_x': 0.3}
    doc['system']['scenario'] = str(CONFIG / 'scenario_default.yaml')
    (tmp_path / 'sys.yaml').write_text(yaml.safe_dump(doc, sort_keys=False))
    (turret,) = _by_exe(load_system(tmp_path / 'sys.yaml'), 'turret_sensor_node')
    assert 'scenario_file' not in turret.parameters and not turret.bound


def test_bindings_of_a_multi_robot_scenario_are_per_robot():
    sc = load_scenario(CONFIG / 'scenario_two_robots.yaml')
    rx = scenario_binding.receivers(sc, '/', robot_namespaces=['/robot1', '/robot2'])
    assert rx.values['slot_order'].value == list(sc.irlps_slots.order)
    assert 'emitter_offset_m' not in rx.values          # each robot's own section
    assert any('/robot2' in note for note in rx.notes)
    with pytest.raises(ConfigError, match='no robot for namespace /robot9'):
        scenario_binding.turret_sensor(sc, '/robot9')


def test_check_prints_the_effective_values_and_where_they_come_from(tmp_path, capsys):
    path = _site(tmp_path, 46)         # a BeAMS-only site (no receiver)
    assert system_main(['check', '--scenario', str(path)]) == 0
    out = capsys.readouterr().out
    sc = load_scenario(path)
    assert f'mount_x = {sc.turret_offset.x:g}    from {path.name}: robot.turret_offset.x ' \
           f'(overrides 0 of turret_sensor.yaml)' in out
    assert f'turret_offset = [{sc.turret_offset.x:g}, {sc.turret_offset.y:g}, 0]' in out
    assert '/irlps_receivers: not started' in out and 'IR-LPS off' in out
    assert 'process noise from' in out


def test_check_refuses_a_contradiction_with_exit_2(tmp_path, capsys):
    assert system_main(['check', '--param', 'localization.turret_offset=[0.2, 0.0, 0.0]']) == 2
    err = capsys.readouterr().err
    assert 'contradicts the scenario' in err and 'robot.turret_offset' in err


def test_format_check_lists_every_node():
    spec = load_system(CONFIG / 'system_default.yaml')
    text = format_check(spec)
    for n in spec.nodes:
        assert f'{n.fqn}: ' in text


def test_same_value_tolerates_float_forms_only():
    assert scenario_binding.same_value(1, 1.0)
    assert scenario_binding.same_value([0.35, 1], [0.35000000000000003, 1.0])
    assert not scenario_binding.same_value([0.35], [0.36])
    assert not scenario_binding.same_value([1, 2], [1, 2, 3])
    assert not scenario_binding.same_value(True, 1)
    assert not scenario_binding.same_value(math.nan, math.nan)
