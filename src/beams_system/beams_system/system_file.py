"""The system file: which node processes to start, with which parameters, and how to restart them.

ROS ``launch`` is not available as a wheel, so this small YAML format replaces a launch file::

    system:
      name: default
      scenario: scenario_default.yaml        # see "Relative paths" below; passed as scenario_file
      startup_timeout_s: 30
      expect_topics: [/beams/beacons, /odom]  # must have a publisher before the run counts as up
      nodes:
        - name: robot_sim                    # also the ROS node name (-r __node:=)
          package: robot_sim                 # a package installed in the venv
          executable: robot_sim_node         # one of its console scripts
          namespace: /                       # -r __ns:=
          params_files: [robot_sim.yaml]     # --params-file, see "Relative paths" below
          parameters: {rate_hz: 50.0}        # -p name:=value
          scenario: true                     # pass -p scenario_file:=<scenario>
          per_beacon: false                  # one process per scenario beacon (beacon nodes)
          restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}

Relative paths: a relative ``scenario:`` is looked up beside the system file, then in the
``config/`` of package ``beams_system`` (which ships the scenarios); a relative parameter file of
a node beside the system file, then in the ``config/`` of that node's ``package`` (which ships its
parameter file): ``interfaces_py.package_files.find_config``. So the installed default system
(package data of ``beams_system``) finds ``robot_sim.yaml`` in package ``robot_sim``, and a copy
of it in your own folder uses the files you put beside it and the shipped ones for the rest.
Paths keep the symlinks they were given (``config/x.yaml`` stays that, not its target).

Everything is checked before anything starts: an unknown key, a package or executable that is not
installed, a missing parameter file, a malformed value -- each refused with the file, the line and
the key, and what to do about it.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import re
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from interfaces_py import scenario_binding
from interfaces_py.errors import ConfigError
from interfaces_py.package_files import absolute, find_config
from interfaces_py.scenario import Scenario, load_scenario

RESTART_POLICIES = ('never', 'on-failure', 'always')
SYSTEM_PACKAGE = 'beams_system'        # ships the system files and scenarios (package data)
_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_NS_RE = re.compile(r'^/([A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*)?$')


@dataclass(frozen=True)
class RestartPolicy:
    policy: str = 'on-failure'
    max_restarts: int = 3
    backoff_s: float = 0.5
    backoff_max_s: float = 5.0


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    command: tuple[str, ...]           # the resolved console script
    namespace: str
    params_files: tuple[Path, ...]
    parameters: dict[str, Any]
    restart: RestartPolicy
    required: bool = True
    robot: str = ''                    # namespace of the robot it belongs to ('' = shared)
    # What the scenario decides for this node (parameter -> Bound) and derived settings; the
    # node applies the same binding itself from scenario_file (interfaces_py.scenario_binding).
    bound: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def fqn(self) -> str:
        return (self.namespace.rstrip('/') + '/' + self.name)

    def argv(self) -> list[str]:
        args = list(self.command) + ['--ros-args', '-r', f'__node:={self.name}',
                                     '-r', f'__ns:={self.namespace}']
        for path in self.params_files:
            args += ['--params-file', str(path)]
        for key, value in self.parameters.items():
            args += ['-p', f'{key}:={_param_literal(value)}']
        return args


@dataclass(frozen=True)
class SystemSpec:
    path: Path
    name: str
    nodes: tuple[NodeSpec, ...]
    expect_topics: tuple[str, ...]
    startup_timeout_s: float
    scenario: Scenario | None
    robots: tuple[str, ...] = field(default=())
    skipped: tuple[tuple[str, str], ...] = ()   # (node, why): nothing to model in the scenario


def _param_literal(value: Any) -> str:
    """Render a value for ``-p name:=value`` (YAML flow syntax, which rcl parses)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return json.dumps(value) if (value == '' or any(c in value for c in ' :[]{},#')) \
            else value
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_param_literal(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _line_index(node: yaml.Node, path: tuple = (), out: dict | None = None) -> dict:
    """Map every key path of a composed YAML document to its 1-based line number."""
    out = {} if out is None else out
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = path + (k.value,)
            out[key] = k.start_mark.line + 1
            _line_index(v, key, out)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _line_index(v, path + (i,), out)
    return out


class _Checker:
    def __init__(self, path: Path, lines: dict) -> None:
        self.path, self.lines = path, lines

    def where(self, keypath: tuple) -> str:
        """``file:line: key.path`` of a key (the line of its nearest ancestor present)."""
        line = None
        for n in range(len(keypath), -1, -1):
            if keypath[:n] in self.lines:
                line = self.lines[keypath[:n]]
                break
        key = '.'.join(f'[{k}]' if isinstance(k, int) else str(k) for k in keypath) \
            .replace('.[', '[')
        return f'{self.path}:{line}: {key}' if line else f'{self.path}: {key}'

    def fail(self, keypath: tuple, problem: str, fix: str = ''):
        raise ConfigError(f'{self.where(keypath)}: {problem}' + (f'. Fix: {fix}' if fix else ''))

    def mapping(self, value, keypath, allowed, required=()):
        if not isinstance(value, dict):
            self.fail(keypath, f'must be a mapping, got {type(value).__name__}')
        for k in value:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), sorted(allowed), n=1, cutoff=0.6)
                self.fail(keypath + (k,), 'unknown key',
                          f'did you mean {close[0]!r}?' if close else
                          f'allowed keys are {", ".join(sorted(allowed))}')
        for k in required:
            if k not in value:
                self.fail(keypath, f'missing required key {k!r}')
        return value


def _also(tried: list[Path]) -> str:
    """' (nor in ...)' naming the other places a relative file was looked for."""
    rest = [str(t.parent) for t in tried[1:]]
    return f' (nor in {", ".join(rest)})' if rest else ''


def resolve_executable(package: str, executable: str) -> tuple[str, ...] | None:
    """The command running ``executable`` of installed ``package`` (its console script), or None."""
    try:
        dist = metadata.distribution(package)
    except metadata.PackageNotFoundError:
        return None
    for ep in dist.entry_points:
        if ep.group == 'console_scripts' and ep.name == executable:
            import sys
            script = Path(sys.executable).parent / executable
            if script.exists():
                return (str(script),)
            return (sys.executable, '-c', f'import sys; from {ep.module} import {ep.attr} as m; '
                                          f'sys.exit(m())')
    return None


def _executables(package: str) -> list[str]:
    try:
        dist = metadata.distribution(package)
    except metadata.PackageNotFoundError:
        return []
    return sorted(ep.name for ep in dist.entry_points if ep.group == 'console_scripts')


def load_system(path: str | Path, overrides: dict | None = None,
                scenario_path: str | Path | None = None) -> SystemSpec:
    """Read and validate a system file; ConfigError (file:line: key: problem. Fix: ...) on error.

    overrides: {node: {parameter: value}} from ``--param``; scenario_path: replaces the file's
    ``system.scenario`` (``--scenario``). Every node whose executable models something the
    scenario describes is given the scenario (``scenario: false`` opts out), and an explicit
    parameter that contradicts it is refused naming both places (scenario_binding)."""
    path, _ = find_config(path, Path.cwd(), SYSTEM_PACKAGE)
    if not path.is_file():
        raise ConfigError(f'{path}: system file not found. Fix: pass an existing file to '
                          f'--system, or the name of one shipped with {SYSTEM_PACKAGE} '
                          f'(e.g. system_default.yaml, two_robots.yaml)')
    text = path.read_text()
    try:
        composed = yaml.compose(text)
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from exc
    c = _Checker(path, _line_index(composed) if composed is not None else {})
    c.mapping(doc, (), {'system'}, ('system',))
    sysd = c.mapping(doc['system'], ('system',),
                     {'name', 'scenario', 'startup_timeout_s', 'expect_topics', 'nodes', 'robots'},
                     ('nodes',))
    base = path.parent
    name = sysd.get('name', path.stem)

    scenario = None
    if scenario_path is not None:
        spath, _ = find_config(scenario_path, Path.cwd(), SYSTEM_PACKAGE)
        if not spath.is_file():
            raise ConfigError(f'--scenario {scenario_path}: scenario file not found')
        scenario = load_scenario(spath)
    elif 'scenario' in sysd:
        spath, tried = find_config(str(sysd['scenario']), base, SYSTEM_PACKAGE)
        if not spath.is_file():
            c.fail(('system', 'scenario'), f'scenario file {spath} not found{_also(tried)}',
                   'give a path relative to the system file')
        scenario = load_scenario(spath)

    timeout = sysd.get('startup_timeout_s', 30.0)
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0:
        c.fail(('system', 'startup_timeout_s'), f'must be a positive number, got {timeout!r}')

    robots = sysd.get('robots', [])
    if not isinstance(robots, list) or not all(isinstance(r, str) and _NS_RE.match(r)
                                               for r in robots):
        c.fail(('system', 'robots'), f'must be a list of namespaces like /robot1, got {robots!r}')

    expect = sysd.get('expect_topics', [])
    if not isinstance(expect, list) or not all(isinstance(t, str) and t.startswith('/')
                                               for t in expect):
        c.fail(('system', 'expect_topics'), 'must be a list of absolute topic names',
               'write e.g. [/odom, /beams/bearings]')

    nodes_doc = sysd['nodes']
    if not isinstance(nodes_doc, list) or not nodes_doc:
        c.fail(('system', 'nodes'), 'must be a non-empty list of nodes')
    nodes: list[NodeSpec] = []
    skipped: list[tuple[str, str]] = []
    skipped_topics: set[str] = set()
    for i, nd in enumerate(nodes_doc):
        kp = ('system', 'nodes', i)
        c.mapping(nd, kp, {'name', 'package', 'executable', 'namespace', 'params_files',
                           'parameters', 'scenario', 'per_beacon', 'restart', 'required',
                           'per_robot'},
                  ('name', 'package', 'executable'))
        node_name = nd['name']
        if not isinstance(node_name, str) or not _NAME_RE.match(node_name):
            c.fail(kp + ('name',), f'{node_name!r} is not a valid ROS node name',
                   'use letters, digits and underscores, starting with a letter')
        package, exe = nd['package'], nd['executable']
        command = resolve_executable(str(package), str(exe))
        if command is None:
            known = _executables(str(package))
            if not known:
                c.fail(kp + ('package',), f'package {package!r} is not installed in this '
                                          f'environment', 'run the README command (it installs '
                                                          'src/*) or fix the package name')
            c.fail(kp + ('executable',), f'package {package!r} has no executable {exe!r}',
                   f'use one of {", ".join(known)}')
        ns = nd.get('namespace', '/')
        if not isinstance(ns, str) or not _NS_RE.match(ns):
            c.fail(kp + ('namespace',), f'{ns!r} is not a valid namespace',
                   'write e.g. / or /robot1')
        pfiles = nd.get('params_files', [])
        if not isinstance(pfiles, list):
            c.fail(kp + ('params_files',), 'must be a list of file names')
        resolved = []
        for j, pf in enumerate(pfiles):
            p, tried = find_config(str(pf), base, str(package))
            if not p.is_file():
                c.fail(kp + ('params_files', j), f'parameter file {p} not found{_also(tried)}',
                       'give a path relative to the system file')
            try:
                yaml.safe_load(p.read_text())
            except yaml.YAMLError as exc:
                c.fail(kp + ('params_files', j), f'parameter file {p} is not valid YAML: {exc}')
            resolved.append(absolute(p))
        params = nd.get('parameters', {})
        if not isinstance(params, dict):
            c.fail(kp + ('parameters',), 'must be a mapping of parameter: value')
        for k, v in params.items():
            if not isinstance(v, (bool, int, float, str, list)):
                c.fail(kp + ('parameters', k), f'unsupported value {v!r}',
                       'use a number, string, bool or list')
        params = dict(params)
        # Where each explicit value was set, to name it when it contradicts the scenario.
        origin = {k: c.where(kp + ('parameters', k)) for k in params}
        if overrides and node_name in overrides:
            params.update(overrides[node_name])
            origin.update({k: f'--param {node_name}.{k}={v}'
                           for k, v in overrides[node_name].items()})
        for flag in ('scenario', 'per_beacon', 'required', 'per_robot'):
            if flag in nd and not isinstance(nd[flag], bool):
                c.fail(kp + (flag,), f'must be true or false, got {nd[flag]!r}')
        binder = scenario_binding.BY_EXECUTABLE.get(str(exe))
        # A node modelling what the scenario describes takes it whenever there is one.
        wants_scenario = nd.get('scenario', binder is not None and scenario is not None)
        if wants_scenario or nd.get('per_beacon'):
            if scenario is None:
                c.fail(kp + ('scenario',), 'the node needs a scenario but system.scenario is '
                                           'not set', 'add system.scenario: <file>')
        if wants_scenario:
            params['scenario_file'] = str(absolute(scenario.path))
        rd = nd.get('restart', {})
        c.mapping(rd, kp + ('restart',), {'policy', 'max_restarts', 'backoff_s', 'backoff_max_s'})
        policy = rd.get('policy', 'on-failure')
        if policy not in RESTART_POLICIES:
            c.fail(kp + ('restart', 'policy'), f'unknown policy {policy!r}',
                   f'use one of {", ".join(RESTART_POLICIES)}')
        max_restarts = rd.get('max_restarts', 3)
        if isinstance(max_restarts, bool) or not isinstance(max_restarts, int) or max_restarts < 0:
            c.fail(kp + ('restart', 'max_restarts'), f'must be an integer >= 0, got '
                                                     f'{max_restarts!r}')
        backoff = rd.get('backoff_s', 0.5)
        backoff_max = rd.get('backoff_max_s', 5.0)
        for key, v in (('backoff_s', backoff), ('backoff_max_s', backoff_max)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
                c.fail(kp + ('restart', key), f'must be a number >= 0, got {v!r}')
        restart = RestartPolicy(policy, max_restarts, float(backoff), float(backoff_max))
        required = nd.get('required', True)
        robots_for = list(robots) if nd.get('per_robot') else [None]
        if nd.get('per_robot') and not robots:
            c.fail(kp + ('per_robot',), 'per_robot needs system.robots', 'add system.robots')
        for robot in robots_for:
            node_ns = robot if robot is not None else ns
            if nd.get('per_beacon'):
                for b in scenario.beacons:
                    bound = scenario_binding.beacon(scenario, b)
                    _refuse_contradictions(f'{node_name}_{b.id}', bound, params, origin)
                    bparams = dict(params, **{k: v.value for k, v in bound.values.items()})
                    nodes.append(NodeSpec(f'{node_name}_{b.id}', str(package), str(exe), command,
                                          node_ns, tuple(resolved), bparams, restart, required,
                                          robot or '', bound.values))
                continue
            bound = scenario_binding.NodeBinding()
            if wants_scenario and binder is not None:
                try:
                    bound = binder(scenario, node_ns,
                                   robot_namespaces=params.get('robot_namespaces') or ())
                except ConfigError as exc:
                    c.fail(kp, str(exc))
                if not bound.applies:
                    skipped.append((node_ns.rstrip('/') + '/' + node_name, bound.reason))
                    served = params.get('robot_namespaces') or [node_ns]
                    skipped_topics.update(_resolve(n, t) for n in served
                                          for t in scenario_binding.OUTPUTS.get(str(exe), ()))
                    continue
                _refuse_contradictions(node_ns.rstrip('/') + '/' + node_name, bound, params,
                                       origin)
            nodes.append(NodeSpec(node_name, str(package), str(exe), command, node_ns,
                                  tuple(resolved), dict(params), restart, required,
                                  robot or '', bound.values, bound.notes))
    if overrides:
        names = {nd.get('name') for nd in nodes_doc if isinstance(nd, dict)}
        for target in overrides:
            if target not in names:
                raise ConfigError(f'{path}: parameter override for unknown node {target!r} '
                                  f'(nodes: {", ".join(sorted(str(n) for n in names))})')
    seen: dict[str, int] = {}
    for i, n in enumerate(nodes):
        if n.fqn in seen:
            c.fail(('system', 'nodes'), f'two nodes resolve to the same name {n.fqn}',
                   'give each node a unique name or namespace')
        seen[n.fqn] = i
    # A node not started publishes nothing: its topics are not waited for.
    expect = [t for t in expect if t not in skipped_topics]
    return SystemSpec(path, str(name), tuple(nodes), tuple(expect), float(timeout), scenario,
                      tuple(robots), tuple(skipped))


def with_sim_time(spec: SystemSpec) -> SystemSpec:
    """Every node started with ``-p use_sim_time:=true`` (``beams-system run --use-sim-time``):
    rclpy's own parameter, the node clock then follows ``/clock`` (``beams-bag play``)."""
    nodes = tuple(dataclasses.replace(n, parameters={**n.parameters, 'use_sim_time': True})
                  for n in spec.nodes)
    return dataclasses.replace(spec, nodes=nodes)


RECORDER_NAME = 'beams_bag_recorder'


def recorder_spec(record_dir: str | Path, use_sim_time: bool = False,
                  robots: tuple[str, ...] = ()) -> NodeSpec:
    """The recorder process of ``beams-system run --record DIR``: ``beams-bag record DIR`` as one
    more supervised node (never restarted: a second recorder could not reuse DIR), subscribed to
    the system's topics of every robot namespace from the start."""
    command = resolve_executable('beams_system', 'beams-bag')
    if command is None:
        raise ConfigError('--record: the beams-bag command of package beams_system is not '
                          'installed. Fix: bash tools/ensure_venv.sh')
    path = Path(record_dir)
    if path.exists():
        raise ConfigError(f'--record {path}: exists already; a recording is never overwritten. '
                          f'Fix: give a new directory')
    params = {'use_sim_time': True} if use_sim_time else {}
    return NodeSpec(RECORDER_NAME, 'beams_system', 'beams-bag',
                    tuple(command) + ('record', str(path.resolve()), '--system-topics')
                    + (tuple(robots) or ('/',)), '/', (), params, RestartPolicy('never', 0))


def _resolve(namespace: str, topic: str) -> str:
    return topic if topic.startswith('/') else namespace.rstrip('/') + '/' + topic


def _refuse_contradictions(node: str, binding, params: dict, origin: dict) -> None:
    """ConfigError naming both places when an explicit parameter disagrees with the scenario."""
    for name, value, bound in scenario_binding.contradictions(binding, params):
        raise ConfigError(
            f'{origin.get(name, "parameter")}: {node}.{name} = '
            f'{scenario_binding.format_value(value)} contradicts the scenario, which says '
            f'{scenario_binding.format_value(bound.value)} ({bound.source}). Fix: remove the '
            f'explicit value (the node takes the scenario\'s), or change the scenario')
