"""Installable (issue 10): wheels of every package under src/, installed non-editable into a fresh
venv, run the default system and find every config file by its package, from outside the repo.

The fresh venv is made by the base interpreter of .venv (``--without-pip``); a ``.pth`` line
puts .venv's site-packages on its sys.path for the third-party dependencies (rclpy, numpy,
yaml, ...). A plain path line in a ``.pth`` is not scanned for ``.pth`` files itself, so .venv's
``easy-install.pth`` (the editable src/ paths) never applies: the workspace packages can only
come from the wheels, which the test checks (module files, sys.path, every printed path).
The packages are copied out of src/ without build/ or egg-info before the wheels are built, so
a stale build/lib cannot hide a missing package-data entry and a package cannot lean on a file
outside its own folder.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'setup.py').is_file())


def _owner(link: Path) -> str:
    """The package a config/ symlink points into (src/<pkg>/<pkg>/config/<file>)."""
    rel = link.resolve().relative_to(SRC)
    assert len(rel.parts) == 4 and rel.parts[0] == rel.parts[1] and rel.parts[2] == 'config', rel
    return rel.parts[0]


def _repo_configs() -> dict[str, str]:
    """{file name: owning package} of every file the repository's config/ offers."""
    return {p.name: _owner(p) for p in sorted((REPO / 'config').iterdir())
            if p.name != 'README.md'}


def test_config_folder_is_only_symlinks_into_the_packages():
    """One copy of each file: config/ holds symlinks to package data, nothing else; and every
    package config file is offered there."""
    for p in sorted((REPO / 'config').iterdir()):
        if p.name == 'README.md':
            continue
        assert p.is_symlink(), (f'config/{p.name} is a real file: move it into the package that '
                                f'reads it (src/<pkg>/<pkg>/config/) and leave a symlink here')
        assert p.resolve().is_file(), f'config/{p.name}: dangling symlink'
        assert p.name == p.resolve().name
    shipped = {f.name: f.parents[1].name for f in SRC.glob('*/*/config/*')}
    assert _repo_configs() == shipped


def _base_python() -> str:
    base = getattr(sys, '_base_executable', None) or sys.executable
    return base if Path(base).is_file() else sys.executable


@pytest.fixture(scope='module')
def wheel_venv(tmp_path_factory):
    """(venv, outside): a venv holding only the wheels of src/* (+ .venv's third-party deps)
    and a working directory outside the repository."""
    tmp = tmp_path_factory.mktemp('wheels')
    assert REPO not in tmp.parents, 'the temporary folder must be outside the repository'
    copies = tmp / 'src'
    for name in PACKAGES:
        shutil.copytree(SRC / name, copies / name, symlinks=True,
                        ignore=shutil.ignore_patterns('build', '*.egg-info', '__pycache__'))
    wheels = tmp / 'dist'
    # Two pip processes (the machine has two cores): ~5 s of CPU for the seven wheels.
    jobs = [subprocess.Popen([sys.executable, '-m', 'pip', 'wheel', '--no-deps',
                              '--no-build-isolation', '--no-index', '--disable-pip-version-check',
                              '-q', '-w', str(wheels)] + [str(copies / n) for n in PACKAGES[k::2]],
                             cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for k in range(2)]
    for job in jobs:
        log = job.communicate(timeout=300)[0]
        assert job.returncode == 0, log
    built = sorted(wheels.glob('*.whl'))
    assert len(built) == len(PACKAGES), built
    shutil.rmtree(copies)                       # nothing of the sources left to fall back on

    venv = tmp / 'venv'
    subprocess.run([_base_python(), '-m', 'venv', '--without-pip', str(venv)], check=True)
    py = venv / 'bin' / 'python'
    site = Path(subprocess.run([str(py), '-c', 'import sysconfig; '
                                'print(sysconfig.get_paths()["purelib"])'],
                               check=True, capture_output=True, text=True).stdout.strip())
    deps = Path(sysconfig.get_paths()['purelib'])          # .venv's site-packages
    (site / '_dev_deps.pth').write_text(f'{deps}\n')
    subprocess.run([sys.executable, '-m', 'pip', '--python', str(py), 'install', '--no-deps',
                    '--no-index', '--disable-pip-version-check', '-q']
                   + [str(w) for w in built], check=True, capture_output=True, text=True)
    outside = tmp / 'elsewhere'
    outside.mkdir()
    return venv, outside


def _env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'PYTHONHOME', 'VIRTUAL_ENV', 'AMENT_PREFIX_PATH')}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(tmp / 'ros_log'),
               PYTHONDONTWRITEBYTECODE='1')
    return env


def test_default_system_checks_from_the_wheels(wheel_venv):
    venv, outside = wheel_venv
    out = subprocess.run([str(venv / 'bin' / 'beams-system'), 'check'], cwd=outside,
                         env=_env(outside), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert str(REPO) not in text, 'a path into the repository: the wheels are not self-contained'
    last = text.strip().splitlines()[-1]
    assert last.startswith(str(venv)) and last.endswith('/beams_system/config/system_default.yaml: '
                                                         'OK (9 node processes)'), last
    params = [a for line in text.splitlines() for a in line.split()
              if a.endswith('.yaml') and a.startswith('/')]
    assert params and all(a.startswith(str(venv)) for a in params), params
    site = next(venv.glob('lib/python*/site-packages'))
    expected = {f'{site}/{nd["package"]}/config/{pf}'            # each from its node's package
                for nd in yaml.safe_load((REPO / 'config' / 'system_default.yaml').read_text())
                ['system']['nodes'] for pf in nd.get('params_files', [])}
    assert len(expected) >= 4 and expected <= set(params), (expected, params)
    # a shipped system by name, from anywhere
    two = subprocess.run([str(venv / 'bin' / 'beams-system'), 'check', '--system',
                          'two_robots.yaml'], cwd=outside, env=_env(outside),
                         capture_output=True, text=True, timeout=60)
    assert two.returncode == 0, two.stderr
    assert two.stdout.strip().endswith('two_robots.yaml: OK (11 node processes)')


LOOKUP = r'''
import json, sys
from pathlib import Path
from interfaces_py.package_files import config_file
from irlps_receivers.hardware import default_hardware, default_hardware_path, HardwareParams
from beams_system.cli import default_system_file
from ament_index_python.packages import get_package_share_directory
wanted = json.loads(sys.argv[1])
out = {'sys_path': sys.path, 'modules': {}, 'files': {}, 'share': {}}
for pkg in wanted['packages']:
    out['modules'][pkg] = __import__(pkg).__file__
for name, pkg in wanted['configs'].items():
    p = config_file(pkg, name)
    out['files'][name] = [str(p), p.read_text() if p.is_file() else None]
    s = Path(get_package_share_directory(pkg)) / 'config' / name
    out['share'][name] = s.read_text() if s.is_file() else None
out['hardware'] = [str(default_hardware_path()), default_hardware() == HardwareParams()]
out['system'] = str(default_system_file())
print(json.dumps(out))
'''


def test_every_config_is_found_by_its_package_in_the_wheels(wheel_venv):
    venv, outside = wheel_venv
    configs = _repo_configs()
    env = _env(outside)
    env['AMENT_PREFIX_PATH'] = str(venv)                   # for ament_index_python (share/)
    out = subprocess.run([str(venv / 'bin' / 'python'), '-c', LOOKUP,
                          json.dumps({'packages': PACKAGES, 'configs': configs})],
                         cwd=outside, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert not [p for p in got['sys_path'] if p.startswith(str(REPO))
                and not p.startswith(str(REPO / '.venv'))], got['sys_path']
    for pkg, module in got['modules'].items():
        assert module.startswith(str(venv)), f'{pkg} imported from {module}, not the wheel'
    for name, pkg in configs.items():
        path, text = got['files'][name]
        assert text is not None, f'{name}: not in the wheel of {pkg} (package_data) at {path}'
        assert path.startswith(str(venv)) and path.endswith(f'/{pkg}/config/{name}'), path
        assert text == (REPO / 'config' / name).read_text(), name
        assert got['share'][name] == text, f'{name}: not in share/{pkg}/config (data_files)'
    hw_path, hw_is_table_one = got['hardware']
    assert hw_path.startswith(str(venv)) and hw_is_table_one
    assert got['system'].startswith(str(venv))
    for pkg in PACKAGES:          # ament resource markers: the packages are visible to ROS tools
        assert (venv / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
