"""Pose from N ≥ 3 bearings by weighted Gauss–Newton on the wrapped angle residuals.

The BeAMS paper (seed 000, Sec. I) notes that "more than three angles can be used to increase
precision" ([5], [38]); this is the least-squares form of that: minimise
Σ_i (wrap(z_i − h_i(p)))² / σ_i² over the pose p = (x, y, θ) with

    h_i(p) = atan2(b_y,i − s_y,i, b_x,i − s_x,i) − θ − ψ_i,    s_i = (x, y) + R(θ)·(o_x,i, o_y,i)

where b_i is beacon i in the map [m] and (o_x,i, o_y,i, ψ_i) the pose of the sensor that measured
bearing i in the robot body frame at the reference instant. A fixed turret offset on base_link
gives the same offset for every bearing; a robot that moves during the revolution (BeAMS sweeps for
~100 ms) gives each bearing its own offset, the odometry motion from the reference instant to the
bearing's instant composed with the turret offset (see sensor_offsets). This is exact motion
compensation as far as the odometry is right over that short interval; its (small) error is not
propagated into the covariance.

The start is ToTal (triangulation.py) on the best-conditioned triple — the valid triple with the
smallest |1/D| (the ToTal paper's reliability measure) — using bearings corrected for the
offsets' yaw; the position part of the offsets (a few cm) is left to the Gauss–Newton iterations.
Covariance of the estimate: (JᵀWJ)⁻¹ with W = diag(1/σ_i²) at the solution.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .line_search import backtrack
from .motion import compose, relative, wrap_angle
from .triangulation import UndeterminedPoseError, total_batch

__all__ = ['BearingFix', 'bearing_model', 'sensor_offsets', 'best_triple_start', 'solve']


def _wrap_heading(x: np.ndarray) -> np.ndarray:
    x[2] = wrap_angle(float(x[2]))
    return x


@dataclass(frozen=True)
class BearingFix:
    """Result of solve().

    pose: (x [m], y [m], θ [rad]); cov: (3, 3) covariance [m², m·rad, rad²]; chi2: Σ r²/σ² at the
    solution; dof: N − 3; residuals: (N,) wrapped residuals [rad]; iterations: Gauss–Newton
    iterations used; start_triple: indices of the ToTal start triple (None when x0 was given);
    start_inv_d: its 1/D [1/m²]."""

    pose: np.ndarray
    cov: np.ndarray
    chi2: float
    dof: int
    residuals: np.ndarray
    iterations: int
    start_triple: tuple[int, int, int] | None
    start_inv_d: float


def bearing_model(pose, beacons, offsets) -> tuple[np.ndarray, np.ndarray]:
    """Predicted bearings h (N,) [rad, wrapped] and their Jacobian J (N, 3) w.r.t. pose.

    pose: (x, y, θ); beacons: (N, 2) [m]; offsets: (N, 3) or (3,) sensor pose in the body frame."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    b = np.asarray(beacons, dtype=float).reshape(-1, 2)
    o = np.broadcast_to(np.asarray(offsets, dtype=float), (b.shape[0], 3))
    c, s = math.cos(th), math.sin(th)
    sx = x + c * o[:, 0] - s * o[:, 1]
    sy = y + s * o[:, 0] + c * o[:, 1]
    dsx_dth = -s * o[:, 0] - c * o[:, 1]
    dsy_dth = c * o[:, 0] - s * o[:, 1]
    dx = b[:, 0] - sx
    dy = b[:, 1] - sy
    q = dx * dx + dy * dy
    if np.any(q == 0.0):
        raise UndeterminedPoseError('bearing model: the sensor is at a beacon position')
    h = wrap_angle(np.arctan2(dy, dx) - th - o[:, 2])
    J = np.empty((b.shape[0], 3))
    J[:, 0] = dy / q
    J[:, 1] = -dx / q
    J[:, 2] = (dy * dsx_dth - dx * dsy_dth) / q - 1.0
    return h, J


def sensor_offsets(odom_at_bearings, odom_at_ref, turret_offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Per-bearing sensor poses in the body frame at the reference instant (motion compensation).

    odom_at_bearings: (N, 3) odometry poses (odom frame) at each bearing's instant;
    odom_at_ref: (3,) odometry pose at the reference instant; turret_offset: (x [m], y [m],
    yaw [rad]) of the turret on base_link. Returns (N, 3): relative(ref, i) ⊕ turret_offset."""
    rel = relative(np.asarray(odom_at_ref, dtype=float)[None, :],
                   np.asarray(odom_at_bearings, dtype=float).reshape(-1, 3))
    return compose(rel, np.asarray(turret_offset, dtype=float)[None, :])


def _validate(beacons, bearings, variances, offsets):
    b = np.asarray(beacons, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2:
        raise ValueError(f'beacons must have shape (N, 2) [m], got {b.shape}')
    n = b.shape[0]
    z = np.asarray(bearings, dtype=float).reshape(-1)
    if z.shape != (n,):
        raise ValueError(f'bearings must have shape ({n},) [rad], got {z.shape}')
    if n < 3:
        raise ValueError(f'bearings: need at least 3 bearings to beacons, got {n}')
    v = np.broadcast_to(np.asarray(variances, dtype=float), (n,)).astype(float)
    if not np.all(np.isfinite(v) & (v > 0.0)):
        raise ValueError('variances must be finite and > 0 [rad²]')
    if offsets is None:
        o = np.zeros((n, 3))
    else:
        o = np.asarray(offsets, dtype=float)
        if o.shape not in ((3,), (n, 3)):
            raise ValueError(f'offsets must have shape (3,) or ({n}, 3), got {o.shape}')
        o = np.broadcast_to(o, (n, 3))
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(z)) and np.all(np.isfinite(o))):
        raise ValueError('beacons, bearings and offsets must be finite')
    return b, z, v, o


def best_triple_start(beacons, bearings, offsets=None) -> tuple[np.ndarray, tuple[int, int, int],
                                                                 float]:
    """ToTal on every triple of bearings (batch) and the valid one with the smallest |1/D|.

    Returns (pose (3,), triple indices, 1/D). Raises UndeterminedPoseError if no triple is
    valid."""
    b, z, _, o = _validate(beacons, bearings, 1.0, offsets)
    # bearing w.r.t. the body heading at the reference instant: z_i + ψ_i
    alpha = z + o[:, 2]
    triples = np.array(list(itertools.combinations(range(b.shape[0]), 3)), dtype=int)
    res = total_batch(b[triples], alpha[triples])
    if not res.valid.any():
        raise UndeterminedPoseError(
            'bearings: no triple of beacons determines the pose (robot on the circle through '
            'every triple, or repeated beacons)')
    score = np.where(res.valid, np.abs(res.inv_d), np.inf)
    k = int(np.argmin(score))
    pose = np.array([res.x[k], res.y[k], res.theta[k]])
    return pose, tuple(int(i) for i in triples[k]), float(res.inv_d[k])


def solve(beacons, bearings, variances, offsets=None, x0=None, max_iter: int = 30,
          tol: float = 1e-12) -> BearingFix:
    """Weighted Gauss–Newton pose from N ≥ 3 bearings.

    beacons: (N, 2) map positions [m]; bearings: (N,) measured bearings [rad], counter-clockwise
    from the turret x axis; variances: (N,) or scalar [rad²]; offsets: None, (3,) or (N, 3) sensor
    poses in the body frame (see module doc; use sensor_offsets for motion compensation);
    x0: optional start pose (else ToTal on the best triple). Raises ValueError on bad input and
    UndeterminedPoseError when the geometry does not determine the pose.
    """
    b, z, v, o = _validate(beacons, bearings, variances, offsets)
    w = 1.0 / v
    if x0 is None:
        x, triple, inv_d = best_triple_start(b, z, o)
    else:
        x = np.asarray(x0, dtype=float).reshape(3).copy()
        triple, inv_d = None, float('nan')

    def cost_at(p):
        h, J = bearing_model(p, b, o)
        r = wrap_angle(z - h)
        return float(np.sum(w * r * r)), r, J

    cost, r, J = cost_at(x)
    it = 0
    for it in range(1, max_iter + 1):
        A = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        if not np.all(np.isfinite(A)) or np.linalg.cond(A) > 1e14:
            raise UndeterminedPoseError('bearings: singular geometry (normal matrix not '
                                        'invertible; robot on the circle through the beacons?)')
        dx = np.linalg.solve(A, g)
        # backtracking: accept the first step that does not increase the cost
        x, cost, r, J, step = backtrack(cost_at, x, dx, cost, project=_wrap_heading)
        if float(np.max(np.abs(step * dx))) < tol or step < 1e-9:
            break
    A = J.T @ (w[:, None] * J)
    if np.linalg.cond(A) > 1e14:
        raise UndeterminedPoseError('bearings: singular geometry at the solution')
    cov = np.linalg.inv(A)
    cov = 0.5 * (cov + cov.T)
    return BearingFix(pose=x, cov=cov, chi2=cost, dof=b.shape[0] - 3, residuals=r,
                      iterations=it, start_triple=triple, start_inv_d=inv_d)
