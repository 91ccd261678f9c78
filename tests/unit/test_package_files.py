"""Config lookup (issue 10): package data through importlib.resources, and the rule for relative
paths in a system file: beside the system file, then in the owning package's config/."""

from pathlib import Path

import pytest

from beams_system.cli import default_system_file
from beams_system.system_file import load_system
from interfaces_py.errors import ConfigError
from interfaces_py.package_files import config_dir, config_file, find_config

REPO = Path(__file__).resolve().parents[2]


def test_config_file_is_the_package_data():
    assert config_dir('robot_sim') == REPO / 'src' / 'robot_sim' / 'robot_sim' / 'config'
    assert config_file('beams_system', 'system_default.yaml') == default_system_file()
    assert default_system_file().is_file()
    with pytest.raises(ConfigError, match="package 'no_such_pkg' is not installed"):
        config_dir('no_such_pkg')


def test_relative_names_beside_the_file_first_then_the_package(tmp_path):
    (tmp_path / 'robot_sim.yaml').write_text('{}\n')
    assert find_config('robot_sim.yaml', tmp_path, 'robot_sim')[0] == tmp_path / 'robot_sim.yaml'
    (tmp_path / 'robot_sim.yaml').unlink()
    path, tried = find_config('robot_sim.yaml', tmp_path, 'robot_sim')
    assert path == config_file('robot_sim', 'robot_sim.yaml')
    assert tried == [tmp_path / 'robot_sim.yaml', path]
    assert find_config('/abs/x.yaml', tmp_path, 'robot_sim')[0] == Path('/abs/x.yaml')


def test_a_copied_system_file_takes_local_files_then_the_shipped_ones(tmp_path):
    text = default_system_file().read_text()
    (tmp_path / 'mine.yaml').write_text(text)
    spec = load_system(tmp_path / 'mine.yaml')
    sim = next(n for n in spec.nodes if n.name == 'robot_sim')
    assert sim.params_files == (config_file('robot_sim', 'robot_sim.yaml'),)
    assert spec.scenario.path == config_file('beams_system', 'scenario_default.yaml')
    (tmp_path / 'robot_sim.yaml').write_text(config_file('robot_sim', 'robot_sim.yaml').read_text())
    sim = next(n for n in load_system(tmp_path / 'mine.yaml').nodes if n.name == 'robot_sim')
    assert sim.params_files == (tmp_path / 'robot_sim.yaml',)


def test_repo_config_paths_are_kept_as_given():
    """config/ symlinks stay config/ paths in what nodes are given (not the package file)."""
    spec = load_system(REPO / 'config' / 'system_default.yaml')
    assert spec.path == REPO / 'config' / 'system_default.yaml'
    assert all(p.parent == REPO / 'config' for n in spec.nodes for p in n.params_files)


def test_shipped_system_by_name_and_a_missing_file_names_both_places(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_system('two_robots.yaml').path == config_file('beams_system', 'two_robots.yaml')
    (tmp_path / 'bad.yaml').write_text(
        'system:\n  nodes:\n    - {name: robot_sim, package: robot_sim, executable: '
        'robot_sim_node, params_files: [nope.yaml]}\n')
    with pytest.raises(ConfigError, match=r'parameter file .*nope\.yaml not found \(nor in .*'
                                          r'robot_sim/config\)'):
        load_system('bad.yaml')
