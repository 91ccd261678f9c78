"""Installable (issue 10): ``colcon build`` of src/ gives a working ament install space.

colcon (colcon-core + colcon-ros, pinned in requirements.txt) builds copies of the seven packages
in a temporary workspace outside the repository, so no build/, install/ or log/ folder lands in
the checkout, and the sources are checked to be left as they were. The install space is then
checked where ROS tools look: every package's ament index marker, package.xml and config files in
share/, its executables in lib/<package>/ (setup.cfg: where ros2 run and launch_ros find them),
and, with install/setup.sh sourced, every package imported from the install space by an
interpreter that has none of the workspace's own paths (the base interpreter of .venv with .venv's
third-party site-packages appended: no editable src/ path), ament_index_python finding each
package's share folder, ``beams-system check`` run from the installed script and a node script run
until its configuration check (exit 2, rclpy initialised). ~10 s of colcon on this machine.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())
COPY_IGNORE = shutil.ignore_patterns('build', '*.egg-info', '__pycache__')


def _colcon() -> Path:
    exe = Path(sys.executable).parent / 'colcon'
    if importlib.util.find_spec('colcon_core') is None or not exe.is_file():
        if os.environ.get('CI'):
            pytest.fail('colcon is pinned in requirements.txt but not installed: run '
                        'tools/ensure_venv.sh')
        pytest.skip('colcon is not installed here (tools/ensure_venv.sh installs it from '
                    'requirements.txt)')
    return exe


def _tree(root: Path) -> dict[str, bytes | str]:
    """Every file under ``root`` (symlinks as their target), relative path -> content."""
    return {str(p.relative_to(root)): (os.readlink(p) if p.is_symlink() else p.read_bytes())
            for p in sorted(root.rglob('*')) if p.is_file() or p.is_symlink()}


def _clean_env(tmp: Path) -> dict[str, str]:
    """No workspace of ours nor any other on the paths colcon and the install space extend."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'PYTHONHOME', 'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH',
                        'CMAKE_PREFIX_PATH', 'VIRTUAL_ENV')}
    env.update(COLCON_HOME=str(tmp / 'colcon_home'), PYTHONDONTWRITEBYTECODE='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(tmp / 'ros_log'))
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """(workspace folder, install space, the environment of install/setup.sh sourced)."""
    colcon = _colcon()
    ws = tmp_path_factory.mktemp('colcon_ws')
    assert REPO not in ws.parents, 'the workspace must be outside the repository'
    for name in PACKAGES:
        shutil.copytree(SRC / name, ws / 'src' / name, symlinks=True, ignore=COPY_IGNORE)
    sources = _tree(ws / 'src')
    env = _clean_env(ws)
    out = subprocess.run([str(colcon), '--log-base', str(ws / 'log'), 'build',
                          '--base-paths', str(ws / 'src'), '--build-base', str(ws / 'build'),
                          '--install-base', str(ws / 'install')],
                         cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-6000:]
    assert all(f'Finished <<< {pkg}' in log for pkg in PACKAGES), log[-4000:]
    # colcon builds out of the source folders (egg-info and build trees in build/)
    assert _tree(ws / 'src') == sources, 'colcon build wrote into the source folders'
    install = ws / 'install'
    sourced = subprocess.run(['sh', '-c', f'. "{install}/setup.sh" && "{sys.executable}" -c '
                              '"import json, os; print(json.dumps(dict(os.environ)))"'],
                             cwd=ws, env=env, capture_output=True, text=True, timeout=60)
    assert sourced.returncode == 0, sourced.stderr
    return ws, install, json.loads(sourced.stdout.strip().splitlines()[-1])


def test_share_data_is_where_ament_index_expects_it(workspace):
    _, install, _ = workspace
    for pkg in PACKAGES:
        prefix = install / pkg
        marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg
        assert marker.is_file(), f'{pkg}: no ament index marker at {marker}'
        share = prefix / 'share' / pkg
        assert (share / 'package.xml').read_bytes() == (SRC / pkg / 'package.xml').read_bytes()
        # the hooks that put the package on AMENT_PREFIX_PATH and PYTHONPATH when sourced
        assert (share / 'package.dsv').is_file() and (share / 'hook' /
                                                       'ament_prefix_path.dsv').is_file(), pkg
        shipped = sorted(p.name for p in (SRC / pkg / pkg / 'config').glob('*'))
        installed = sorted(p.name for p in (share / 'config').glob('*'))
        assert installed == shipped, f'{pkg}: share/{pkg}/config holds {installed}'
        site = next(prefix.glob('lib/python*/site-packages'))
        for name in shipped:               # share data and package data, the same files
            text = (SRC / pkg / pkg / 'config' / name).read_bytes()
            assert (share / 'config' / name).read_bytes() == text, (pkg, name)
            assert (site / pkg / 'config' / name).read_bytes() == text, (pkg, name)


def test_executables_are_in_lib_of_their_package(workspace):
    """Each console script of each setup.py, in ``lib/<package>/`` (what ``ros2 run`` and
    launch_ros search), runnable, loading its entry point from the installed metadata."""
    _, install, _ = workspace
    total = 0
    for pkg in PACKAGES:
        scripts = sorted(ep.name for ep in metadata.distribution(pkg).entry_points
                         if ep.group == 'console_scripts')
        prefix = install / pkg
        found = sorted(p.name for p in (prefix / 'lib' / pkg).glob('*')) \
            if (prefix / 'lib' / pkg).is_dir() else []
        assert found == scripts, f'{pkg}: lib/{pkg} holds {found}, setup.py declares {scripts}'
        assert not (prefix / 'bin').exists(), f'{pkg}: executables in bin/, not lib/{pkg}/'
        for name in scripts:
            script = prefix / 'lib' / pkg / name
            assert os.access(script, os.X_OK), script
            text = script.read_text()
            assert text.startswith(f'#!{sys.executable}\n'), text.splitlines()[0]
            assert f"'console_scripts', '{name}'" in text, text
            total += 1
    assert total >= 16


LOOKUP = r'''
import json, sys
from pathlib import Path
from ament_index_python.packages import get_package_share_directory, get_resource
from interfaces_py.package_files import config_file
wanted = json.loads(sys.argv[1])
out = {'sys_path': sys.path, 'modules': {}, 'share': {}, 'marker': {}, 'configs': {}}
for pkg in wanted:
    out['modules'][pkg] = __import__(pkg).__file__
    out['share'][pkg] = get_package_share_directory(pkg)
    out['marker'][pkg] = get_resource('packages', pkg)[1]
    out['configs'][pkg] = sorted(str(p) for p in config_file(pkg, 'x').parent.glob('*'))
print(json.dumps(out))
'''


def _hermetic(env: dict[str, str]) -> tuple[str, dict[str, str]]:
    """The base interpreter of .venv and the sourced environment with .venv's site-packages
    appended to PYTHONPATH (the third-party dependencies; its .pth files, hence the editable
    src/ paths, are not processed from there)."""
    base = getattr(sys, '_base_executable', None) or sys.executable
    deps = sysconfig.get_paths()['purelib']
    env = dict(env, PYTHONPATH=os.pathsep.join([env.get('PYTHONPATH', ''), deps]).strip(os.pathsep))
    return base, env


def test_the_sourced_install_space_provides_every_package(workspace, tmp_path):
    ws, install, env = workspace
    for pkg in PACKAGES:        # the hooks of every package took effect
        assert str(install / pkg) in env['AMENT_PREFIX_PATH'].split(os.pathsep), pkg
        assert any(p.startswith(str(install / pkg) + '/lib/python')
                   for p in env['PYTHONPATH'].split(os.pathsep)), pkg
    python, henv = _hermetic(env)
    out = subprocess.run([python, '-c', LOOKUP, json.dumps(PACKAGES)], cwd=tmp_path, env=henv,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert not [p for p in got['sys_path'] if p.startswith(str(REPO))
                and not p.startswith(str(REPO / '.venv'))], got['sys_path']
    for pkg in PACKAGES:
        site = next((install / pkg).glob('lib/python*/site-packages'))
        assert got['modules'][pkg] == str(site / pkg / '__init__.py'), got['modules'][pkg]
        assert got['share'][pkg] == str(install / pkg / 'share' / pkg)
        assert got['marker'][pkg] == str(install / pkg)
        assert got['configs'][pkg] == sorted(str(site / pkg / 'config' / p.name) for p in
                                             (SRC / pkg / pkg / 'config').glob('*')), pkg

    # the orchestrator's check from the installed script: the default system and every
    # parameter file it names come from the install space
    check = subprocess.run([python, str(install / 'beams_system' / 'lib' / 'beams_system' /
                                        'beams-system'), 'check'],
                           cwd=tmp_path, env=henv, capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr
    last = check.stdout.strip().splitlines()[-1]
    assert last.startswith(str(install / 'beams_system')) and \
        last.endswith('/beams_system/config/system_default.yaml: OK (9 node processes)'), last
    params = [a for a in check.stdout.split() if a.startswith('/') and a.endswith('.yaml')]
    assert params and all(a.startswith(str(install)) for a in params), params

    # a node executable as the orchestrator (or ros2 run) starts it, through its shebang: rclpy
    # initialised, the parameter checked, exit 2 with the one configuration-error line
    node = subprocess.run([str(install / 'robot_sim' / 'lib' / 'robot_sim' / 'robot_sim_node'),
                           '--ros-args', '-p', 'rate_hz:=fast'], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)
    out = node.stdout + node.stderr
    assert node.returncode == 2, out
    assert "parameter /robot_sim.rate_hz: expected float, got string 'fast'" in out, out
    assert 'Traceback' not in out
