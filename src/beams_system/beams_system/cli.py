"""``beams-system``: the orchestrator's command line (ROS ``launch`` is not available as a wheel).

    beams-system run [--system FILE] [--scenario FILE] [--duration S] [--report FILE.json]
                     [--plot FILE.png] [--param NODE.NAME=VALUE ...] [--record DIR]
                     [--use-sim-time]
    beams-system check [--system FILE] [--scenario FILE] [--param ...] [--use-sim-time]
                                              validate, print what each node will run with

--record DIR writes every topic of the run into a rosbag2 directory (beams-bag record);
--use-sim-time starts every node with use_sim_time:=true: their clocks follow /clock, which
`beams-bag play` publishes (nothing else does: the nodes' timers wait for it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from interfaces_py.errors import ConfigError

from .system_file import load_system, recorder_spec, with_sim_time


def default_system_file() -> Path:
    """The default system: ``system_default.yaml``, package data of beams_system (the
    repository's ``config/system_default.yaml`` is a symlink to it)."""
    from interfaces_py.package_files import config_file

    return config_file('beams_system', 'system_default.yaml')


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """``['localization.use_beams=false']`` -> ``{'localization': {'use_beams': False}}``."""
    import yaml

    out: dict[str, dict] = {}
    for item in items:
        target, sep, value = item.partition('=')
        node, dot, name = target.partition('.')
        if not sep or not dot or not node or not name:
            raise ConfigError(f'--param {item!r}: expected NODE.NAME=VALUE, e.g. '
                              f'localization.use_beams=false')
        try:
            out.setdefault(node, {})[name] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f'--param {item!r}: value is not valid YAML: {exc}') from exc
    return out


def format_check(spec) -> str:
    """What ``beams-system check`` prints: per node its command and, below it, every value the
    scenario decides (with the scenario key it comes from and any parameter-file value that
    yields to it), the derived settings, and the nodes the scenario leaves nothing to do."""
    from interfaces_py.scenario_binding import format_value, same_value

    lines = []
    if spec.scenario is not None:
        lines.append(f'scenario: {spec.scenario.path} ({spec.scenario.name!r})')
    for n in spec.nodes:
        lines.append(f'{n.fqn}: {" ".join(n.argv())}')
        file_values = params_file_values(n)
        for name, bound in n.bound.items():
            line = f'    {name} = {format_value(bound.value)}    from {bound.source}'
            old = file_values.get(name)
            if old is not None and not same_value(old[0], bound.value):
                line += f' (overrides {format_value(old[0])} of {old[1]})'
            lines.append(line)
        lines.extend(f'    {note}' for note in n.notes)
    for name, why in spec.skipped:
        lines.append(f'{name}: not started: {why}')
    lines.append(f'{spec.path}: OK ({len(spec.nodes)} node processes)')
    return '\n'.join(lines)


_YAML_CACHE: dict = {}


def _yaml_file(path: Path) -> dict:
    """A parameter file's document (a copy), parsed once per file version (path, size, mtime:
    a sweep of offline runs reads the same files for every run)."""
    import copy

    import yaml

    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    doc = _YAML_CACHE.get(key)
    if doc is None:
        doc = _YAML_CACHE[key] = yaml.safe_load(path.read_text()) or {}
    return copy.deepcopy(doc)


def params_file_values(node) -> dict[str, tuple[object, str]]:
    """Parameter values a node's parameter files give it: {name: (value, file)}, later files and
    more specific sections (``/**`` < ``/**/name`` < ``/ns/name``) winning, as rcl applies them."""
    out: dict[str, tuple[object, str]] = {}
    fqn = node.fqn
    for path in node.params_files:
        doc = _yaml_file(path)
        sections = []
        for key, body in doc.items():
            key = str(key)
            if key in ('/**', '**'):
                rank = 0
            elif key in (f'/**/{node.name}', node.name):
                rank = 1
            elif '/' + key.lstrip('/') == fqn:
                rank = 2
            else:
                continue
            sections.append((rank, (body or {}).get('ros__parameters', {}) or {}))
        for _, params in sorted(sections, key=lambda s: s[0]):
            out.update({k: (v, path.name) for k, v in params.items()})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='beams-system', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='start the system, supervise it, stop it, report')
    run.add_argument('--system', type=Path, default=None,
                     help='system file, or the name of one shipped with beams_system '
                          '(default: system_default.yaml, the default system)')
    run.add_argument('--scenario', type=Path, default=None,
                     help='scenario file replacing the system file\'s system.scenario (your own '
                          'site); every node that models the world takes it')
    run.add_argument('--duration', type=float, default=None,
                     help='seconds to run once the system is up (default: until SIGINT)')
    run.add_argument('--report', default=None, help='write the run report JSON here')
    run.add_argument('--plot', default=None, help='write the run plot PNG here')
    run.add_argument('--log-dir', default=None, help='ROS_LOG_DIR of the nodes and system.log')
    run.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                     help='override a node parameter (YAML value), e.g. '
                          'localization.use_beams=false; repeatable')
    run.add_argument('--record', type=Path, default=None, metavar='DIR',
                     help='record every topic of the run into DIR (rosbag2: metadata.yaml + '
                          'MCAP; must not exist)')
    run.add_argument('--use-sim-time', action='store_true',
                     help='start every node with use_sim_time:=true (clock from /clock, e.g. '
                          'beams-bag play)')
    check = sub.add_parser('check', help='validate a system file, print each node\'s command '
                                         'and the values the scenario decides for it, and exit')
    check.add_argument('--system', type=Path, default=None)
    check.add_argument('--scenario', type=Path, default=None)
    check.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE')
    check.add_argument('--use-sim-time', action='store_true')
    args = parser.parse_args(argv)

    path = args.system or default_system_file()
    try:
        overrides = parse_overrides(args.param)
        spec = load_system(path, overrides, args.scenario)
        if args.use_sim_time:
            spec = with_sim_time(spec)
        recorder = None
        if args.command == 'run' and args.record is not None:
            recorder = recorder_spec(args.record, args.use_sim_time, spec.robots)
    except ConfigError as exc:
        print(f'beams-system: {exc}', file=sys.stderr)
        print('beams-system: nothing was started', file=sys.stderr)
        return 2
    if args.command == 'check':
        print(format_check(spec))
        return 0
    if args.duration is not None and args.duration <= 0:
        print('beams-system: --duration must be > 0', file=sys.stderr)
        return 2
    from .supervisor import Supervisor

    return Supervisor(spec, log_dir=args.log_dir, recorder=recorder).run(
        args.duration, args.report, args.plot)


if __name__ == '__main__':
    sys.exit(main())
