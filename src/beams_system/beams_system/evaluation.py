"""Scoring a run: estimated poses against ground truth (pure numpy, no ROS).

Ground truth arrives at the simulator's rate; each estimate is compared with the truth
interpolated at the estimate's own stamp (angles interpolated on the circle), so a late pose is
scored against where the robot was *when the pose claims to be*, not where it is now.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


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

    def errors(self) -> np.ndarray:
        """Rows (t, ex, ey, eyaw, var_x, var_y, var_yaw) for estimates inside the truth span."""
        if len(self.truth) < 2 or not self.estimates:
            return np.zeros((0, 7))
        tr = np.array(sorted(self.truth))
        est = np.array(self.estimates)
        t0 = max(tr[0, 0], float(est[:, 0].min())) + self.warmup_s
        keep = (est[:, 0] >= max(t0, tr[0, 0])) & (est[:, 0] <= tr[-1, 0])
        est = est[keep]
        if est.size == 0:
            return np.zeros((0, 7))
        tx = np.interp(est[:, 0], tr[:, 0], tr[:, 1])
        ty = np.interp(est[:, 0], tr[:, 0], tr[:, 2])
        yaw_unwrapped = np.unwrap(tr[:, 3])
        tyaw = np.interp(est[:, 0], tr[:, 0], yaw_unwrapped)
        return np.column_stack([est[:, 0], est[:, 1] - tx, est[:, 2] - ty,
                                _wrap(est[:, 3] - tyaw), est[:, 4], est[:, 5], est[:, 6]])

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
        out['max_pose_gap_s'] = float(gaps.max()) if gaps.size else 0.0
        out['seconds_without_pose'] = float(np.sum(gaps[gaps > 0.5]))
        return out
