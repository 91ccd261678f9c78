"""The installed ROS set is ROS 2 Jazzy, exactly as requirements.txt pins it (DESIGN.md section 1):
the design card's metapackages by name, everything they pull in pinned, nothing of another
distribution (an unpinned ros-* name resolves to a newer one and replaces the Jazzy core)."""

import re
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REQUIREMENTS = Path(__file__).resolve().parents[2] / 'requirements.txt'
METAPACKAGES = {'ros-jazzy-rclpy': '7.1.6', 'ros-jazzy-common-interfaces': '5.3.6'}


def _pins() -> dict[str, str]:
    pins = {}
    for line in REQUIREMENTS.read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        req = Requirement(line)
        specs = list(req.specifier)
        assert len(specs) == 1 and specs[0].operator == '==', f'{line}: not pinned with =='
        pins[canonicalize_name(req.name)] = specs[0].version
    return pins


def _installed_ros() -> dict[str, metadata.Distribution]:
    out = {}
    for dist in metadata.distributions():
        name = canonicalize_name(dist.metadata['Name'])
        if name.startswith('ros-'):
            assert name not in out, f'{name} installed twice'
            out[name] = dist
    return out


def test_design_card_metapackages_are_declared_by_name():
    pins = _pins()
    text = REQUIREMENTS.read_text()
    assert re.search(r'^ros-jazzy-rclpy\[fastrtps\]==7\.1\.6$', text, re.M)
    for name, version in METAPACKAGES.items():
        assert pins[name] == version


def test_every_installed_ros_distribution_is_a_pinned_jazzy_one():
    pins = _pins()
    installed = _installed_ros()
    assert set(METAPACKAGES) <= set(installed)
    for name, dist in installed.items():
        assert name in pins, f'{name} {dist.version} is installed but not pinned in ' \
                             f'requirements.txt'
        assert dist.version == pins[name], f'{name}: installed {dist.version}, pinned ' \
                                           f'{pins[name]}'
    missing = {n for n in pins if n.startswith('ros-')} - set(installed)
    assert not missing, f'pinned but not installed: {sorted(missing)}'
    # Jazzy's versions of the core and of common_interfaces (9.x rclpy / 5.5.x messages are a
    # later distribution's)
    assert installed['ros-rclpy'].version == '7.1.6'
    for msgs in ('std-msgs', 'geometry-msgs', 'nav-msgs', 'sensor-msgs', 'diagnostic-msgs',
                 'visualization-msgs', 'common-interfaces'):
        assert installed[f'ros-{msgs}'].version.startswith('5.3.'), msgs


def test_what_the_installed_ros_packages_require_is_pinned_and_satisfied():
    """Walk every Requires-Dist of every installed ros-* distribution (extras as requested):
    each ros-* requirement is pinned, and the pin satisfies it."""
    pins = _pins()
    installed = _installed_ros()
    extras = {'ros-jazzy-rclpy': {'fastrtps'}}
    checked = 0
    for name, dist in installed.items():
        for text in dist.requires or []:
            req = Requirement(text)
            wanted = extras.get(name, set())
            if req.marker is not None and not any(req.marker.evaluate({'extra': e})
                                                  for e in (wanted or {''})):
                continue
            dep = canonicalize_name(req.name)
            if not dep.startswith('ros-'):
                continue
            assert dep in pins, f'{name} requires {text}, which requirements.txt does not pin'
            assert req.specifier.contains(pins[dep], prereleases=True), \
                f'{name} requires {text}, the pin is {dep}=={pins[dep]}'
            checked += 1
    assert checked > 20
    # the fastrtps extra brings the middleware rclpy cannot import without
    assert 'ros-rmw-fastrtps-cpp' in installed
