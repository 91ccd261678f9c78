"""The scenario file: the world (beacons, receivers, table), the robot and its trajectory, the noise.

One YAML file describes a simulated run so that a user can try their own layout without touching
code. Every key is validated: an unknown key (a typo), a wrong type or an impossible value stops
start-up with a message naming the file and the key path, e.g.
``config/scenario_default.yaml: trajectory.speed_mps: must be > 0, got -0.5``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError


@dataclass(frozen=True)
class BeaconSpec:
    id: int
    x: float
    y: float
    z: float
    code_index: int          # i of C_i = 1^i 0 1^(2Nc-i) 0
    power_w_sr: float
    clock_drift_ppm: float


@dataclass(frozen=True)
class ReceiverSpec:
    id: int
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class Offset:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass(frozen=True)
class Trajectory:
    speed_mps: float
    waypoints: tuple[tuple[float, float], ...]
    loop: bool
    max_yaw_rate_rps: float


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the scenario: where it starts, how its sensors are mounted, where it drives."""

    namespace: str
    initial_pose: tuple[float, float, float]
    turret_offset: Offset
    emitter_offset: Offset
    trajectory: Trajectory
    key: str = 'robot'          # where its mounting is described: 'robot' or 'robots./robot1'


@dataclass(frozen=True)
class IrlpsSlots:
    """IR-LPS time slots: emitters share the 4 MHz carrier, so the receivers measure one robot's
    emitter per slot, in this order, each slot lasting slot_s."""

    slot_s: float
    order: tuple[str, ...]


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    table: tuple[float, float, float, float]   # x_min, x_max, y_min, y_max
    n_codes: int
    bit_period_s: float
    beacons: tuple[BeaconSpec, ...]
    receivers: tuple[ReceiverSpec, ...]
    emitter_height_m: float
    initial_pose: tuple[float, float, float]
    turret_offset: Offset
    emitter_offset: Offset
    trajectory: Trajectory
    noise: dict[str, dict[str, float]] = field(default_factory=dict)
    sensors: dict[str, bool] = field(default_factory=dict)
    robots: tuple[RobotSpec, ...] = ()
    irlps_slots: IrlpsSlots | None = None

    def robot(self, namespace: str = '/') -> RobotSpec:
        """The robot running in ``namespace``: its entry of ``robots`` when the scenario has
        one, else the top-level robot and trajectory (single-robot scenarios)."""
        ns = '/' + namespace.strip('/') if namespace.strip('/') else '/'
        for rb in self.robots:
            if rb.namespace == ns:
                return rb
        if self.robots:
            raise ConfigError(f'{self.path}: robots: no robot for namespace {ns} (have '
                              f'{", ".join(r.namespace for r in self.robots)})')
        return RobotSpec(ns, self.initial_pose, self.turret_offset, self.emitter_offset,
                         self.trajectory, 'robot')

    def beacon(self, beacon_id: int) -> BeaconSpec:
        for b in self.beacons:
            if b.id == beacon_id:
                return b
        raise ConfigError(f'{self.path}: beacons: no beacon with id {beacon_id}')


# Noise sections and their keys (all non-negative floats); defaults are the papers' levels.
NOISE_DEFAULTS: dict[str, dict[str, float]] = {
    'odometry': {
        'linear_std_per_m': 0.01,        # metres of error per metre travelled (1 sigma)
        'angular_std_per_rad': 0.01,     # radians of error per sqrt(radian) turned
        'angular_std_per_m': 0.005,      # radians of heading error per metre travelled
        'wheel_radius_error': 0.0,       # relative systematic error of the wheel radius (signed)
        'slip_probability': 0.0,         # chance per update of a wheel slip event
    },
}


# A wheel a little smaller than nominal is as real as a larger one; a slip is a probability.
_NOISE_LIMITS = {'wheel_radius_error': {'gt': -0.5, 'lt': 0.5},
                 'slip_probability': {'ge': 0.0, 'le': 1.0}}


class _Reader:
    """Walks a YAML mapping, reporting errors as ``file: key.path: problem``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, problem: str):
        raise ConfigError(f'{self.path}: {key}: {problem}')

    def mapping(self, node: Any, key: str, allowed: set[str], required: set[str] = frozenset()):
        if not isinstance(node, dict):
            self.fail(key or '<top>', f'must be a mapping, got {type(node).__name__}')
        for k in node:
            if k not in allowed:
                self.fail(f'{key}.{k}' if key else str(k),
                          f'unknown key (allowed: {", ".join(sorted(allowed))})')
        for k in required:
            if k not in node:
                self.fail(f'{key}.{k}' if key else k, 'missing required key')
        return node

    def number(self, node: dict, name: str, key: str, default: float | None = None, *,
               gt: float | None = None, ge: float | None = None, lt: float | None = None,
               le: float | None = None) -> float:
        full = f'{key}.{name}' if key else name
        if name not in node:
            if default is None:
                self.fail(full, 'missing required number')
            return float(default)
        v = node[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(full, f'must be a finite number, got {v!r}')
        if gt is not None and not v > gt:
            self.fail(full, f'must be > {gt}, got {v}')
        if ge is not None and not v >= ge:
            self.fail(full, f'must be >= {ge}, got {v}')
        if lt is not None and not v < lt:
            self.fail(full, f'must be < {lt}, got {v}')
        if le is not None and not v <= le:
            self.fail(full, f'must be <= {le}, got {v}')
        return float(v)

    def integer(self, node: dict, name: str, key: str, default: int | None = None, *,
                ge: int | None = None) -> int:
        full = f'{key}.{name}' if key else name
        if name not in node:
            if default is None:
                self.fail(full, 'missing required integer')
            return default
        v = node[name]
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(full, f'must be an integer, got {v!r}')
        if ge is not None and v < ge:
            self.fail(full, f'must be >= {ge}, got {v}')
        return v

    def boolean(self, node: dict, name: str, key: str, default: bool) -> bool:
        v = node.get(name, default)
        if not isinstance(v, bool):
            self.fail(f'{key}.{name}' if key else name, f'must be true or false, got {v!r}')
        return v

    def offset(self, node: dict, name: str, key: str, default_z: float) -> Offset:
        sub = node.get(name, {})
        full = f'{key}.{name}'
        self.mapping(sub, full, {'x', 'y', 'z'})
        return Offset(self.number(sub, 'x', full, 0.0), self.number(sub, 'y', full, 0.0),
                      self.number(sub, 'z', full, default_z, ge=0.0))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (ConfigError naming file and key on any problem)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f'{path}: scenario file not found')
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from exc
    r = _Reader(path)
    top = r.mapping(doc, '', {'name', 'table', 'beams', 'beacons', 'receivers', 'robot',
                              'trajectory', 'noise', 'sensors', 'robots', 'irlps_slots'},
                    {'beacons', 'receivers', 'trajectory'})
    name = top.get('name', path.stem)
    if not isinstance(name, str):
        r.fail('name', f'must be a string, got {name!r}')

    table = r.mapping(top.get('table', {}), 'table', {'x_min', 'x_max', 'y_min', 'y_max'})
    x_min, x_max = r.number(table, 'x_min', 'table', 0.0), r.number(table, 'x_max', 'table', 3.0)
    y_min, y_max = r.number(table, 'y_min', 'table', 0.0), r.number(table, 'y_max', 'table', 2.0)
    if not (x_max > x_min and y_max > y_min):
        r.fail('table', f'x_max must exceed x_min and y_max y_min, got {table}')

    beams = r.mapping(top.get('beams', {}), 'beams', {'n_codes', 'bit_period_s',
                                                       'beacon_height_m', 'power_w_sr'})
    n_codes = r.integer(beams, 'n_codes', 'beams', 5, ge=1)
    bit_period = r.number(beams, 'bit_period_s', 'beams', 30.8e-6, gt=0.0, lt=1e-3)
    beacon_z = r.number(beams, 'beacon_height_m', 'beams', 0.35)
    power = r.number(beams, 'power_w_sr', 'beams', 0.08, gt=0.0)

    if not isinstance(top['beacons'], list) or not top['beacons']:
        r.fail('beacons', 'must be a non-empty list of {id, x, y}')
    beacons = []
    for i, b in enumerate(top['beacons']):
        key = f'beacons[{i}]'
        r.mapping(b, key, {'id', 'x', 'y', 'z', 'code_index', 'power_w_sr', 'clock_drift_ppm'},
                  {'id', 'x', 'y'})
        bid = r.integer(b, 'id', key, ge=0)
        code_index = r.integer(b, 'code_index', key, i + 1, ge=1)
        if code_index > n_codes:
            r.fail(f'{key}.code_index', f'must be <= beams.n_codes = {n_codes}, got {code_index}')
        beacons.append(BeaconSpec(bid, r.number(b, 'x', key), r.number(b, 'y', key),
                                  r.number(b, 'z', key, beacon_z), code_index,
                                  r.number(b, 'power_w_sr', key, power, gt=0.0),
                                  r.number(b, 'clock_drift_ppm', key, 0.0, ge=-1e4, le=1e4)))
    _unique(r, 'beacons', [b.id for b in beacons], 'id')
    _unique(r, 'beacons', [b.code_index for b in beacons], 'code_index')

    if not isinstance(top['receivers'], list):
        r.fail('receivers', 'must be a list of {id, x, y, z}')
    receivers = []
    for i, rc in enumerate(top['receivers']):
        key = f'receivers[{i}]'
        r.mapping(rc, key, {'id', 'x', 'y', 'z'}, {'id', 'x', 'y', 'z'})
        receivers.append(ReceiverSpec(r.integer(rc, 'id', key, ge=0), r.number(rc, 'x', key),
                                      r.number(rc, 'y', key), r.number(rc, 'z', key, gt=0.0)))
    _unique(r, 'receivers', [rc.id for rc in receivers], 'id')

    initial, turret, emitter = _robot_section(r, top.get('robot', {}), 'robot', beacon_z,
                                              receivers)
    table_box = (x_min, x_max, y_min, y_max)
    trajectory = _trajectory(r, top['trajectory'], 'trajectory', table_box)
    emitter_height = emitter.z

    robots = []
    robots_doc = top.get('robots', {})
    if not isinstance(robots_doc, dict):
        r.fail('robots', 'must be a mapping of namespace: {initial_pose, trajectory, ...}')
    for ns, rd in robots_doc.items():
        key = f'robots.{ns}'
        if not isinstance(ns, str) or not ns.startswith('/') or len(ns) < 2:
            r.fail(key, 'a robot is keyed by its namespace, like /robot1')
        r.mapping(rd, key, {'initial_pose', 'turret_offset', 'emitter_offset', 'trajectory'},
                  {'initial_pose', 'trajectory'})
        sub = {k: rd[k] for k in ('initial_pose', 'turret_offset', 'emitter_offset') if k in rd}
        sub.setdefault('turret_offset', top.get('robot', {}).get('turret_offset', {}))
        sub.setdefault('emitter_offset', top.get('robot', {}).get('emitter_offset', {}))
        rinit, rturret, remitter = _robot_section(r, sub, key, beacon_z, receivers)
        robots.append(RobotSpec(ns, rinit, rturret, remitter,
                                _trajectory(r, rd['trajectory'], f'{key}.trajectory', table_box),
                                key))

    slots = None
    if 'irlps_slots' in top:
        sd = r.mapping(top['irlps_slots'], 'irlps_slots', {'slot_s', 'order'}, {'slot_s', 'order'})
        order = sd['order']
        names = {rb.namespace for rb in robots}
        if not isinstance(order, list) or not order or not all(isinstance(o, str) for o in order):
            r.fail('irlps_slots.order', 'must be a non-empty list of robot namespaces')
        for i, o in enumerate(order):
            if o not in names:
                r.fail(f'irlps_slots.order[{i}]', f'{o!r} is not a robot of robots: '
                                                  f'{", ".join(sorted(names)) or "(none)"}')
        slots = IrlpsSlots(r.number(sd, 'slot_s', 'irlps_slots', gt=0.0, le=10.0), tuple(order))

    noise_doc = r.mapping(top.get('noise', {}), 'noise', set(NOISE_DEFAULTS))
    noise: dict[str, dict[str, float]] = {}
    for section, defaults in NOISE_DEFAULTS.items():
        sub = r.mapping(noise_doc.get(section, {}), f'noise.{section}', set(defaults))
        noise[section] = {k: r.number(sub, k, f'noise.{section}', d,
                                      **_NOISE_LIMITS.get(k, {'ge': 0.0}))
                          for k, d in defaults.items()}

    sensors_doc = r.mapping(top.get('sensors', {}), 'sensors', {'beams', 'irlps'})
    sensors = {k: r.boolean(sensors_doc, k, 'sensors', True) for k in ('beams', 'irlps')}

    return Scenario(path, name, (x_min, x_max, y_min, y_max), n_codes, bit_period,
                    tuple(beacons), tuple(receivers), emitter_height, initial, turret, emitter,
                    trajectory, noise, sensors, tuple(robots), slots)


def load_scenario_param(node, path: str) -> Scenario:
    """``load_scenario`` for a node's ``scenario_file`` parameter: a problem names the parameter
    and the file (start-up stops)."""
    try:
        return load_scenario(path)
    except ConfigError as exc:
        raise ConfigError(f'parameter {node.get_fully_qualified_name()}.scenario_file: '
                          f'{exc}') from exc


def _robot_section(r: _Reader, robot: Any, key: str, beacon_z: float, receivers):
    robot = r.mapping(robot, key, {'initial_pose', 'turret_offset', 'emitter_offset'})
    ip = r.mapping(robot.get('initial_pose', {}), f'{key}.initial_pose', {'x', 'y', 'yaw'})
    initial = (r.number(ip, 'x', f'{key}.initial_pose', 0.5),
               r.number(ip, 'y', f'{key}.initial_pose', 0.5),
               r.number(ip, 'yaw', f'{key}.initial_pose', 0.0))
    turret = r.offset(robot, 'turret_offset', key, beacon_z)
    emitter = r.offset(robot, 'emitter_offset', key, 0.5)  # Table I: MR emitter at 0.5 m
    if receivers and any(rc.z <= emitter.z for rc in receivers):
        r.fail(f'{key}.emitter_offset.z', f'emitter at {emitter.z} m must be below every '
                                          f'receiver')
    return initial, turret, emitter


def _trajectory(r: _Reader, traj: Any, key: str, table) -> Trajectory:
    x_min, x_max, y_min, y_max = table
    traj = r.mapping(traj, key, {'speed_mps', 'waypoints', 'loop', 'max_yaw_rate_rps'},
                     {'speed_mps', 'waypoints'})
    speed = r.number(traj, 'speed_mps', key, gt=0.0, le=5.0)
    yaw_rate = r.number(traj, 'max_yaw_rate_rps', key, 2.0, gt=0.0)
    wps = traj['waypoints']
    if not isinstance(wps, list) or len(wps) < 2:
        r.fail(f'{key}.waypoints', 'must be a list of at least two [x, y] points')
    waypoints = []
    for i, wp in enumerate(wps):
        if not (isinstance(wp, list) and len(wp) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool)
                        and math.isfinite(c) for c in wp)):
            r.fail(f'{key}.waypoints[{i}]', f'must be [x, y] numbers, got {wp!r}')
        if not (x_min <= wp[0] <= x_max and y_min <= wp[1] <= y_max):
            r.fail(f'{key}.waypoints[{i}]', f'{wp} is outside the table '
                                            f'[{x_min}, {x_max}] x [{y_min}, {y_max}]')
        waypoints.append((float(wp[0]), float(wp[1])))
    return Trajectory(speed, tuple(waypoints), r.boolean(traj, 'loop', key, True), yaw_rate)


def _unique(r: _Reader, key: str, values: list, what: str) -> None:
    seen = set()
    for i, v in enumerate(values):
        if v in seen:
            r.fail(f'{key}[{i}].{what}', f'duplicate {what} {v}')
        seen.add(v)
