"""Do the predicted bounds hold on the simulated sensors? Single-instant fixes at a static point.

``beams-plan map`` predicts, from the sensor models, the position std one BeAMS revolution, one
IR-LPS DPOA batch and both give at a point. Here a robot stands at a point of a layout, the
simulated sensors measure for a while (a run: the live graph in this process, or ``beams-sim``
when it exists), and every revolution (paired with the DPOA batch nearest in time) is solved
alone by

- beams: the bearing least squares the localization runs (``localization.bearing_ls.solve``);
- irlps: Gauss–Newton on the batch's range differences with their full covariance, heading known
  (``ekf.range_difference_model``);
- fused: Gauss–Newton on both together (``bearing_ls.bearing_model`` + the same),

whose RMS errors against the ground truth are compared with the prediction at the true pose.
The prediction assumes every beacon in range detected: revolutions that missed one (a decoder
miss) are counted apart, not solved.
The pure part (``static_site``, ``single_instant_fixes``, ``compare``) takes recorded
measurements in the run report's form (``evaluation.bearing_records`` rows,
``localization.bounds.RangeDifferenceRecord``), so any simulator that records them can feed it:
``Backend`` is the one thing to implement (``LiveGraph``: the live graph in this process;
``Offline``: ``beams-sim``'s pipeline). ``bench/validate_bounds.py`` runs it on generated layouts and on a
planned layout against its baseline.
"""

from __future__ import annotations

import copy
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from localization import bearing_ls
from localization.bearing_ls import bearing_model
from localization.bounds import range_difference_covariance
from localization.ekf import range_difference_model
from interfaces_py.planar import mount_point, wrap_angle

__all__ = ['static_site', 'Recording', 'Backend', 'LiveGraph', 'Offline', 'paired_comparison',
           'single_instant_fixes',
           'predicted_at', 'compare', 'Comparison', 'run_static', 'predicted_run_bound',
           'steady_state_run_bound']


def static_site(doc: dict, point, yaw: float, name: str | None = None) -> dict:
    """A copy of scenario document ``doc`` in which the robot stands at ``point`` (x, y) with
    heading ``yaw``: it drives 1 cm straight ahead and stops (a path that does not loop)."""
    out = copy.deepcopy(doc)
    x, y = float(point[0]), float(point[1])
    out['name'] = name or f'{doc.get("name", "site")}_static'
    robot = out.setdefault('robot', {})
    robot['initial_pose'] = {'x': x, 'y': y, 'yaw': float(yaw)}
    end = [round(x + 0.01 * math.cos(yaw), 4), round(y + 0.01 * math.sin(yaw), 4)]
    speed = 0.05
    out['trajectory'] = {'speed_mps': speed, 'loop': False, 'waypoints': [[x, y], end]}
    return out


@dataclass
class Recording:
    """What a run measured: truth rows (t, x, y, θ), bearings (``evaluation.bearing_records``
    rows), DPOA batches (``RangeDifferenceRecord`` with range_differences), beacons {id: (x, y)}."""

    truth: np.ndarray
    bearings: list
    dpoa: list
    beacons: dict


class Backend(Protocol):
    """A simulator of the default system on any scenario file."""

    def record(self, scenario_path: Path, seconds: float) -> Recording:
        """Run for ``seconds`` and return what was measured."""

    def score(self, scenario_path: Path, seconds: float) -> dict:
        """Run for ``seconds`` and return the run report's figures (``position_rmse_m``,
        ``heading_rmse_rad``, ``position_efficiency``, ...)."""


class LiveGraph:
    """The default system file's nodes in this process over real DDS (``beams_system.inprocess``),
    fixed simulation seeds. The turret simulator waits up to 1 s (not 50 ms) for the ground truth
    that covers a revolution: on a loaded machine it would otherwise extrapolate the pose with an
    old twist and measure bearings degrees off the true pose — a simulation artefact, not the
    sensor physics being validated."""

    NODE_SEEDS = {'turret_simulator': {'seed': 12, 'ground_truth_wait_s': 1.0},
                  'irlps_receivers': {'seed': 13}, 'robot_sim': {'seed': 11}}

    def __init__(self, system_file: str | Path, domain_id: int | None = None) -> None:
        self.system_file = Path(system_file)
        self.domain_id = domain_id

    def record(self, scenario_path: Path, seconds: float) -> Recording:
        from . import inprocess
        from .system_file import load_system

        spec = load_system(self.system_file, self.NODE_SEEDS, scenario_path)
        res = inprocess.run(spec, seconds, domain_id=self.domain_id, warmup_s=0.0)
        m = res['measurements']['/']
        return Recording(np.array(res['truth']['/'], dtype=float), m['bearings'], m['dpoa'],
                         res['beacons'])

    def score(self, scenario_path: Path, seconds: float) -> dict:
        from . import inprocess
        from .system_file import load_system

        spec = load_system(self.system_file, self.NODE_SEEDS, scenario_path)
        return inprocess.run(spec, seconds, domain_id=self.domain_id)['robots']['/']


class Offline:
    """The offline pipeline (``beams_system.offline.simulate``, what ``beams-sim`` runs: the
    nodes' cores in simulated time, no DDS) on the system file's nodes and parameters, one run
    per seed, in this process (one worker). ``score`` is the first seed's run;
    :meth:`score_runs` gives every seed's, for statistics over runs; :meth:`record` the first
    seed's measurements (``simulate(..., record=True)``)."""

    def __init__(self, system_file: str | Path, seeds=(0,)) -> None:
        self.system_file = Path(system_file)
        self.seeds = tuple(int(s) for s in seeds)

    def record(self, scenario_path: Path, seconds: float) -> Recording:
        from .offline import simulate
        from .system_file import load_system

        spec = load_system(self.system_file, None, scenario_path)
        rec = simulate(spec, seconds, self.seeds[0], record=True).recording
        return Recording(rec['truth'], rec['bearings'], rec['dpoa'], rec['beacons'])

    def score_runs(self, scenario_path: Path, seconds: float, seeds=None) -> list[dict]:
        """The fused report of one run per seed (``RunResult.fused``: position_rmse_m,
        position_crlb_rmse_m, position_efficiency, ...)."""
        from .offline import simulate
        from .system_file import load_system

        spec = load_system(self.system_file, None, scenario_path)
        return [simulate(spec, seconds, seed).fused
                for seed in (self.seeds if seeds is None else seeds)]

    def score(self, scenario_path: Path, seconds: float) -> dict:
        return self.score_runs(scenario_path, seconds, self.seeds[:1])[0]


def paired_comparison(a, b) -> dict:
    """Runs ``a`` and ``b`` of two layouts with the same seeds (a[k], b[k] one seed: the same
    odometry noise drawn): {'a', 'b'} each {'mean', 'ci95', 'per_run'} (Student t interval of
    the mean, ``sim_cli.interval``), 'difference' the same of a − b per seed, 'ratio' of the
    means, 'a_better_share' the share of seeds where a < b."""
    from .sim_cli import interval

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.size == 0:
        raise ValueError(f'paired runs: {a.size} and {b.size} values')
    return {'a': interval(a.tolist()), 'b': interval(b.tolist()),
            'difference': interval((a - b).tolist()), 'ratio': float(a.mean() / b.mean()),
            'a_better_share': float(np.mean(a < b))}


def _gauss_newton(x0, rows, iterations: int = 8) -> np.ndarray:
    """Minimise Σ of whitened residuals; rows(x) -> (residuals r, Jacobian J) already whitened."""
    x = np.asarray(x0, dtype=float).copy()
    for _ in range(iterations):
        r, J = rows(x)
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        x = x + step
        x[2] = wrap_angle(float(x[2]))
        if np.linalg.norm(step[:2]) < 1e-9:
            break
    return x


def single_instant_fixes(rec: Recording, turret_offset=(0.0, 0.0, 0.0),
                         emitter_offset=(0.0, 0.0, 0.5), after_s: float = 1.0,
                         pair_within_s: float = 0.06, min_bearings: int = 3
                         ) -> dict[str, np.ndarray]:
    """Errors of the single-instant fixes of a static robot: {'beams': (K, 3), 'irlps': (L, 2),
    'fused': (F, 3)} rows (ex, ey[, eθ]) [m, rad] against the truth (its mean after the robot
    stopped, ``after_s`` after the first sample); 'truth' (3,) and 'bearings_per_revolution'.
    Revolutions with fewer than ``min_bearings`` bearings are not solved (the bound of a layout
    assumes every beacon in range detected: pass that number to compare like with like)."""
    tr = np.asarray(rec.truth, dtype=float)
    t_start = tr[0, 0] + after_s
    still = tr[tr[:, 0] >= t_start]
    truth = np.array([still[:, 1].mean(), still[:, 2].mean(),
                      math.atan2(np.sin(still[:, 3]).mean(), np.cos(still[:, 3]).mean())])
    turret = np.asarray(turret_offset, dtype=float)
    revs: dict[float, list] = {}
    for t, i, v, z, t0 in rec.bearings:
        if t >= t_start and i in rec.beacons:
            revs.setdefault(t0, []).append((t, rec.beacons[i], v, z))
    batches = [d for d in rec.dpoa if d.t >= t_start and d.range_differences is not None
               and len(d.range_differences) > 0]
    batch_t = np.array([d.t for d in batches])
    out = {'beams': [], 'irlps': [], 'fused': []}
    for d in batches:                                   # IR-LPS alone, heading known
        def rd_rows(xy, d=d):
            x = np.array([xy[0], xy[1], truth[2]])
            h, J = range_difference_model(x, d.receivers_xyz, d.ref_xyz, emitter_offset)
            L = np.linalg.cholesky(range_difference_covariance(d.variances,
                                                               d.reference_variance))
            r = np.linalg.solve(L, h - d.range_differences)
            return r, np.linalg.solve(L, J[:, :2])
        if len(d.range_differences) >= 2:
            xy = truth[:2].copy()
            for _ in range(8):
                r, J = rd_rows(xy)
                step, *_ = np.linalg.lstsq(J, -r, rcond=None)
                xy = xy + step
            out['irlps'].append(xy - truth[:2])
    counts = []
    for rows in revs.values():
        counts.append(len(rows))
        if len(rows) < max(3, min_bearings):
            continue
        b = np.array([r[1] for r in rows], dtype=float)
        v = np.array([r[2] for r in rows], dtype=float)
        z = np.array([r[3] for r in rows], dtype=float)
        try:
            fix = bearing_ls.solve(b, z, v, turret)
        except (ValueError, np.linalg.LinAlgError, bearing_ls.UndeterminedPoseError):
            continue
        e = fix.pose - truth
        e[2] = wrap_angle(float(e[2]))
        out['beams'].append(e)
        if not batches:
            continue
        t_mid = float(np.mean([r[0] for r in rows]))
        k = int(np.argmin(np.abs(batch_t - t_mid)))
        if abs(batch_t[k] - t_mid) > pair_within_s:
            continue
        d = batches[k]
        L = np.linalg.cholesky(range_difference_covariance(d.variances, d.reference_variance))

        def joint(x, b=b, z=z, v=v, d=d, L=L):
            hb, Jb = bearing_model(x, b, turret)
            rb = np.asarray(wrap_angle(hb - z)) / np.sqrt(v)
            hd, Jd = range_difference_model(x, d.receivers_xyz, d.ref_xyz, emitter_offset)
            return (np.concatenate([rb, np.linalg.solve(L, hd - d.range_differences)]),
                    np.vstack([Jb / np.sqrt(v)[:, None], np.linalg.solve(L, Jd)]))
        e = _gauss_newton(fix.pose, joint) - truth
        e[2] = wrap_angle(float(e[2]))
        out['fused'].append(e)
    res = {k: np.array(v, dtype=float).reshape(-1, 3 if k != 'irlps' else 2)
           for k, v in out.items()}
    res['truth'] = truth
    res['bearings_per_revolution'] = np.array(counts)
    return res


def predicted_at(sc, pose) -> dict[str, float]:
    """The planner's single-instant bounds of scenario ``sc`` at ``pose`` (x, y, θ): position std
    [m] of 'beams', 'irlps', 'fused' and heading std 'beams_heading', 'fused_heading' [rad]."""
    from .planner import point_bounds, scenario_cell
    from .sites import beacon_ranges

    ranges, variances = beacon_ranges(sc)
    t, e = sc.turret_offset, sc.emitter_offset
    pb = point_bounds(np.asarray(pose, dtype=float)[None, :2],
                      [(b.x, b.y) for b in sc.beacons], [ranges[b.id] for b in sc.beacons],
                      [variances[b.id] for b in sc.beacons], scenario_cell(sc),
                      (t.x, t.y, 0.0), (e.x, e.y, e.z), headings=(float(pose[2]),),
                      beacon_power_w_sr=[b.power_w_sr for b in sc.beacons],
                      bit_period_s=sc.bit_period_s)
    return {'beams': float(pb.beams[0]), 'irlps': float(pb.irlps[0]),
            'fused': float(pb.fused[0]), 'beams_heading': float(pb.beams_heading[0]),
            'fused_heading': float(pb.fused_heading[0]), 'beacons_seen': int(pb.n_beacons[0]),
            'coverage_index': int(pb.coverage_index[0])}


@dataclass(frozen=True)
class Comparison:
    """Predicted std and simulated RMS error of each kind of fix at one static point."""

    pose: tuple[float, float, float]
    predicted: dict
    simulated: dict          # RMS error [m] (position) per kind, and 'n' per kind
    ratio: dict              # simulated / predicted per kind (None where either is missing)


def compare(sc, rec: Recording) -> Comparison:
    """Single-instant fixes of ``rec`` (a static robot on scenario ``sc``) against the bounds."""
    t, e = sc.turret_offset, sc.emitter_offset
    truth = single_instant_fixes(rec, (t.x, t.y, 0.0), (e.x, e.y, e.z),
                                 min_bearings=10 ** 6)['truth']      # where the robot stood
    pred = predicted_at(sc, truth)
    # Like with like: the revolutions that detected every beacon the model has in range.
    fixes = single_instant_fixes(rec, (t.x, t.y, 0.0), (e.x, e.y, e.z),
                                 min_bearings=pred['beacons_seen'])
    sim, ratio = {}, {}
    for kind in ('beams', 'irlps', 'fused'):
        err = fixes[kind]
        n = err.shape[0]
        sim[f'{kind}_n'] = n
        sim[kind] = float(np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))) if n else None
        p = pred[kind]
        # fixes beyond 6 predicted sigma: no Gaussian error does that (a wrong convergence, a
        # simulation artefact); counted, and kept in the RMS
        sim[f'{kind}_outliers'] = int(np.sum(np.hypot(err[:, 0], err[:, 1]) > 6 * p)) \
            if n and math.isfinite(p) else 0
        ratio[kind] = sim[kind] / p if sim[kind] is not None and math.isfinite(p) else None
    for kind in ('beams', 'fused'):
        err = fixes[kind]
        sim[f'{kind}_heading'] = float(np.sqrt(np.mean(err[:, 2] ** 2))) if len(err) else None
        p = pred[f'{kind}_heading']
        ratio[f'{kind}_heading'] = sim[f'{kind}_heading'] / p \
            if sim[f'{kind}_heading'] is not None and math.isfinite(p) else None
    if not math.isfinite(pred['irlps']) and pred['coverage_index'] < 2:
        # no DPOA batch here: the fused fix is the revolution's (the bound says so too)
        sim['fused'], sim['fused_n'] = sim['beams'], sim['beams_n']
        sim['fused_outliers'] = sim['beams_outliers']
        ratio['fused'], ratio['fused_heading'] = ratio['beams'], ratio['beams_heading']
        sim['fused_heading'] = sim['beams_heading']
    counts = fixes['bearings_per_revolution']
    sim['bearings_per_revolution'] = float(counts.mean()) if counts.size else 0.0
    sim['complete_revolutions'] = float(np.mean(counts >= pred['beacons_seen'])) \
        if counts.size else 0.0
    return Comparison(tuple(float(v) for v in fixes['truth']), pred, sim, ratio)


def run_static(backend: Backend, doc: dict, point, yaw: float, seconds: float,
               folder: str | Path | None = None):
    """Stand the robot of scenario ``doc`` at ``point``, record, compare: (Comparison, scenario)."""
    from interfaces_py.scenario import load_scenario

    from .sites import write_site

    folder = Path(folder or tempfile.mkdtemp(prefix='beams-validate-'))
    path = write_site(static_site(doc, point, yaw), folder / f'{doc.get("name", "site")}_'
                      f'{point[0]:.2f}_{point[1]:.2f}.yaml')
    sc = load_scenario(path)
    return compare(sc, backend.record(path, seconds)), sc


def _drive(sc, seconds: float, dt: float = 0.02) -> np.ndarray:
    """The true path of scenario ``sc``'s robot, noise-free: rows (t, x, y, θ) every ``dt``
    (``robot_sim.drive``'s pure pursuit, as the simulated base drives it)."""
    from robot_sim.drive import PurePursuit, State, integrate

    tr = sc.trajectory
    pp = PurePursuit(tr.waypoints, tr.speed_mps, tr.loop, max_yaw_rate_rps=tr.max_yaw_rate_rps)
    st = State(*sc.initial_pose)
    truth = []
    for k in range(int(round(seconds / dt)) + 1):
        truth.append((k * dt, st.x, st.y, st.yaw))
        v, w = pp.command(st)
        st = integrate(st, v, w, dt)
    return np.array(truth)


def predicted_run_bound(sc, seconds: float = 60.0, warmup_s: float = 2.0,
                        revolution_hz: float = 10.016, dpoa_hz: float = 10.0,
                        dt: float = 0.02) -> dict[str, float]:
    """The posterior CRLB a run of scenario ``sc`` would have, from the models alone (no noise
    drawn): the robot driven along its trajectory (``robot_sim.drive``, 50 Hz), a bearing to every
    beacon seen (``planner.beacons_seen``) at the instant the turret faces it, a DPOA batch at
    ``dpoa_hz`` with the hardware model's pairs and variances, the true odometry noise; the bound
    (``localization.bounds.bound_along_run``) at every 50 Hz pose after ``warmup_s``:
    {'position_crlb_rmse_m', 'heading_crlb_rmse_rad'}. What a layout does for the running filter,
    where ``beams-plan``'s single-instant std does not say."""
    from localization.bounds import BearingRecord, bound_along_run, true_odometry_noise

    from .planner import beacons_seen, scenario_cell
    from .sites import beacon_ranges

    truth = _drive(sc, seconds, dt)
    yaw = np.unwrap(truth[:, 3])
    ranges, variances = beacon_ranges(sc)
    b_xy = np.array([(b.x, b.y) for b in sc.beacons])
    t_off, e_off = sc.turret_offset, sc.emitter_offset
    omega = 2.0 * math.pi * revolution_hz
    bearings = []
    for t0 in np.arange(0.0, seconds, 1.0 / revolution_hz):
        p = np.array([np.interp(t0, truth[:, 0], truth[:, 1]),
                      np.interp(t0, truth[:, 0], truth[:, 2])])
        th = float(np.interp(t0, truth[:, 0], yaw))
        seen = beacons_seen(p[None, :], th, b_xy, [ranges[b.id] for b in sc.beacons],
                            (t_off.x, t_off.y, 0.0), [b.power_w_sr for b in sc.beacons],
                            bit_period_s=sc.bit_period_s)[0]
        for i in np.flatnonzero(seen):
            # the turret faces beacon i this far into the revolution (it turns CCW from the
            # robot's heading)
            rel = (math.atan2(b_xy[i, 1] - p[1], b_xy[i, 0] - p[0]) - th) % (2.0 * math.pi)
            bearings.append(BearingRecord(t0 + rel / omega, tuple(b_xy[i]),
                                          variances[sc.beacons[i].id]))
    cell = scenario_cell(sc)
    batches = []
    if cell is not None and sc.sensors.get('irlps', True):
        from localization.bounds import RangeDifferenceRecord
        for t in np.arange(0.0, seconds, 1.0 / dpoa_hz):
            x, y = np.interp(t, truth[:, 0], truth[:, 1]), np.interp(t, truth[:, 0], truth[:, 2])
            th = float(np.interp(t, truth[:, 0], yaw))
            ex, ey, _, _ = mount_point(x, y, th, e_off.x, e_off.y)
            stt = cell.evaluate(np.array([ex, ey, e_off.z]))
            idx, cov = stt.pair_covariance(0)
            if idx.size:
                ref = float(stt.reference_var_m2[0])
                batches.append(RangeDifferenceRecord(t, cell.receivers[idx],
                                                     cell.receivers[stt.main_index[0]],
                                                     np.diag(cov) - ref, ref))
    if not sc.sensors.get('beams', True):
        bearings = []
    q = truth[truth[:, 0] >= warmup_s, 0]
    pos, head = bound_along_run(truth, true_odometry_noise(**sc.noise['odometry']), q, bearings,
                                batches, (t_off.x, t_off.y, 0.0), (e_off.x, e_off.y, e_off.z))
    ok = np.isfinite(pos)
    return {'position_crlb_rmse_m': float(np.sqrt(np.mean(pos[ok] ** 2))),
            'heading_crlb_rmse_rad': float(np.sqrt(np.mean(head[ok] ** 2)))}


def steady_state_run_bound(sc, seconds: float = 60.0, warmup_s: float = 2.0,
                           step_s: float = 0.1) -> dict[str, float]:
    """The planner's running objective along the run of :func:`predicted_run_bound`: at every
    pose of the robot's path (every ``step_s`` after ``warmup_s``), the local steady state of the
    posterior bound for a robot driving on at that heading (``planner.scenario_running_bounds``:
    one revolution's bearings and batches, one revolution's odometry noise), RMS over the poses:
    {'position_crlb_rmse_m', 'heading_crlb_rmse_rad'}. What the full recursion gives without
    its transients (turns, the start, layout changing faster than the filter forgets)."""
    from .planner import scenario_running_bounds

    truth = _drive(sc, seconds)
    q = truth[(truth[:, 0] >= warmup_s)]
    q = q[::max(1, int(round(step_s / 0.02)))]
    pos = np.empty(len(q))
    head = np.empty(len(q))
    for k, (_, x, y, th) in enumerate(q):
        p, h = scenario_running_bounds(sc, np.array([[x, y]]), headings=(float(th),))
        pos[k], head[k] = p[0], h[0]
    ok = np.isfinite(pos)
    return {'position_crlb_rmse_m': float(np.sqrt(np.mean(pos[ok] ** 2))),
            'heading_crlb_rmse_rad': float(np.sqrt(np.mean(head[ok] ** 2)))}
