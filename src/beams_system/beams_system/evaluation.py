"""Scoring a run: estimated poses against ground truth (pure numpy, no ROS).

Ground truth arrives at the simulator's rate; each estimate is compared with the truth
interpolated at the estimate's own stamp (angles interpolated on the circle), so a late pose is
scored against where the robot was *when the pose claims to be*, not where it is now.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from interfaces_py.planar import wrap_angle




@dataclass
class TrackEvaluator:
    """Collects one robot's truth and estimates; ``summary()`` gives the report figures."""

    # Ignore the estimates of the first seconds after both streams started (the later of the
    # first truth and the first estimate: a localization process that starts late converges
    # after its own start, not after the simulator's).
    warmup_s: float = 0.0
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)
    estimates: list[tuple[float, float, float, float, float, float, float]] = \
        field(default_factory=list)           # t, x, y, yaw, var_x, var_y, var_yaw
    receive_times: list[float] = field(default_factory=list)

    def add_truth(self, t: float, x: float, y: float, yaw: float) -> None:
        self.truth.append((t, x, y, yaw))

    def add_estimate(self, t: float, x: float, y: float, yaw: float, cov3: np.ndarray,
                     received_at: float) -> None:
        self.estimates.append((t, x, y, yaw, float(cov3[0, 0]), float(cov3[1, 1]),
                               float(cov3[2, 2])))
        self.receive_times.append(received_at)

    def scored_from(self) -> float:
        """The stamp [s] scoring starts at: the warm-up after both the truth and the estimates
        started (needs one of each)."""
        first_truth = min(t for t, *_ in self.truth)
        return max(first_truth, min(e[0] for e in self.estimates)) + self.warmup_s

    def errors(self) -> np.ndarray:
        """Rows (t, ex, ey, eyaw, var_x, var_y, var_yaw) for estimates inside the truth span."""
        if len(self.truth) < 2 or not self.estimates:
            return np.zeros((0, 7))
        tr = np.array(sorted(self.truth))
        est = np.array(self.estimates)
        keep = (est[:, 0] >= self.scored_from()) & (est[:, 0] <= tr[-1, 0])
        est = est[keep]
        if est.size == 0:
            return np.zeros((0, 7))
        tx = np.interp(est[:, 0], tr[:, 0], tr[:, 1])
        ty = np.interp(est[:, 0], tr[:, 0], tr[:, 2])
        yaw_unwrapped = np.unwrap(tr[:, 3])
        tyaw = np.interp(est[:, 0], tr[:, 0], yaw_unwrapped)
        return np.column_stack([est[:, 0], est[:, 1] - tx, est[:, 2] - ty,
                                wrap_angle(est[:, 3] - tyaw), est[:, 4], est[:, 5], est[:, 6]])

    def summary(self, run_duration_s: float) -> dict:
        err = self.errors()
        out: dict = {'poses_received': len(self.estimates), 'poses_scored': int(err.shape[0])}
        if err.shape[0] == 0:
            out.update(position_rmse_m=None, heading_rmse_rad=None, position_max_error_m=None,
                       pose_rate_hz=0.0, seconds_without_pose=run_duration_s)
            return out
        pos = np.hypot(err[:, 1], err[:, 2])
        out['position_rmse_m'] = float(math.sqrt(np.mean(pos ** 2)))
        out['heading_rmse_rad'] = float(math.sqrt(np.mean(err[:, 3] ** 2)))
        out['position_max_error_m'] = float(pos.max())
        out['position_p95_error_m'] = float(np.percentile(pos, 95))
        # Consistency: share of poses whose error lies within 3 sigma of the claimed covariance.
        sig = np.sqrt(np.maximum(err[:, 4] + err[:, 5], 1e-18))
        out['within_3sigma_fraction'] = float(np.mean(pos <= 3 * sig))
        rt = np.array(self.receive_times)
        span = rt[-1] - rt[0] if rt.size > 1 else 0.0
        out['pose_rate_hz'] = float((rt.size - 1) / span) if span > 0 else 0.0
        gaps = np.diff(np.concatenate([[rt[0]], rt]))
        # The pose gaps of the scored window (after the warm-up, as every figure above), and
        # those of the start-up apart: the first poses wait for DDS to match every reader and
        # writer of a just-started graph (up to ~1 s seen), which says nothing of the filter.
        first = self.scored_from()
        scored = np.array([e[0] >= first for e in self.estimates])
        run_gaps = gaps[scored]
        out['max_pose_gap_s'] = float(run_gaps.max()) if run_gaps.size else 0.0
        out['max_pose_gap_startup_s'] = float(gaps[~scored].max()) if np.any(~scored) else 0.0
        out['seconds_without_pose'] = float(np.sum(gaps[gaps > 0.5]))
        return out


# ---- the posterior Cramér–Rao bound of a run -------------------------------------------------

def bearing_records(t0: float, batch: np.ndarray) -> list[tuple[float, int, float, float, float]]:
    """(instant [s], beacon id, variance [rad²], bearing [rad], revolution stamp t0 [s]) of every
    valid (status ok) bearing of one ``beams/bearings`` batch (decoded records)."""
    return bearing_records_batches([(t0, batch)])


def bearing_records_batches(batches) -> list[tuple[float, int, float, float, float]]:
    """:func:`bearing_records` of every (t0, batch) of ``batches``, in order, concatenated: one
    pass over all of them (a run's worth at its end)."""
    from interfaces_py.checks import MAX_VARIANCE, MIN_VARIANCE
    from interfaces_py.layouts import STATUS_OK

    batches = [(float(t0), b) for t0, b in batches if math.isfinite(t0) and len(b)]
    if not batches:
        return []
    col = {f: np.concatenate([b[f] for _, b in batches])
           for f in ('status', 'time', 'bearing', 'variance', 'beacon_id')}
    t0 = np.repeat(np.array([t for t, _ in batches]), [len(b) for _, b in batches])
    # The bearings the localization would fuse: status ok, finite, a variance it accepts (a
    # misbehaving driver's records must not reach the bound either).
    time, var = col['time'], col['variance']
    ok = (col['status'] == STATUS_OK) & np.isfinite(time) & np.isfinite(col['bearing']) \
        & (var >= MIN_VARIANCE) & (var <= MAX_VARIANCE) & (np.abs(time) < 60.0)
    t0 = t0[ok]
    return list(zip((t0 + time[ok].astype(float)).tolist(), col['beacon_id'][ok].tolist(),
                    var[ok].astype(float).tolist(), col['bearing'][ok].astype(float).tolist(),
                    t0.tolist()))


_RD_FIELDS = ('x', 'y', 'z', 'ref_x', 'ref_y', 'ref_z', 'range_difference', 'variance',
              'reference_variance', 'time')


def range_difference_records(t0: float, batch: np.ndarray) -> list:
    """One ``irlps/dpoa`` batch as the bound needs it (a list of at most one
    ``localization.bounds.RangeDifferenceRecord``): its instant (stamp + mean ``time``, as the
    localization dates it), the receivers, the reference and the own / shared variances."""
    return range_difference_records_batches([(t0, batch)])


def range_difference_records_batches(batches) -> list:
    """:func:`range_difference_records` of every (t0, batch) of ``batches``, in order,
    concatenated: the checks in one pass over all of them."""
    from interfaces_py.checks import MAX_VARIANCE, MIN_VARIANCE, coordinates_ok
    from localization.bounds import RangeDifferenceRecord

    # Only a batch the localization would fuse: finite, in the map's domain, one reference, a
    # variance split it accepts (a misbehaving driver's records must not reach the bound).
    batches = [(float(t0), b) for t0, b in batches if len(b) and math.isfinite(t0)]
    if not batches:
        return []
    sizes = np.array([len(b) for _, b in batches])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    col = {f: np.concatenate([b[f] for _, b in batches]) for f in _RD_FIELDS + ('reference_id',)}
    ref = col['reference_id']
    with np.errstate(invalid='ignore'):
        own = col['variance'] - col['reference_variance']
        good = np.logical_and.reduce([np.isfinite(col[f]) for f in _RD_FIELDS]) \
            & coordinates_ok(col['x'], col['y'], col['z'], col['ref_x'], col['ref_y'],
                             col['ref_z']) \
            & (ref == np.repeat(ref[starts], sizes)) \
            & ~(own < 0) & ~(col['reference_variance'] < 0) & ~(col['variance'] < MIN_VARIANCE) \
            & ~(col['variance'] > MAX_VARIANCE) & ~(np.abs(col['time']) > 60.0)
    out = []
    for k in np.flatnonzero(np.logical_and.reduceat(good, starts)).tolist():
        t0, batch = batches[k]
        out.append(RangeDifferenceRecord(
            t=t0 + float(np.mean(batch['time'])),
            receivers_xyz=np.column_stack([batch['x'], batch['y'], batch['z']]).astype(float),
            ref_xyz=np.array([batch['ref_x'][0], batch['ref_y'][0], batch['ref_z'][0]],
                             dtype=float),
            variances=(batch['variance'] - batch['reference_variance']).astype(float),
            reference_variance=float(batch['reference_variance'][0]),
            range_differences=batch['range_difference'].astype(float)))
    return out


def posterior_bound_figures(truth, errors: np.ndarray, noise_odometry: dict,
                            bearings=(), beacons=None, range_differences=(),
                            turret_offset=(0.0, 0.0, 0.0), emitter_offset=(0.0, 0.0, 0.0)
                            ) -> tuple[dict, np.ndarray, np.ndarray]:
    """The posterior CRLB (``localization.bounds.bound_along_run``) of a run at its scored poses.

    truth: (t, x, y, θ) rows; errors: ``TrackEvaluator.errors()`` rows (t, ex, ey, eθ, ...);
    noise_odometry: the scenario's ``noise.odometry`` (the base's true increment noise);
    bearings: (t, beacon id, variance, ...) of the bearings the localization fuses (as
    ``bearing_records`` gives them), beacons {id: (x, y)}
    (a bearing of an id not in the map is never fused: left out); range_differences:
    ``RangeDifferenceRecord`` of the batches it fuses. Returns ({'position_crlb_rmse_m',
    'heading_crlb_rmse_rad', 'position_efficiency', 'heading_efficiency'}: the RMS of the
    bound's std over the scored poses and RMSE / bound; 'claimed_std_above_bound_fraction': the
    share of scored poses whose published position std is at least the bound's; None where
    undefined), and the bound's position and heading std at each scored pose."""
    from localization.bounds import BearingRecord, bound_along_run, true_odometry_noise

    out = dict.fromkeys(('position_crlb_rmse_m', 'heading_crlb_rmse_rad', 'position_efficiency',
                         'heading_efficiency', 'claimed_std_above_bound_fraction'))
    err = np.asarray(errors, dtype=float).reshape(-1, 7) if len(errors) else np.zeros((0, 7))
    truth = np.asarray(truth, dtype=float).reshape(-1, 4)
    if err.shape[0] == 0 or truth.shape[0] < 2:
        nan = np.full(err.shape[0], np.nan)
        return out, nan, nan
    beacons = beacons or {}
    brecs = [BearingRecord(t, tuple(beacons[i]), v) for t, i, v, *_ in bearings if i in beacons]
    pos, head = bound_along_run(truth, true_odometry_noise(**noise_odometry), err[:, 0], brecs,
                                list(range_differences), turret_offset, emitter_offset)
    ok = np.isfinite(pos) & np.isfinite(head)
    if ok.any():
        b_pos = float(np.sqrt(np.mean(pos[ok] ** 2)))
        b_head = float(np.sqrt(np.mean(head[ok] ** 2)))
        rmse_pos = float(np.sqrt(np.mean(err[ok, 1] ** 2 + err[ok, 2] ** 2)))
        rmse_head = float(np.sqrt(np.mean(err[ok, 3] ** 2)))
        # The filter's own covariance comes from the same measurements (fewer: latency, gating)
        # and a larger process noise: claiming less than the bound would be overconfidence, or a
        # bound too high.
        claimed = np.sqrt(np.maximum(err[ok, 4] + err[ok, 5], 0.0))
        out.update(position_crlb_rmse_m=b_pos, heading_crlb_rmse_rad=b_head,
                   position_efficiency=rmse_pos / b_pos if b_pos > 0 else None,
                   heading_efficiency=rmse_head / b_head if b_head > 0 else None,
                   claimed_std_above_bound_fraction=float(np.mean(claimed >= pos[ok])))
    return out, pos, head
