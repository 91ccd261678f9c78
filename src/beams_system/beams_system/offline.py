"""The offline pipeline: a scenario through the same cores the nodes call, in simulated time.

No DDS, no processes, no wall clock: the robot base (``robot_sim.drive.SimulatedBase``), the
turret's physics and schedule (``beams_sensor.simulation``), the capture stream's EDGES records
decoded into bearings (``beams_sensor.bearings``), the IR-LPS readouts
(``irlps_receivers.measurement``) and the localization's record-level input rules, FusionCore and
its consistency checks (``localization.measurements``) are stepped in time order, and the fused
poses are scored against the truth like a live run is (``evaluation.TrackEvaluator``). The node
parameters come from the same system file and scenario as ``beams-system run`` (parameter files,
explicit values, the scenario's binding), so a figure measured here speaks about the live graph.

What the live graph has and this does not: DDS latency and message order (measurements reach
the filter when their sensor finished them, never late), several robots (a multi-robot scenario
is run for its first robot), and the input faults of a misbehaving driver.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from beams_beacons.codes import beams_code
from beams_beacons.parameters import BEACON
from beams_sensor.parameters import (TURRET_SENSOR, TURRET_SIMULATOR, bearings_decoder,
                                     receiver_model, turret_faults, turret_mount, turret_timing)
from beams_sensor.simulation import TurretSimulator
from beams_sensor.turret import BeaconEmitter
from interfaces_py.param_schema import ParamSchema
from interfaces_py.pose_history import TwistPoseHistory
from interfaces_py.scenario_binding import irlps_available
from irlps_receivers.hardware import load_hardware
from irlps_receivers.measurement import emitter_position
from irlps_receivers.parameters import RECEIVERS, hardware_path, single_emitter_cell
from localization.consistency import ConsistencyMonitor
from localization.fusion import FusionCore
from localization.measurements import LocalizationInputs
from localization.parameters import LOCALIZATION, localization_settings
from robot_sim.drive import WheelOdometryErrors as WheelNoise
from robot_sim.drive import SimulatedBase
from robot_sim.parameters import ROBOT_SIM, base_settings

from .cli import params_file_values
from .evaluation import (TrackEvaluator, bearing_records_batches, posterior_bound_figures,
                         range_difference_records_batches)
from .system_file import SystemSpec


# Each node's parameter table (<package>.parameters), by executable: what the node declares.
SCHEMAS: dict[str, ParamSchema] = {
    'beacon_node': BEACON, 'turret_sensor_node': TURRET_SENSOR,
    'turret_simulator': TURRET_SIMULATOR, 'receivers_node': RECEIVERS,
    'localization_node': LOCALIZATION, 'robot_sim_node': ROBOT_SIM}


def _node_spec(system: SystemSpec, executable: str, robot: str | None = None):
    """The node running ``executable``: the one of robot namespace ``robot`` when there is one,
    else the first (None: no such node)."""
    specs = [s for s in system.nodes if s.executable == executable]
    if robot is not None:
        mine = [s for s in specs if s.robot.strip('/') == robot.strip('/')]
        specs = mine or specs
    return specs[0] if specs else None


def _given_parameters(spec) -> dict[str, Any]:
    """What a node starts with: its parameter files' values, then its explicit ones, then what
    the scenario decides."""
    params = {k: v for k, (v, _) in params_file_values(spec).items()}
    params.update(spec.parameters)
    params.update({k: b.value for k, b in spec.bound.items()})
    return params


def node_parameters(system: SystemSpec, executable: str,
                    robot: str | None = None) -> dict[str, Any] | None:
    """The parameter values the node running ``executable`` (of robot namespace ``robot`` when
    there is one, else the first) declares: its parameter files, its explicit values and the
    scenario's binding, resolved against its table (``SCHEMAS``: a name it does not declare is
    the ConfigError it gives, one unset is the declared default). None: no such node."""
    spec = _node_spec(system, executable, robot)
    if spec is None:
        return None
    return SCHEMAS[executable].resolve(_given_parameters(spec), spec.fqn)


def node_values(system: SystemSpec, executable: str,
                robot: str | None = None) -> tuple[dict[str, Any], str]:
    """(``node_parameters``, the node's fully qualified name); the table's defaults and its
    default name when the system has no such node."""
    spec = _node_spec(system, executable, robot)
    schema = SCHEMAS[executable]
    if spec is None:
        return schema.defaults(), '/' + schema.node_name
    return schema.resolve(_given_parameters(spec), spec.fqn), spec.fqn


@dataclass(frozen=True)
class RunResult:
    """One offline run's figures (the report keys of ``beams-system run`` where they exist)."""

    seed: int
    duration_s: float
    wall_s: float
    fused: dict
    triangulated_fix: dict
    irlps_fix: dict
    bearings_fused: int
    dpoa_batches: int
    counters: dict
    # simulate(..., record=True): what the run measured, as the live run report records it
    # (validation.Recording's fields: 'truth' rows (t, x, y, θ), 'bearings'
    # (evaluation.bearing_records rows of every decoded batch), 'dpoa' (RangeDifferenceRecord of
    # every DPOA batch), 'beacons' {id: (x, y)})
    recording: dict | None = None


def localization(system: SystemSpec, robot) -> tuple[FusionCore, LocalizationInputs]:
    """The localization node's filter and input rules (``localization.parameters``), with its
    parameters from ``system`` (the localization node of ``robot``, a scenario RobotSpec)."""
    values, fqn = node_values(system, 'localization_node', robot.namespace)
    settings = localization_settings(values, fqn, system.scenario.noise['odometry'])
    core = FusionCore(settings.fusion)
    inputs = LocalizationInputs(core, ConsistencyMonitor(settings.consistency),
                                settings.receiver_layout, settings.receiver_tolerance_m)
    return core, inputs


def simulate(system: SystemSpec, duration_s: float, seed: int = 0,
             warmup_s: float = 2.0, record: bool = False) -> RunResult:
    """Run ``system``'s scenario for ``duration_s`` simulated seconds (see the module doc);
    ``record``: also return what was measured (``RunResult.recording``)."""
    sc = system.scenario
    if sc is None:
        raise ValueError(f'{system.path}: the offline pipeline needs a scenario')
    wall0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    streams = [np.random.default_rng(s) for s in rng.integers(0, 2 ** 63, 6)]
    robot = sc.robot(system.robots[0] if system.robots else '/')
    ns = robot.namespace
    # Every part from its node's parameters through the builder that node uses
    # (<package>.parameters). The turret's physics from its simulator node (the default
    # system), else from the turret sensor node simulating it itself; the decoder from the
    # turret sensor node.
    base_step_s = base_settings(node_values(system, 'robot_sim_node', ns)[0]).step_s
    decoder_p = node_values(system, 'turret_sensor_node', ns)[0]
    turret_p = node_parameters(system, 'turret_simulator', ns) or decoder_p
    rx_p = node_parameters(system, 'receivers_node')
    loc_p = node_values(system, 'localization_node', ns)[0]

    tr = robot.trajectory
    base = SimulatedBase(tr.waypoints, tr.speed_mps, tr.loop, tr.max_yaw_rate_rps,
                         robot.initial_pose, WheelNoise(**sc.noise['odometry']), streams[0])

    # BeAMS: the beacons as their nodes announce them, the turret, its decoder.
    timing = turret_timing(turret_p, t0_s=0.0,
                           zero_tick=int(streams[1].integers(0, turret_p['ticks_per_turn'])))
    codes = {b.id: beams_code(b.code_index, sc.n_codes) for b in sc.beacons}
    emitters = {b.id: BeaconEmitter(b.id, b.x, b.y, b.z, codes[b.id], sc.bit_period_s,
                                    b.power_w_sr, float(streams[1].uniform(
                                        0.0, len(codes[b.id]) * sc.bit_period_s)),
                                    b.clock_drift_ppm, 0.0) for b in sc.beacons}
    turret = TurretSimulator(timing, receiver_model(turret_p), turret_mount(turret_p),
                             streams[2], streams[3], faults=turret_faults(turret_p),
                             max_catch_up=10 ** 9)
    turret.emitters = emitters
    decoder = bearings_decoder(decoder_p)
    decoder.set_codes(codes)
    truth = TwistPoseHistory(max_age_s=2.0)

    # IR-LPS: the cell serving this robot (none on a site without two receivers).
    use_beams = loc_p['use_beams'] and sc.sensors['beams']
    use_irlps = loc_p['use_irlps'] and sc.sensors['irlps'] and irlps_available(sc) \
        and rx_p is not None
    cell = None
    rx_period = math.inf
    if use_irlps:
        rx_fqn = _node_spec(system, 'receivers_node').fqn
        cell = single_emitter_cell(rx_p, rx_fqn, load_hardware(hardware_path(rx_p)), streams[4])
        rx_period = 1.0 / rx_p['rate_hz']
    emitter_offset = rx_p['emitter_offset_m'] if rx_p else None

    # The localization, on the same record-level rules as its node.
    core, inputs = localization(system, robot)
    core.set_beacon_map({b.id: (b.x, b.y) for b in sc.beacons})

    fused = TrackEvaluator(warmup_s=warmup_s)
    fixes = {'bearings': TrackEvaluator(warmup_s=warmup_s), 'tdoa': TrackEvaluator(warmup_s)}
    for ev in fixes.values():          # one truth for the three (fused.add_truth fills it)
        ev.truth = fused.truth
    last_pose_t = -math.inf
    n_bearings = n_dpoa = 0
    # what was fused, for the posterior bound: the batches, made the run report's records at
    # the end (evaluation.bearing_records / range_difference_records, in one pass)
    fused_bearings: list = []
    fused_dpoa: list = []
    measured_bearings: list = []      # with record: every batch, fused or not
    measured_dpoa: list = []

    def publish_pose(t_wall: float) -> None:
        nonlocal last_pose_t
        p = core.pose()
        if p is not None and p[0] >= last_pose_t:
            last_pose_t = p[0]
            fused.add_estimate(p[0], *p[1], p[2], t_wall)

    def score_fix(fix) -> None:
        if fix is not None:
            ev = fixes['bearings' if fix.kind == 'bearings' else 'tdoa']
            yaw = fix.pose[2] if math.isfinite(fix.pose[2]) else 0.0
            ev.add_estimate(fix.t, fix.pose[0], fix.pose[1], yaw, np.asarray(fix.cov), fix.t)

    t = 0.0
    next_rx = rx_period
    st = base.state
    truth.add(t, (st.x, st.y, st.yaw))
    steps = int(round(duration_s / base_step_s))
    for _ in range(steps):
        t += base_step_s
        v, w = base.step(base_step_s)
        st = base.state
        truth.add(t, (st.x, st.y, st.yaw), (v, 0.0, w))
        fused.add_truth(t, st.x, st.y, st.yaw)
        o = base.odometry
        if inputs.odometry(t, o.x, o.y, o.yaw, clock_now=t).fused:
            publish_pose(t)
        if use_beams:
            batches = []
            for chunk in turret.step(t, truth):
                events, stamp, end_tick = turret.edges_message(chunk)
                batches += decoder.feed(events, stamp, until_tick=end_tick)
            for batch in batches:
                if len(batch.records) == 0:
                    continue
                rec = batch.records
                if record:
                    measured_bearings.append((batch.stamp, rec))
                if not all(map(math.isfinite, rec['variance'].tolist())):
                    rec = rec[np.isfinite(rec['variance'])]  # the node drops NaN records too
                out = inputs.bearings(batch.stamp, rec)
                if out.fused:
                    fused_bearings.append((batch.stamp, rec))
                    n_bearings += rec['status'].tolist().count(0)
                    score_fix(out.fix)
                    publish_pose(t)
        if cell is not None and t >= next_rx - 1e-9:
            next_rx += rx_period
            records = cell.measure(t, emitter_position(st.x, st.y, st.yaw, 0.0, emitter_offset))
            if records is not None:
                if record:
                    measured_dpoa.append((t, records))
                out = inputs.dpoa(t, records)
                if out.fused:
                    fused_dpoa.append((t, records))
                    n_dpoa += 1
                    score_fix(out.fix)
                    publish_pose(t)
    counters = core.counters()
    counters['turret'] = dict(turret.counts, **decoder.counts)
    # The posterior Cramér–Rao bound of the same measurements at the scored poses (the live run
    # report's figures, beams_system.supervisor.run_bound).
    summary = fused.summary(duration_s)
    t_off, e_off = core.config.turret_offset, core.config.emitter_offset
    bearing_log = bearing_records_batches(fused_bearings)
    dpoa_log = range_difference_records_batches(fused_dpoa)
    bound, _, _ = posterior_bound_figures(
        fused.truth, fused.errors(), sc.noise['odometry'], bearings=bearing_log,
        beacons={b.id: (b.x, b.y) for b in sc.beacons}, range_differences=dpoa_log,
        turret_offset=(t_off[0], t_off[1], 0.0), emitter_offset=tuple(e_off))
    summary.update(bound)
    recording = None
    if record:
        recording = {'truth': np.array(fused.truth, dtype=float).reshape(-1, 4),
                     'bearings': bearing_records_batches(measured_bearings),
                     'dpoa': range_difference_records_batches(measured_dpoa),
                     'beacons': {b.id: (b.x, b.y) for b in sc.beacons}}
    return RunResult(seed, duration_s, time.perf_counter() - wall0, summary,
                     fixes['bearings'].summary(duration_s), fixes['tdoa'].summary(duration_s),
                     n_bearings, n_dpoa, counters, recording)
