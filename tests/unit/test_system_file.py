"""System file expansion and argv rendering (the orchestrator's input)."""

from pathlib import Path

import pytest

from beams_system.system_file import _param_literal, load_system
from interfaces_py.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def test_tiny_system_argv():
    spec = load_system(REPO / 'tests' / 'data' / 'system_tiny.yaml')
    (node,) = spec.nodes
    argv = node.argv()
    assert argv[0].endswith('robot_sim_node')
    assert argv[1:7] == ['--ros-args', '-r', '__node:=robot_sim', '-r', '__ns:=/', '-p']
    assert f'scenario_file:={REPO / "config" / "scenario_default.yaml"}' in argv
    assert node.restart.max_restarts == 2


def test_per_beacon_and_per_robot_expansion(tmp_path):
    (tmp_path / 'sys.yaml').write_text(f'''
system:
  scenario: {REPO / "config" / "scenario_default.yaml"}
  robots: [/robot1, /robot2]
  nodes:
    - {{name: beacon, package: robot_sim, executable: robot_sim_node, per_beacon: true}}
    - {{name: sim, package: robot_sim, executable: robot_sim_node, per_robot: true,
        scenario: true}}
''')
    spec = load_system(tmp_path / 'sys.yaml')
    names = [n.fqn for n in spec.nodes]
    assert names == ['/beacon_1', '/beacon_2', '/beacon_3', '/beacon_4', '/robot1/sim',
                     '/robot2/sim']
    b3 = spec.nodes[2].parameters
    assert b3['id'] == 3 and b3['code_index'] == 3
    assert b3['position'] == [3.062, 2.062, 0.35]


def test_unknown_package_is_named(tmp_path):
    (tmp_path / 's.yaml').write_text('system:\n  nodes:\n    - {name: a, package: nope_pkg, '
                                     'executable: x}\n')
    with pytest.raises(ConfigError, match=r"s.yaml:3: system.nodes\[0\].package: package "
                                          r"'nope_pkg' is not installed"):
        load_system(tmp_path / 's.yaml')


def test_missing_file_and_duplicates(tmp_path):
    with pytest.raises(ConfigError, match='system file not found'):
        load_system(tmp_path / 'none.yaml')
    (tmp_path / 'd.yaml').write_text('system:\n  nodes:\n'
                                     '    - {name: a, package: robot_sim, executable: robot_sim_node}\n'
                                     '    - {name: a, package: robot_sim, executable: robot_sim_node}\n')
    with pytest.raises(ConfigError, match='two nodes resolve to the same name /a'):
        load_system(tmp_path / 'd.yaml')


def test_param_literals():
    assert _param_literal(True) == 'true'
    assert _param_literal([1.0, 2, 'a b']) == '[1.0, 2, "a b"]'
    assert _param_literal('') == '""'
    assert _param_literal(0.1) == '0.1'
