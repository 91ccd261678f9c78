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
from beams_sensor.bearings import BearingsDecoder, DecoderSettings
from beams_sensor.motor import SlippingTurretTiming
from beams_sensor.simulation import TurretFaults, TurretSimulator
from beams_sensor.turret import BIT_PERIOD_S, BeaconEmitter, ReceiverModel
from interfaces_py.pose_history import TwistPoseHistory
from interfaces_py.scenario import Scenario
from interfaces_py.scenario_binding import irlps_available
from irlps_receivers.cell import ReceiverCell
from irlps_receivers.hardware import default_hardware_path, load_hardware
from irlps_receivers.measurement import SingleEmitterCell, emitter_position
from localization.consistency import ConsistencyConfig, ConsistencyMonitor
from localization.fusion import FusionConfig, FusionCore
from localization.measurements import LocalizationInputs
from localization.motion import OdometryNoise
from robot_sim.drive import WheelOdometryErrors as WheelNoise
from robot_sim.drive import SimulatedBase

from .cli import params_file_values
from .evaluation import (TrackEvaluator, bearing_records_batches, posterior_bound_figures,
                         range_difference_records_batches)
from .system_file import SystemSpec


def node_parameters(system: SystemSpec, executable: str) -> dict[str, Any] | None:
    """The parameters the first node running ``executable`` starts with: its parameter files'
    values, then its explicit ones, then what the scenario decides (None: no such node)."""
    for spec in system.nodes:
        if spec.executable == executable:
            params = {k: v for k, (v, _) in params_file_values(spec).items()}
            params.update(spec.parameters)
            params.update({k: b.value for k, b in spec.bound.items()})
            return params
    return None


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


def _receiver(p: dict) -> ReceiverModel:
    d = ReceiverModel()
    return ReceiverModel(
        fov_sigma_rad=math.radians(p.get('fov_sigma_deg', math.degrees(d.fov_sigma_rad))),
        threshold_w_m2=p.get('threshold_w_m2', d.threshold_w_m2),
        and_hypothesis=p.get('and_hypothesis', d.and_hypothesis),
        min_burst_s=p.get('min_burst_s', d.min_burst_s),
        first_edge_sigma_s=p.get('first_edge_sigma_s', d.first_edge_sigma_s),
        edge_sigma_s=p.get('edge_sigma_s', d.edge_sigma_s),
        first_edge_delay_s=p.get('first_edge_delay_s', d.first_edge_delay_s),
        noise_burst_rate_hz=p.get('noise_burst_rate_hz', d.noise_burst_rate_hz))


def _fusion_config(p: dict, scenario: Scenario, robot) -> FusionConfig:
    alphas = p.get('process_noise_alphas') or []
    noise = OdometryNoise(*alphas) if alphas else \
        OdometryNoise.from_wheel_odometry(**scenario.noise['odometry'])
    q = p.get('process_noise_floor', [1e-8, 1e-8])
    d = FusionConfig()
    return FusionConfig(
        turret_offset=tuple(p.get('turret_offset', [robot.turret_offset.x,
                                                    robot.turret_offset.y, 0.0])),
        emitter_offset=tuple(p.get('emitter_offset', [robot.emitter_offset.x,
                                                      robot.emitter_offset.y,
                                                      robot.emitter_offset.z])),
        noise=OdometryNoise(noise.alpha1, noise.alpha2, noise.alpha3, noise.alpha4, noise.alpha5,
                            q_xy=q[0], q_theta=q[1]),
        gate_probability=p.get('mahalanobis_gate_probability', d.gate_probability),
        history_s=p.get('history_length', d.history_s),
        dead_reckoning_timeout_s=p.get('sensor_timeout', d.dead_reckoning_timeout_s),
        kidnap_window_s=p.get('kidnap_window_s', d.kidnap_window_s),
        kidnap_min_rejections=p.get('kidnap_min_rejections', d.kidnap_min_rejections),
        kidnap_reject_fraction=p.get('kidnap_reject_fraction', d.kidnap_reject_fraction),
        bearing_variance_floor=p.get('bearing_variance_floor', d.bearing_variance_floor))


def localization(system: SystemSpec, robot) -> tuple[FusionCore, LocalizationInputs]:
    """The localization node's filter and input rules, with its parameters from ``system``."""
    sc = system.scenario
    p = node_parameters(system, 'localization_node') or {}
    core = FusionCore(_fusion_config(p, sc, robot))
    layout = {r.id: np.array([r.x, r.y, r.z]) for r in sc.receivers} if sc.receivers else None
    inputs = LocalizationInputs(core, ConsistencyMonitor(ConsistencyConfig(
        window_s=p.get('consistency_window_s', 3.0))), layout,
        p.get('receiver_position_tolerance_m', 0.01))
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
    sim_p = node_parameters(system, 'robot_sim_node') or {}
    # The turret's physics from its simulator node (the default system), else from the turret
    # sensor node simulating it itself; the decoder's settings from the turret sensor node.
    decoder_p = node_parameters(system, 'turret_sensor_node') or {}
    turret_p = node_parameters(system, 'turret_simulator') or decoder_p
    rx_p = node_parameters(system, 'receivers_node')
    loc_p = node_parameters(system, 'localization_node') or {}

    base_dt = 1.0 / sim_p.get('rate_hz', 50.0)
    tr = robot.trajectory
    base = SimulatedBase(tr.waypoints, tr.speed_mps, tr.loop, tr.max_yaw_rate_rps,
                         robot.initial_pose, WheelNoise(**sc.noise['odometry']), streams[0])

    # BeAMS: the beacons as their nodes announce them, the turret, its decoder.
    timer_hz = turret_p.get('timer_hz', 625_000.0)
    ticks = turret_p.get('ticks_per_turn', 62_400)
    bit_period = turret_p.get('bit_period_s', BIT_PERIOD_S)
    receiver = _receiver(turret_p)
    timing = SlippingTurretTiming(timer_hz=timer_hz, ticks_per_turn=ticks, t0_s=0.0,
                                  zero_tick=int(streams[1].integers(0, ticks)),
                                  speed_error=turret_p.get('turret_speed_error', 0.0))
    mount = (turret_p.get('mount_x', robot.turret_offset.x),
             turret_p.get('mount_y', robot.turret_offset.y),
             turret_p.get('mount_z', robot.turret_offset.z))
    codes = {b.id: beams_code(b.code_index, sc.n_codes) for b in sc.beacons}
    emitters = {b.id: BeaconEmitter(b.id, b.x, b.y, b.z, codes[b.id], sc.bit_period_s,
                                    b.power_w_sr, float(streams[1].uniform(
                                        0.0, len(codes[b.id]) * sc.bit_period_s)),
                                    b.clock_drift_ppm, 0.0) for b in sc.beacons}
    turret = TurretSimulator(timing, receiver, mount, streams[2], streams[3],
                             faults=TurretFaults(frozenset(turret_p.get('occluded_beacons', [])),
                                                 turret_p.get('reflection_rate', 0.0),
                                                 tuple(turret_p.get('reflection_wall',
                                                                    (0.0, 2.3, 3.0, 2.3))),
                                                 turret_p.get('reflection_gain', 0.5)),
                             max_catch_up=10 ** 9)
    turret.emitters = emitters
    dp = decoder_p
    decoder = BearingsDecoder(
        timer_hz=dp.get('timer_hz', timer_hz), ticks_per_turn=dp.get('ticks_per_turn', ticks),
        bit_period_s=dp.get('bit_period_s', bit_period), receiver=_receiver(dp),
        settings=DecoderSettings(dp.get('separation_bits', 4.0),
                                 dp.get('tolerance_bits', 0.4),
                                 dp.get('max_bad_durations', 0),
                                 dp.get('min_votes', 1),
                                 dp.get('first_edge_slack_bits', 4.0),
                                 dp.get('min_checksums', 0)),
        turn_rate_window=dp.get('turn_rate_window', 8),
        turn_rate_correction=dp.get('turn_rate_correction', True))
    decoder.set_codes(codes)
    truth = TwistPoseHistory(max_age_s=2.0)

    # IR-LPS: the cell serving this robot (none on a site without two receivers).
    use_beams = loc_p.get('use_beams', True) and sc.sensors['beams']
    use_irlps = loc_p.get('use_irlps', True) and sc.sensors['irlps'] and irlps_available(sc) \
        and rx_p is not None
    cell = None
    rx_period = math.inf
    if use_irlps:
        hw = load_hardware(rx_p.get('hardware_file') or default_hardware_path())
        xyz = np.asarray(rx_p['receiver_positions_m'], dtype=float).reshape(-1, 3)
        ids = rx_p['receiver_ids']
        main = rx_p.get('main_receiver_id', -1)
        cell = SingleEmitterCell(ReceiverCell(hw, xyz, main_receiver=ids.index(main)
                                              if main >= 0 else None), ids, streams[4],
                                 f4_lag=rx_p.get('apply_f4_lag', True))
        rx_period = 1.0 / rx_p.get('rate_hz', 10.0)
    emitter_offset = rx_p.get('emitter_offset_m', [robot.emitter_offset.x,
                                                   robot.emitter_offset.y,
                                                   robot.emitter_offset.z]) if rx_p else None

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
    steps = int(round(duration_s / base_dt))
    for _ in range(steps):
        t += base_dt
        v, w = base.step(base_dt)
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
