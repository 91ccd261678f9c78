"""Which node parameters a scenario decides: one table, read by the nodes and by the orchestrator.

The scenario file is the one description of the world. A node that models something the scenario
describes (the turret's mounting, the IR-LPS receivers, the emitter's offset, the beacons' bit
period ...) takes those values from the scenario whenever it is given one, so two nodes can never
simulate and compensate two different robots. The same table serves three places:

- each node, at start-up: the bound values replace what its parameter file says (a parameter
  file holds site-independent defaults; they yield, with a log line naming both values);
- the orchestrator (``beams_system.system_file``): a value set *explicitly* for a node (system-file
  ``parameters`` or ``--param``) that contradicts the scenario is refused before anything starts,
  naming both places; a node with nothing to model (the receivers node of a site without IR-LPS)
  is not started;
- ``beams-system check``, which prints every bound value and where it came from.

Pure Python, no ROS import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

from . import topics
from .scenario import BeaconSpec, RobotSpec, Scenario

# A site needs two receivers for one range difference: with fewer, IR-LPS has nothing to measure.
MIN_IRLPS_RECEIVERS = 2


@dataclass(frozen=True)
class Bound:
    """A parameter value the scenario decides, and the scenario key it comes from."""

    value: Any
    source: str                      # e.g. 'site.yaml: robot.turret_offset'


@dataclass(frozen=True)
class NodeBinding:
    """What a scenario decides for one node.

    values: parameter name -> Bound (strict: an explicit contradicting value is refused);
    applies: False when the node has nothing to model in this scenario (``reason`` says why);
    notes: effective settings derived from the scenario that are not parameters of their own
    (shown by ``beams-system check`` and logged by the node)."""

    values: dict[str, Bound] = field(default_factory=dict)
    applies: bool = True
    reason: str = ''
    notes: tuple[str, ...] = ()


def _where(sc: Scenario, key: str) -> str:
    return f'{sc.path.name}: {key}'


def _robot(sc: Scenario, namespace: str) -> RobotSpec:
    return sc.robot(namespace or '/')


def irlps_available(sc: Scenario) -> bool:
    """True when the site has enough IR-LPS receivers to measure a range difference."""
    return len(sc.receivers) >= MIN_IRLPS_RECEIVERS


def turret_sensor(sc: Scenario, namespace: str = '/', **_: Any) -> NodeBinding:
    """BeAMS turret (simulated, or decoding a real capture stream): its mounting on base_link and
    the code bit period the decoder measures durations in."""
    rb = _robot(sc, namespace)
    src = _where(sc, f'{rb.key}.turret_offset')
    t = rb.turret_offset
    values = {'mount_x': Bound(t.x, src + '.x'), 'mount_y': Bound(t.y, src + '.y'),
              'mount_z': Bound(t.z, src + '.z'),
              'bit_period_s': Bound(sc.bit_period_s, _where(sc, 'beams.bit_period_s'))}
    return NodeBinding(values)


def receivers(sc: Scenario, namespace: str = '/', robot_namespaces=(), **_: Any) -> NodeBinding:
    """IR-LPS cell: the receivers and their ids; the emitter offset of the robot it serves (one
    robot) or the time-slot plan (several: each robot's offset comes from its own section)."""
    if not irlps_available(sc):
        return NodeBinding(applies=False, reason=f'{_where(sc, "receivers")} has '
                           f'{len(sc.receivers)} IR-LPS receiver(s); a range difference needs '
                           f'{MIN_IRLPS_RECEIVERS}')
    src = _where(sc, 'receivers')
    values = {
        'receiver_positions_m': Bound([c for r in sc.receivers for c in (r.x, r.y, r.z)],
                                      src + '[*].x,y,z'),
        'receiver_ids': Bound([r.id for r in sc.receivers], src + '[*].id'),
    }
    notes = []
    if robot_namespaces:
        if sc.irlps_slots is not None:
            values['slot_s'] = Bound(sc.irlps_slots.slot_s, _where(sc, 'irlps_slots.slot_s'))
            values['slot_order'] = Bound(list(sc.irlps_slots.order),
                                         _where(sc, 'irlps_slots.order'))
        for ns in robot_namespaces:
            rb = _robot(sc, ns)
            e = rb.emitter_offset
            notes.append(f'emitter of {ns}: ({e.x:g}, {e.y:g}, {e.z:g}) m from '
                         f'{_where(sc, rb.key + ".emitter_offset")}')
    else:
        rb = _robot(sc, namespace)
        e = rb.emitter_offset
        values['emitter_offset_m'] = Bound([e.x, e.y, e.z],
                                           _where(sc, f'{rb.key}.emitter_offset'))
    x0, x1, y0, y1 = sc.table
    notes.append(f'coverage grid over the table [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m '
                 f'({_where(sc, "table")})')
    return NodeBinding(values, notes=tuple(notes))


def localization(sc: Scenario, namespace: str = '/', **_: Any) -> NodeBinding:
    """Localization: the sensor mounting it compensates and the receiver layout it checks DPOA
    records against. The odometry noise model (process noise) and the sensors in use are derived
    from the scenario too, softly: an explicit ``process_noise_alphas`` is a tuning choice and
    wins; ``use_beams``/``use_irlps`` can only switch a sensor off."""
    rb = _robot(sc, namespace)
    t, e = rb.turret_offset, rb.emitter_offset
    values = {
        # The scenario describes no turret yaw and the simulator models none: 0.
        'turret_offset': Bound([t.x, t.y, 0.0], _where(sc, f'{rb.key}.turret_offset.x,y')),
        'emitter_offset': Bound([e.x, e.y, e.z], _where(sc, f'{rb.key}.emitter_offset')),
    }
    notes = [f'process noise from {_where(sc, "noise.odometry")} (x1.5) unless '
             f'process_noise_alphas is set']
    if sc.receivers:
        src = _where(sc, 'receivers')
        values['receiver_ids'] = Bound([r.id for r in sc.receivers], src + '[*].id')
        values['receiver_positions_m'] = Bound(
            [c for r in sc.receivers for c in (r.x, r.y, r.z)], src + '[*].x,y,z')
    if not irlps_available(sc):
        notes.append(f'IR-LPS off: {_where(sc, "receivers")} has {len(sc.receivers)} '
                     f'receiver(s)')
    for sensor in ('beams', 'irlps'):
        if not sc.sensors.get(sensor, True):
            notes.append(f'{sensor} off: {_where(sc, "sensors." + sensor)} is false')
    return NodeBinding(values, notes=tuple(notes))


def robot_sim(sc: Scenario, namespace: str = '/', **_: Any) -> NodeBinding:
    """The simulated base: trajectory, start pose and odometry noise, all from the scenario."""
    rb = _robot(sc, namespace)
    tr = rb.trajectory
    key = 'trajectory' if rb.key == 'robot' else f'{rb.key}.trajectory'
    return NodeBinding(notes=(f'{len(tr.waypoints)} waypoints at {tr.speed_mps:g} m/s from '
                              f'{_where(sc, key)}',))


def beacon(sc: Scenario, b: BeaconSpec) -> NodeBinding:
    """One beacon node (the orchestrator starts one per scenario beacon): everything it emits."""
    i = sc.beacons.index(b)
    src = _where(sc, f'beacons[{i}]')
    return NodeBinding({
        'id': Bound(b.id, src + '.id'), 'position': Bound([b.x, b.y, b.z], src + '.x,y,z'),
        'code_index': Bound(b.code_index, src + '.code_index'),
        'n_codes': Bound(sc.n_codes, _where(sc, 'beams.n_codes')),
        'bit_period_s': Bound(sc.bit_period_s, _where(sc, 'beams.bit_period_s')),
        'power': Bound(b.power_w_sr, src + '.power_w_sr'),
        'clock_drift_ppm': Bound(b.clock_drift_ppm, src + '.clock_drift_ppm')})


# Executable (console script) -> its binding. The beacon nodes are expanded one per scenario
# beacon by the orchestrator (per_beacon) and take every value from their beacon's entry.
BY_EXECUTABLE: dict[str, Callable[..., NodeBinding]] = {
    'turret_sensor_node': turret_sensor,
    'turret_simulator': turret_sensor,
    'receivers_node': receivers,
    'localization_node': localization,
    'robot_sim_node': robot_sim,
}


# What a node publishes that a system file may wait for: not waited for when the node is not
# started because the scenario gives it nothing to model.
OUTPUTS: dict[str, tuple[str, ...]] = {'receivers_node': (topics.DPOA, topics.COVERAGE)}


def same_value(a: Any, b: Any, rel: float = 1e-9, abs_tol: float = 1e-12) -> bool:
    """Equality of parameter values, numbers compared with a tolerance (YAML writes 0.35 and the
    scenario computes 0.35 as the same float, but 1 and 1.0 must compare equal too)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same_value(x, y, rel, abs_tol) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=rel, abs_tol=abs_tol)
    return a == b


def contradictions(binding: NodeBinding, explicit: dict[str, Any]) -> list[tuple[str, Any, Bound]]:
    """The explicit parameter values that disagree with the scenario: (name, value, bound)."""
    return [(name, explicit[name], b) for name, b in binding.values.items()
            if name in explicit and not same_value(explicit[name], b.value)]


def format_value(v: Any) -> str:
    """Short human form of a parameter value (check output, log lines)."""
    if isinstance(v, float):
        return f'{v:g}'
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(format_value(x) for x in v) + ']'
    return repr(v) if isinstance(v, str) else str(v)
