"""``beams-system``: the orchestrator's command line (ROS ``launch`` is not available as a wheel).

    beams-system run [--system FILE] [--duration S] [--report FILE.json] [--plot FILE.png]
    beams-system check [--system FILE]        validate a system file, start nothing
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from interfaces_py.errors import ConfigError

from .system_file import load_system


def default_system_file() -> Path:
    """config/system_default.yaml of the workspace this package is installed from."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / 'config' / 'system_default.yaml'
        if candidate.is_file():
            return candidate
    return Path('config/system_default.yaml')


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='beams-system', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='start the system, supervise it, stop it, report')
    run.add_argument('--system', type=Path, default=None,
                     help='system file (default: config/system_default.yaml)')
    run.add_argument('--duration', type=float, default=None,
                     help='seconds to run once the system is up (default: until SIGINT)')
    run.add_argument('--report', default=None, help='write the run report JSON here')
    run.add_argument('--plot', default=None, help='write the run plot PNG here')
    run.add_argument('--log-dir', default=None, help='ROS_LOG_DIR of the nodes and system.log')
    run.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                     help='override a node parameter (YAML value), e.g. '
                          'localization.use_beams=false; repeatable')
    check = sub.add_parser('check', help='validate a system file and exit')
    check.add_argument('--system', type=Path, default=None)
    args = parser.parse_args(argv)

    path = args.system or default_system_file()
    try:
        overrides = parse_overrides(getattr(args, 'param', []))
        spec = load_system(path, overrides)
    except ConfigError as exc:
        print(f'beams-system: {exc}', file=sys.stderr)
        print('beams-system: nothing was started', file=sys.stderr)
        return 2
    if args.command == 'check':
        for n in spec.nodes:
            print(f'{n.fqn}: {" ".join(n.argv())}')
        print(f'{path}: OK ({len(spec.nodes)} node processes)')
        return 0
    if args.duration is not None and args.duration <= 0:
        print('beams-system: --duration must be > 0', file=sys.stderr)
        return 2
    from .supervisor import Supervisor

    return Supervisor(spec, log_dir=args.log_dir).run(args.duration, args.report, args.plot)


if __name__ == '__main__':
    sys.exit(main())
