"""Fault table rows 3-6 and 8 (issue 6) on the real nodes, in one process over real DDS.

Every test starts the whole system (beacons, turret sensor, IR-LPS receivers, robot_sim,
localization) like tests/integration/test_full_system_inprocess.py (its _start_default_system
takes localization overrides only; start_system below takes them per node and passes the
scenario's beacon clock drifts), injects physical faults through node parameters or the scenario
(at start, or at run time with set_parameters), and checks that the fused pose survives them. Times are the nodes' clock (header stamps); waits are conditions on the
ground-truth clock with deadlines, never fixed sleeps. Each test prints its measured figures
(pytest -s shows them; docs/faults_physics.md quotes them).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2

from helpers import Collector, params_from_file, spin_until
from interfaces_py import layouts, qos, topics
from interfaces_py.conversions import (odometry_to_pose2d, pose_with_covariance_msg,
                                       pose_with_covariance_to_pose2d, stamp_to_seconds)
from interfaces_py.pointcloud import unpack
from interfaces_py.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'
CHI2_2DOF_3SIGMA = 11.829      # chi-square, 2 dof, P = 0.9973 (the 1-D 3-sigma probability)


# ------------------------------------------------------------------------------ the system
def scenario_variant(tmp_path: Path, name: str, edit) -> Path:
    """A copy of the default scenario changed by ``edit(dict)``, written under tmp_path."""
    doc = yaml.safe_load(SCENARIO.read_text())
    edit(doc)
    doc['name'] = name
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def start_system(make_node, *, scenario: Path = SCENARIO, sensor: dict | None = None,
                 receivers: dict | None = None, localization: dict | None = None,
                 namespace: str = '', beacons: bool = True):
    """The default system (the shipped node configs, seeds 11/12/13 as in
    test_full_system_inprocess) with parameter overrides per node, its robot-side nodes in
    ``namespace`` (beacons are shared infrastructure: ``beacons=False`` reuses running ones).
    Returns the nodes by name."""
    from beams_beacons.beacon_node import BeaconNode
    from beams_sensor.sensor_node import TurretSensorNode
    from irlps_receivers.receivers_node import ReceiversNode
    from localization.localization_node import LocalizationNode
    from robot_sim.robot_sim_node import RobotSimNode

    sc = load_scenario(scenario)
    ns = {'name_kwargs': {'cli_args': ['--ros-args', '-r', f'__ns:={namespace}']}} \
        if namespace else {}
    for b in sc.beacons if beacons else ():
        make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r',
                                                        f'__node:=beacon_{b.id}']},
                  id=b.id, position=[b.x, b.y, b.z], code_index=b.code_index,
                  n_codes=sc.n_codes, power=b.power_w_sr, clock_drift_ppm=b.clock_drift_ppm,
                  startup_check_s=0.0, seed=100 + b.id)
    sim = params_from_file(CONFIG / 'robot_sim.yaml', '/**/robot_sim')
    sim.update(scenario_file=str(scenario), seed=11)
    nodes = {'robot_sim': make_node(RobotSimNode, **ns, **sim)}
    p = params_from_file(CONFIG / 'turret_sensor.yaml', '/**/turret_sensor_node')
    p.update(seed=12, diagnostics_period_s=0.5, **(sensor or {}))
    nodes['sensor'] = make_node(TurretSensorNode, **ns, **p)
    p = params_from_file(CONFIG / 'irlps_receivers.yaml', '/**/irlps_receivers')
    p.update(seed=13, **(receivers or {}))
    nodes['receivers'] = make_node(ReceiversNode, **ns, **p)
    p = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
    p.update(scenario_file=str(scenario), diagnostics_period_s=0.5, **(localization or {}))
    nodes['localization'] = make_node(LocalizationNode, **ns, **p)
    return nodes


class Recorder:
    """Ground truth, fused poses, bearings and diagnostics of a run, and the errors."""

    def __init__(self, node) -> None:
        self.truth, self.poses, self.bearings, self.diags, self.odom = \
            (Collector() for _ in range(5))
        node.create_subscription(Odometry, topics.GROUND_TRUTH, self.truth, qos.RELIABLE)
        node.create_subscription(Odometry, topics.ODOM, self.odom, qos.SENSOR_SUB)
        node.create_subscription(PoseWithCovarianceStamped, topics.POSE, self.poses,
                                 qos.RELIABLE)
        node.create_subscription(PointCloud2, topics.BEARINGS, self.bearings, qos.SENSOR_SUB)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.diags, qos.RELIABLE)

    def now(self) -> float:
        """Stamp of the newest ground truth [s] (the simulation clock)."""
        return stamp_to_seconds(self.truth.messages[-1].header.stamp) if self.truth.messages \
            else -math.inf

    def run_until(self, executor, t: float, what: str) -> None:
        spin_until(executor, lambda: self.now() >= t, (t - self.now()) + 15.0
                   if math.isfinite(self.now()) else 30.0, what)

    def first_pose(self, executor) -> float:
        spin_until(executor, lambda: len(self.poses) > 0 and len(self.truth) > 0, 30.0,
                   'the first fused pose')
        return self.now()

    def table(self, t0: float = -math.inf, t1: float = math.inf) -> np.ndarray:
        """Rows (t, position error [m], heading error [rad], Mahalanobis d² of the position
        error, position std sqrt(trace Pxy) [m]) of the poses stamped in [t0, t1]."""
        tr = np.array([(p.t, p.x, p.y, p.yaw) for p in map(odometry_to_pose2d,
                                                           self.truth.messages)])
        yaw_u = np.unwrap(tr[:, 3])
        rows = []
        for m in self.poses.messages:
            p = pose_with_covariance_to_pose2d(m)
            if not (t0 <= p.t <= t1) or p.t > tr[-1, 0] or p.t < tr[0, 0]:
                continue
            e = np.array([p.x - np.interp(p.t, tr[:, 0], tr[:, 1]),
                          p.y - np.interp(p.t, tr[:, 0], tr[:, 2])])
            dyaw = (p.yaw - np.interp(p.t, tr[:, 0], yaw_u) + math.pi) % (2 * math.pi) - math.pi
            P = p.cov[:2, :2]
            rows.append((p.t, math.hypot(*e), dyaw, float(e @ np.linalg.solve(P, e)),
                         math.sqrt(P[0, 0] + P[1, 1])))
        return np.array(rows).reshape(-1, 5)

    def diag_values(self, name_suffix: str) -> dict[str, str]:
        """Key/values of the newest DiagnosticStatus whose name ends with ``name_suffix``."""
        for arr in reversed(self.diags.messages):
            for st in arr.status:
                if st.name.endswith(name_suffix):
                    return {kv.key: kv.value for kv in st.values}
        return {}


def rmse(rows: np.ndarray) -> float:
    return math.sqrt(float(np.mean(rows[:, 1] ** 2)))


def set_params(node, **values) -> None:
    results = node.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert all(r.successful for r in results), [r.reason for r in results]




def recovery_time(rows: np.ndarray, limit_m: float, hold_s: float) -> float:
    """First pose stamp [s] from which the position error stays below ``limit_m`` for at least
    ``hold_s`` (inf if never): the settling time, robust to a later isolated noisy pose."""
    t, e = rows[:, 0], rows[:, 1]
    for i in range(len(t)):
        window = (t >= t[i]) & (t <= t[i] + hold_s)
        if t[-1] >= t[i] + hold_s and np.all(e[window] < limit_m):
            return float(t[i])
    return math.inf


def truth_array(rec: Recorder) -> np.ndarray:
    return np.array([(p.t, p.x, p.y, p.yaw) for p in map(odometry_to_pose2d, rec.truth.messages)])


def detections(rec: Recorder, t0: float = -math.inf, t1: float = math.inf) -> np.ndarray:
    """Every published detection measured in [t0, t1]: BEARINGS records plus 'abs_t' [s]."""
    out = []
    for msg in rec.bearings.messages:
        stamp = stamp_to_seconds(msg.header.stamp)
        r = unpack(layouts.BEARINGS, msg)
        t = stamp + r['time']
        keep = (t >= t0) & (t <= t1)
        out.extend((float(tt), int(b), float(z), int(st))
                   for tt, b, z, st in zip(t[keep], r['beacon_id'][keep], r['bearing'][keep],
                                           r['status'][keep]))
    return np.array(out, dtype=[('abs_t', 'f8'), ('beacon_id', 'i4'), ('bearing', 'f8'),
                                ('status', 'u1')])


def true_bearing_errors(rec: Recorder, beacons: dict[int, tuple[float, float]], t: np.ndarray,
                        ids: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Error [rad] of bearings ``z`` to beacons ``ids`` measured at instants ``t`` against the
    ground truth (turret on the robot's vertical axis, as in the default scenario); NaN for an
    unknown id or outside the recorded truth."""
    tr = truth_array(rec)
    t = np.asarray(t, dtype=float)
    x, y = np.interp(t, tr[:, 0], tr[:, 1]), np.interp(t, tr[:, 0], tr[:, 2])
    b = np.array([beacons.get(int(i), (math.nan, math.nan)) for i in ids]).reshape(-1, 2)
    true = np.arctan2(b[:, 1] - y, b[:, 0] - x) - np.interp(t, tr[:, 0], np.unwrap(tr[:, 3]))
    err = (np.asarray(z, dtype=float) - true + math.pi) % (2 * math.pi) - math.pi
    err[(t < tr[0, 0]) | (t > tr[-1, 0])] = math.nan
    return err


def bearing_errors(rec: Recorder, beacons: dict[int, tuple[float, float]], t0: float = -math.inf,
                   t1: float = math.inf) -> np.ndarray:
    """Error [rad] of every published status-ok detection of a known beacon measured in
    [t0, t1] against its true bearing."""
    det = detections(rec, t0, t1)
    det = det[(det['status'] == layouts.STATUS_OK) & np.isin(det['beacon_id'], list(beacons))]
    err = true_bearing_errors(rec, beacons, det['abs_t'], det['beacon_id'], det['bearing'])
    return err[np.isfinite(err)]


class FusedBearings:
    """Wraps the localization's FusionCore.add_bearings to keep, for every bearing handed to the
    filter, (instant [s], beacon id, bearing [rad], outcome at the call: 'accepted', 'gated',
    ...)."""

    def __init__(self, loc) -> None:
        self.t: list[float] = []
        self.ids: list[int] = []
        self.z: list[float] = []
        self.outcome: list[str] = []
        inner = loc.core.add_bearings

        def add_bearings(t0, times, beacon_ids, bearings, *args, **kw):
            res = inner(t0, times, beacon_ids, bearings, *args, **kw)
            self.t.extend((float(t0) + np.asarray(times, dtype=float)).tolist())
            self.ids.extend(int(i) for i in np.asarray(beacon_ids))
            self.z.extend(np.asarray(bearings, dtype=float).tolist())
            self.outcome.extend(res.outcomes)
            return res
        loc.core.add_bearings = add_bearings


def odometry_scale(rec: Recorder) -> float:
    """Distance the wheel odometry reports over the distance truly driven, summed over the
    robot_sim periods for which both messages (same stamp) were received."""
    truth = {(m.header.stamp.sec, m.header.stamp.nanosec): odometry_to_pose2d(m)
             for m in rec.truth.messages}
    odo = [((m.header.stamp.sec, m.header.stamp.nanosec), odometry_to_pose2d(m))
           for m in rec.odom.messages]
    d_odo = d_true = 0.0
    for (k0, o0), (k1, o1) in zip(odo, odo[1:]):
        if k0 in truth and k1 in truth:
            d_odo += math.hypot(o1.x - o0.x, o1.y - o0.y)
            d_true += math.hypot(truth[k1].x - truth[k0].x, truth[k1].y - truth[k0].y)
    return d_odo / d_true


# ------------------------------------------------------------------------------ row 3
def test_row3_occlusion_of_beacons_and_irlps_blackout(ros_context, executor, make_node):
    """One, then two beacons hidden for 5 s (turret sensor: occluded_beacons), then all IR-LPS
    receivers lost for 5 s (receivers: blackout), then both at once, set at run time. The pose
    goes on from what is left plus odometry; its covariance grows and shrinks back; the error
    stays within the covariance's 3σ."""
    nodes = start_system(make_node)
    sensor, receivers, loc = nodes['sensor'], nodes['receivers'], nodes['localization']
    rec = Recorder(loc)
    t = rec.first_pose(executor)
    rec.run_until(executor, t + 1.5, 'tracking before the faults')
    phases = (('beacon 3 hidden', {'occluded_beacons': [3]}, {}),
              ('beacons 3 and 4 hidden', {'occluded_beacons': [3, 4]}, {}),
              ('IR-LPS blackout', {}, {'blackout': True}),
              ('beacons 3, 4 hidden + IR-LPS blackout', {'occluded_beacons': [3, 4]},
               {'blackout': True}))
    report = []
    for label, on_sensor, on_rx in phases:
        # Batches the receivers node publishes (one already in flight when the blackout
        # starts still reaches the localization afterwards: count at the source).
        n_dpoa = receivers.batches
        if on_sensor:
            set_params(sensor, **on_sensor)
        if on_rx:
            set_params(receivers, **on_rx)
        t_on = rec.now()
        rec.run_until(executor, t_on + 5.0, label)
        dpoa_during = receivers.batches - n_dpoa
        degraded = rec.diag_values('localization: pose').get('degraded_inputs', '')
        if on_sensor:
            set_params(sensor, occluded_beacons=[])
        if on_rx:
            set_params(receivers, blackout=False)
        t_off = rec.now()
        rec.run_until(executor, t_off + 1.5, f'recovery after {label}')
        before = rec.table(t_on - 1.0, t_on)
        during = rec.table(t_on, t_off)
        after = rec.table(t_off + 1.0, t_off + 1.5)
        seen = detections(rec, t_on + 0.2, t_off - 0.2)
        hidden_seen = int(np.sum(np.isin(seen['beacon_id'], on_sensor.get('occluded_beacons',
                                                                            []))))
        inside = float(np.mean(during[:, 3] <= CHI2_2DOF_3SIGMA))
        figures = dict(label=label, rmse_mm=rmse(during) * 1e3,
                       max_mm=during[:, 1].max() * 1e3, within_3sigma=inside,
                       std_before_mm=before[:, 4].mean() * 1e3,
                       std_mean_mm=during[during[:, 0] > t_on + 1.0, 4].mean() * 1e3,
                       std_peak_mm=during[:, 4].max() * 1e3,
                       std_after_mm=after[:, 4].mean() * 1e3, poses_per_s=len(during) / 5.0,
                       dpoa_batches=dpoa_during, hidden_detections=hidden_seen,
                       degraded=degraded)
        report.append(figures)
        print('row 3 | ' + ', '.join(f'{k} {v:.3g}' if isinstance(v, float) else f'{k} {v}'
                                     for k, v in figures.items()))
        # The fault is real: no detection of a hidden beacon, no DPOA batch in a blackout,
        # which the localization reports as a degraded input.
        assert figures['hidden_detections'] == 0
        if on_rx:
            assert dpoa_during == 0 and 'dpoa' in degraded
        else:
            assert dpoa_during >= 40
        # The pose goes on (50 Hz odometry + the sensors left), consistent with its covariance.
        assert figures['poses_per_s'] >= 45
        assert inside >= 0.95, f'{label}: only {inside:.1%} of the poses within 3 sigma'
        assert during[:, 1].max() < 0.025
        if len(on_sensor.get('occluded_beacons', [])) < 2 or not on_rx:
            assert rmse(during) < 0.01
        # The covariance grows during the fault and shrinks back within a second after it.
        # "Back" is judged against the std before the fault, 6.5 s earlier and elsewhere on the
        # loop: the geometry alone moves the clean system's std by up to 1.37x its mean along
        # the loop (3.47 mm mean, 4.75 mm peak over 5 s, docs/faults_physics.md), so the bound
        # is 1.4x; 1.2x failed on a clean clone at 1.25x with no fault in progress.
        assert figures['std_peak_mm'] > 1.15 * figures['std_after_mm']
        assert figures['std_after_mm'] < 1.4 * figures['std_before_mm']
    worst = report[-1]          # two bearings and odometry only: the growth is unmistakable
    assert worst['std_mean_mm'] > 1.2 * worst['std_before_mm']
    assert worst['std_peak_mm'] > 1.5 * worst['std_before_mm']
    assert receivers.blacked_out > 0


# ------------------------------------------------------------------------------ row 4
def test_row4_reflections_are_gated_out(ros_context, executor, make_node):
    """A shiny wall along y = 2.3 m (behind the far side of the table) mirrors every beacon: its
    image has the beacon's code (a valid id) at a wrong bearing. reflection_rate 0.1 makes 10 %
    of the detections such images. The clean run is a twin: the same system with the same seeds
    in namespace /clean, running at the same time on the same beacons (so both see the same
    scheduling), the reflection run in /shiny. The localization gates the images out (counted)
    and the RMSE stays within 20 % of the clean twin's."""
    beacons = {b.id: (b.x, b.y) for b in load_scenario(SCENARIO).beacons}
    twins = {}
    for label, rate in (('clean', 0.0), ('shiny', 0.1)):
        nodes = start_system(make_node, sensor={'reflection_rate': rate}, namespace=f'/{label}',
                             beacons=label == 'clean')
        twins[label] = (nodes, FusedBearings(nodes['localization']),
                        Recorder(nodes['localization']))
    for _, _, rec in twins.values():
        rec.first_pose(executor)
    t = max(stamp_to_seconds(rec.poses.messages[0].header.stamp) for _, _, rec in twins.values())
    twins['shiny'][2].run_until(executor, t + 8.0, '8 s of both runs')
    twins['clean'][2].run_until(executor, t + 8.0, '8 s of both runs')
    runs = {}
    for label, (nodes, fused, rec) in twins.items():
        loc = nodes['localization']
        rows = rec.table(t + 1.0, t + 8.0)
        # Each bearing the filter was given, against the truth: > 1° off = a mirror image.
        err = true_bearing_errors(rec, beacons, fused.t, fused.ids, fused.z)
        out = np.array(fused.outcome)
        keep = np.isfinite(err) & np.isin(out, ('accepted', 'gated'))   # after initialisation
        err, out = np.abs(err[keep]), out[keep]
        image = err > math.radians(1.0)
        true = err < math.radians(0.5)
        runs[label] = dict(rmse=rmse(rows), max=rows[:, 1].max(), fused=len(err),
                           images=int(image.sum()),
                           images_gated=int(np.sum(image & (out == 'gated'))),
                           true_accepted=int(np.sum(true & (out == 'accepted'))),
                           true=int(true.sum()),
                           gated=loc.core.counters()['bearing'].get('gated', 0),
                           diag_gated=int(rec.diag_values(f'/{label}/localization: pose')
                                          .get('bearing.gated', 0)),
                           injected=nodes['sensor'].simulator.counts['reflections_injected'],
                           skipped=nodes['sensor'].counts['revolutions_skipped'])
        print(f'row 4 | {label}: ' + ', '.join(f'{k} {v:.4g}' for k, v in runs[label].items()))
    clean, refl = runs['clean'], runs['shiny']
    assert clean['images'] == 0 and clean['injected'] == 0
    share = refl['images'] / refl['fused']
    assert 0.07 <= share <= 0.14, f'{share:.3f} of the detections are reflections'
    # Every image is gated out; the true bearings keep being accepted (the χ² gate at 0.999
    # rejects ~0.1 % of good ones), and the rejections are counted in /diagnostics.
    assert refl['images_gated'] >= 0.95 * refl['images'], runs
    for run in runs.values():
        assert run['true_accepted'] >= 0.97 * run['true']
    assert refl['diag_gated'] >= 0.8 * refl['images_gated'], 'the diagnostics count them'
    assert refl['rmse'] <= 1.2 * clean['rmse'], \
        f'RMSE {refl["rmse"] * 1e3:.2f} mm vs clean {clean["rmse"] * 1e3:.2f} mm'
    assert refl['max'] < 0.015


# ------------------------------------------------------------------------------ row 5
def collision_scenario(tmp_path: Path) -> Path:
    """A fifth beacon (code C_5) on a post at the table centre (1.5, 1.0) and a rectangular loop
    around it: at (1.5 ± 0.735, 0.5) and (1.5 ± 0.735, 1.5) a corner beacon is right behind the
    centre one (e.g. beacon 2, the centre beacon and the robot on one line at (2.235, 0.5)), so
    the two windows coincide four times a lap."""
    def edit(doc):
        doc['beacons'].append({'id': 5, 'x': 1.5, 'y': 1.0})
        doc['robot']['initial_pose'] = {'x': 1.0, 'y': 0.5, 'yaw': 0.0}
        doc['trajectory']['waypoints'] = [[0.6, 0.5], [2.4, 0.5], [2.4, 1.5], [0.6, 1.5]]
    return scenario_variant(tmp_path, 'collisions', edit)


def test_row5_code_collisions_are_rejected(ros_context, executor, make_node, tmp_path):
    nodes = start_system(make_node, scenario=collision_scenario(tmp_path))
    loc, sensor = nodes['localization'], nodes['sensor']
    fused = FusedBearings(loc)
    rec = Recorder(loc)
    t = rec.first_pose(executor)
    rec.run_until(executor, t + 7.5, '7.5 s around the centre beacon')
    det = detections(rec)
    coll = det[det['status'] == layouts.STATUS_COLLISION]
    invalid = det[det['status'] == layouts.STATUS_INVALID]      # one code, bad durations
    rows = rec.table(t + 0.5)
    near = np.zeros(len(rows), dtype=bool)
    for tc in coll['abs_t']:
        near |= np.abs(rows[:, 0] - tc) <= 0.5
    diag = rec.diag_values('BeAMS turret')
    print(f'row 5 | {len(coll)} detections flagged collision (sensor diagnostics '
          f'{diag.get("collisions_rejected")}), {len(invalid)} invalid (diagnostics '
          f'{diag.get("invalid_rejected")}), {int(np.sum(det["status"] == 0))} ok; '
          f'{len(fused.t)} bearings fused; RMSE {rmse(rows) * 1e3:.2f} mm, max '
          f'{rows[:, 1].max() * 1e3:.2f} mm, max within 0.5 s of a collision '
          f'{rows[near, 1].max() * 1e3:.2f} mm')
    assert len(coll) >= 5, 'the trajectory should cross four alignments a lap'
    assert int(diag['collisions_rejected']) >= 0.8 * len(coll)
    assert sensor.counts['collisions_rejected'] >= len(coll)
    assert sensor.counts['invalid_rejected'] >= len(invalid)
    # No collision- or invalid-flagged detection reaches the filter; every good one does.
    assert not set(np.round(np.concatenate([coll['abs_t'], invalid['abs_t']]), 9)) \
        & set(np.round(fused.t, 9))
    assert len(fused.t) >= 0.95 * int(np.sum(det['status'] == layouts.STATUS_OK))
    # No bad pose around the alignments. A fused compound window would be off by a good part
    # of its width (degrees: centimetres at 1-3 m); the clean system's own worst pose reaches
    # ~1.1 cm (docs/faults_inputs.md), so single poses are held to 1.5 cm and the RMSE to 1 cm.
    assert rmse(rows[near]) < 0.01 and rows[near, 1].max() < 0.015
    assert rmse(rows) < 0.01 and rows[:, 1].max() < 0.015


# ------------------------------------------------------------------------------ row 6
def test_row6_kidnapping_is_detected_and_recovered_within_2_s(ros_context, executor, make_node):
    from robot_sim.robot_sim_node import TELEPORT

    nodes = start_system(make_node)
    loc = nodes['localization']
    rec = Recorder(loc)
    teleport = loc.create_publisher(PoseWithCovarianceStamped, TELEPORT, qos.RELIABLE)
    t = rec.first_pose(executor)
    rec.run_until(executor, t + 2.0, 'tracking before the kidnapping')
    spin_until(executor, lambda: teleport.get_subscription_count() > 0, 10.0, 'teleport match')
    assert loc.core.counters()['events']['kidnaps'] == 0
    before = odometry_to_pose2d(rec.truth.messages[-1])
    dy = 1.0 if before.y < 1.0 else -1.0          # 1 m towards the table's centre line
    target = (before.x, before.y + dy, before.yaw + math.pi / 2)
    n_truth = len(rec.truth)
    teleport.publish(pose_with_covariance_msg(0.0, 'map', *target, np.diag([1e-9] * 3)))

    def moved():
        return next((p.t for p in map(odometry_to_pose2d, rec.truth.messages[n_truth:])
                     if math.hypot(p.x - before.x, p.y - before.y) > 0.9), None)
    spin_until(executor, lambda: moved() is not None, 5.0, 'the true robot to be teleported')
    t_kidnap = moved()
    spin_until(executor, lambda: loc.core.counters()['events']['kidnaps'] >= 1, 5.0,
               'the kidnap detection')
    t_detect = loc.core.latest_time
    rec.run_until(executor, t_kidnap + 4.0, 'the recovery')
    rows = rec.table(t_kidnap)
    t_back = recovery_time(rows, 0.01, hold_s=1.0)
    events = loc.core.counters()['events']
    after = rows[rows[:, 0] >= t_back]
    print(f'row 6 | kidnap (1 m, 90 deg) detected {t_detect - t_kidnap:.3f} s after, error back '
          f'under 1 cm {t_back - t_kidnap:.3f} s after; max error before recovery '
          f'{rows[:, 1].max():.3f} m, after {after[:, 1].max() * 1e3:.2f} mm; events {events}')
    assert events['kidnaps'] >= 1 and events['reinitialisations'] >= 1
    assert t_back - t_kidnap < 2.0, f'recovery took {t_back - t_kidnap:.2f} s'
    assert after[-1, 0] - t_back > 1.5 and rmse(after) < 0.01 and after[:, 1].max() < 0.015
    assert loc.core.status in ('tracking', 'reinitialised')
    assert int(rec.diag_values('localization: pose').get('events.kidnaps', 0)) >= 1


# ------------------------------------------------------------------------------ row 8
def test_row8_clock_drift_motor_slip_and_wheel_radius_error(ros_context, executor, make_node,
                                                            tmp_path):
    """All three at once: beacons' clocks ±200 ppm off, the turret 1 % fast (corrected from the
    optical-switch period), the wheels 2 % too large. Then the slip correction is switched off
    to show what it buys."""
    def edit(doc):
        doc['noise']['odometry']['wheel_radius_error'] = 0.02
        for i, b in enumerate(doc['beacons']):
            b['clock_drift_ppm'] = 200.0 if i % 2 == 0 else -200.0
    scenario = scenario_variant(tmp_path, 'clock_motor_faults', edit)
    nodes = start_system(make_node, scenario=scenario, sensor={'turret_speed_error': 0.01})
    sensor, loc = nodes['sensor'], nodes['localization']
    rec = Recorder(loc)
    t = rec.first_pose(executor)
    rec.run_until(executor, t + 6.0, '6 s with the faults, slip corrected')
    t_off = rec.now()
    good = rec.table(t + 1.0, t_off)
    diag = rec.diag_values('BeAMS turret')
    message = next(st.message for arr in reversed(rec.diags.messages) for st in arr.status
                   if st.name.endswith('BeAMS turret'))
    revs, ok = sensor.counts['revolutions'], sensor.counts['detections_ok']
    odo_scale = odometry_scale(rec)
    beacons = {bid: (e.x, e.y) for bid, (_, e) in sensor.beacons.items()}
    b_good = np.degrees(bearing_errors(rec, beacons, t + 1.0))   # all published corrected
    counts_good = dict(loc.core.counters()['bearing'])
    set_params(sensor, turn_rate_correction=False)
    rec.run_until(executor, t_off + 4.0, '4 s with the slip uncorrected')
    bad = rec.table(t_off + 0.5)
    # (measured after the switch = simulated, hence published, after it)
    b_bad = np.degrees(bearing_errors(rec, beacons, t_off + 0.1))
    counts_bad = {k: v - counts_good.get(k, 0) for k, v in loc.core.counters()['bearing'].items()}
    gated = [c.get('gated', 0) / max(c.get('gated', 0) + c.get('accepted', 0), 1)
             for c in (counts_good, counts_bad)]
    hdg = [math.degrees(math.sqrt(np.mean(r[:, 2] ** 2))) for r in (good, bad)]
    med = [float(np.median(np.abs(b))) for b in (b_good, b_bad)]
    print(f'row 8 | bearing error RMS {np.sqrt(np.mean(b_good ** 2)):.4f} deg corrected, '
          f'{np.sqrt(np.mean(b_bad ** 2)):.4f} deg not (median |error| {med[0]:.4f} / '
          f'{med[1]:.4f} deg); gated {gated[0]:.1%} / {gated[1]:.1%} of '
          f'the bearings; heading RMSE {hdg[0]:.4f} / {hdg[1]:.4f} deg')
    print(f'row 8 | drift ±200 ppm + slip 1 % (corrected) + wheel radius 2 %: RMSE '
          f'{rmse(good) * 1e3:.2f} mm, max {good[:, 1].max() * 1e3:.2f} mm; '
          f'{ok / revs:.2f} detections per revolution, unknown {sensor.counts["unknown_groups"]}'
          f', collisions {sensor.counts["collisions_rejected"]}; measured turn rate '
          f'{diag["turn_rate_hz"]} Hz, {diag["ticks_per_turn_measured"]} ticks/turn, speed error '
          f'{diag["turret_speed_error_measured"]}; odometry/true path length {odo_scale:.4f}; '
          f'slip NOT corrected: RMSE {rmse(bad) * 1e3:.2f} mm, max {bad[:, 1].max() * 1e3:.2f} mm')
    assert {round(e.drift_ppm) for _, e in sensor.beacons.values()} == {200, -200}
    assert ok / revs > 3.8 and sensor.counts['unknown_groups'] == 0 \
        and sensor.counts['collisions_rejected'] == 0, 'every beacon decoded every turn'
    # Detected: 62 400 / 1.01 = 61 782.2 ticks per turn, 10.116 turn/s instead of 10.016.
    assert float(diag['ticks_per_turn_measured']) == pytest.approx(61_782.2, abs=0.5)
    assert float(diag['turret_speed_error_measured']) == pytest.approx(0.01, abs=2e-5)
    assert float(diag['turn_rate_hz']) == pytest.approx(10.116, abs=1e-3)
    assert 'motor slip' in message
    # The wheel odometry over-reads by 2 % (plus its 1 cm/sqrt(m) random walk).
    assert nodes['robot_sim'].base.odometry.noise.wheel_radius_error == 0.02
    assert 1.005 < odo_scale < 1.035, f'odometry / true distance {odo_scale:.4f}'
    assert rmse(good) < 0.01 and good[:, 1].max() < 0.015
    # Corrected, the bearings are as good as a healthy turret's (median 0.035 deg); without the
    # correction each is ε·θ off (θ its angle from the zero reference: up to 3.6 deg): the
    # localization gates a good part of them and its heading is biased. How much the position
    # suffers depends on where the beacons fall in the turn (0.4-3 cm RMSE over the runs made,
    # docs/faults_physics.md): printed, not asserted.
    assert med[0] < 0.05 and med[1] > 20 * med[0]
    assert np.sqrt(np.mean(b_bad ** 2)) > 10 * np.sqrt(np.mean(b_good ** 2))
    assert gated[0] < 0.02 and gated[1] > 0.1
    assert hdg[1] > 2 * hdg[0]


def test_row8_slip_is_measured_and_corrected_on_a_real_drivers_edge_stream(ros_context, executor,
                                                                          make_node):
    """The same correction on the real-driver path (source: edges): a simulated turret 1 % slow
    publishes its capture stream; a node decoding that stream alone measures the slip from the
    zero references and gives the true bearings (test_beams_nodes' trajectory and beacons)."""
    from rclpy.node import Node

    from beams_sensor.sensor_node import TurretSensorNode
    from test_beams_nodes import MOUNT, GroundTruth, start_beacons, true_bearing

    start_beacons(make_node)
    ns = ['--ros-args', '-r', '__ns:=/robot1']
    make_node(TurretSensorNode, name_kwargs={'cli_args': ns}, publish_edges=True,
              mount_x=MOUNT[0], mount_z=MOUNT[2], seed=5, turret_speed_error=-0.01)
    real = make_node(TurretSensorNode, name_kwargs={'cli_args': [
        *ns, '-r', '__node:=turret_from_edges', '-r', 'beams/bearings:=beams/bearings_from_edges']},
        source='edges', mount_x=MOUNT[0], mount_z=MOUNT[2])
    executor.add_node(GroundTruth(ros_context, namespace='/robot1'))
    probe = Node('probe', context=ros_context)
    executor.add_node(probe)
    got = Collector()
    probe.create_subscription(PointCloud2, '/robot1/beams/bearings_from_edges', got, qos.RELIABLE)

    def errors():
        out = []
        for m in got.messages:
            stamp = stamp_to_seconds(m.header.stamp)
            for r in unpack(layouts.BEARINGS, m):
                if r['status'] == layouts.STATUS_OK:
                    e = float(r['bearing']) - true_bearing(int(r['beacon_id']),
                                                           stamp + float(r['time']))
                    out.append((e + math.pi) % (2 * math.pi) - math.pi)
        return np.degrees(out)
    spin_until(executor, lambda: real.bearings.turn_rate.measured and len(errors()) >= 60, 30.0,
               '60 detections decoded from the edge stream')
    err = errors()[20:]                    # after the 8-turn period estimate has settled
    print(f'row 8 | edge stream of a 1 % slow turret: {real.bearings.turn_rate.ticks_per_turn:.1f} '
          f'ticks/turn measured (62 400 / 0.99 = 63 030.3), speed error '
          f'{real.bearings.turn_rate.speed_error:+.5f}; bearing error mean {err.mean():+.4f} deg, '
          f'RMS {np.sqrt(np.mean(err ** 2)):.4f} deg, max {np.abs(err).max():.4f} deg over '
          f'{len(err)} detections; zero-reference restarts {real.bearings.turn_rate.resets}')
    assert real.bearings.turn_rate.ticks_per_turn == pytest.approx(62_400 / 0.99, abs=0.5)
    assert real.bearings.turn_rate.resets == 0
    # Uncorrected the bearings would be ε·θ off, 1.8° on average over the turn; corrected the
    # error is the noise's (mean within ~4 standard errors of 0.06°/sqrt(40)).
    assert abs(err.mean()) < 0.04 and np.sqrt(np.mean(err ** 2)) < 0.1
