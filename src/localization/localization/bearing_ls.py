"""Pose from N ≥ 3 bearings by weighted Gauss–Newton on the wrapped angle residuals.

The BeAMS paper (Pierlot & Van Droogenbroeck, "BeAMS: a Beacon based Angle Measurement Sensor
for mobile robot positioning", Sec. I) notes that "more than three angles can be used to
increase precision" ([5], [38]); this is the least-squares form of that: minimise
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

from interfaces_py.planar import compose, mount_point, relative, wrap_angle
from .spd3 import cholesky_if_well_conditioned, cholesky_inverse, cholesky_solve, symmetric
from .triangulation import UndeterminedPoseError, _total_scalar, total_batch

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
    sx, sy, dsx_dth, dsy_dth = mount_point(x, y, th, o[:, 0], o[:, 1])   # each sensor in map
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
    ref = np.asarray(odom_at_ref, dtype=float)
    od = np.asarray(odom_at_bearings, dtype=float).reshape(-1, 3)
    off = np.asarray(turret_offset, dtype=float)
    if od.shape[0] > 32 or ref.shape != (3,) or off.shape != (3,):
        return compose(relative(ref[None, :], od), off[None, :])
    # a revolution's few bearings: the same relative ⊕ compose, one row at a time on floats
    # (planar's single-pose paths: the arithmetic of its array paths)
    ax, ay, ath = ref.tolist()
    ox, oy, oth = off.tolist()
    ca, sa = math.cos(ath), math.sin(ath)
    out = []
    for bx, by, bth in od.tolist():
        ex, ey = bx - ax, by - ay
        rx, ry = ca * ex + sa * ey, -sa * ex + ca * ey
        rth = math.pi - (math.pi - (bth - ath)) % _TWO_PI
        c, s = math.cos(rth), math.sin(rth)
        out.append((rx + c * ox - s * oy, ry + s * ox + c * oy,
                    math.pi - (math.pi - (rth + oth)) % _TWO_PI))
    return np.array(out, dtype=float).reshape(-1, 3)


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
    v = np.asarray(variances, dtype=float)
    if v.shape != (n,):                  # (a fix's own (N,) variances need no broadcast)
        v = np.broadcast_to(v, (n,)).astype(float)
    # (a fix is a few bearings: the value checks on Python floats)
    if not all(math.isfinite(x) and x > 0.0 for x in v.tolist()):
        raise ValueError('variances must be finite and > 0 [rad²]')
    if offsets is None:
        o = np.zeros((n, 3))
    else:
        o = np.asarray(offsets, dtype=float)
        if o.shape not in ((3,), (n, 3)):
            raise ValueError(f'offsets must have shape (3,) or ({n}, 3), got {o.shape}')
        if o.shape != (n, 3):
            o = np.broadcast_to(o, (n, 3))
    if not (all(math.isfinite(x) for x in b.reshape(-1).tolist())
            and all(math.isfinite(x) for x in z.tolist())
            and all(math.isfinite(x) for x in o.reshape(-1).tolist())):
        raise ValueError('beacons, bearings and offsets must be finite')
    return b, z, v, o


# Up to this many triples best_triple_start loops over the scalar ToTal: a numpy batch costs
# ~40 µs of ufunc overhead whatever the rows, the scalar one ~2.5 µs per triple (measured).
_SCALAR_TRIPLES = 20
# A normal matrix A (3 × 3, symmetric positive semi-definite) with trace T and determinant
# det > 0 has cond₂(A) = λmax/λmin ≤ T·(T²/4)/det (λmax ≤ T, λmax·λmid ≤ T²/4). Below this the
# solver's cond(A) > 1e14 test cannot fail and its SVD is skipped (the bound holds to ~1 % of
# rounding there); above it, numpy's cond decides as before.
_COND_BOUND = 1e12


def best_triple_start(beacons, bearings, offsets=None) -> tuple[np.ndarray, tuple[int, int, int],
                                                                 float]:
    """ToTal on every triple of bearings (batch) and the valid one with the smallest |1/D|.

    Returns (pose (3,), triple indices, 1/D). Raises UndeterminedPoseError if no triple is
    valid."""
    b, z, _, o = _validate(beacons, bearings, 1.0, offsets)
    return _best_triple(b, z + o[:, 2])


def _best_triple(b: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int],
                                                            float]:
    """best_triple_start on validated beacons (N, 2) and bearings w.r.t. the body heading
    alpha = z + ψ (N,)."""
    triples = list(itertools.combinations(range(b.shape[0]), 3))
    best = None
    if len(triples) <= _SCALAR_TRIPLES:
        bl, al = b.tolist(), alpha.tolist()
        for t in triples:
            i, j, k = t
            try:
                r = _total_scalar(*bl[i], *bl[j], *bl[k], al[i], al[j], al[k])
            except UndeterminedPoseError:
                continue
            if best is None or abs(r[3]) < abs(best[1][3]):  # first minimum, as argmin
                best = (t, r)
        if best is not None:
            t, (x, y, th, inv_d) = best
            return np.array([x, y, th]), t, inv_d
    else:
        tr = np.array(triples, dtype=int)
        res = total_batch(b[tr], alpha[tr])
        if res.valid.any():
            score = np.where(res.valid, np.abs(res.inv_d), np.inf)
            k = int(np.argmin(score))
            pose = np.array([res.x[k], res.y[k], res.theta[k]])
            return pose, tuple(int(i) for i in tr[k]), float(res.inv_d[k])
    raise UndeterminedPoseError(
        'bearings: no triple of beacons determines the pose (robot on the circle through '
        'every triple, or repeated beacons)')




_TWO_PI = 2.0 * math.pi


class _Model:
    """The weighted bearing residuals on Python floats: for N of a few to a few dozen bearings
    this is 5-10x faster than numpy arrays of N (per-call overhead dominates there)."""

    def __init__(self, b: np.ndarray, z: np.ndarray, w: np.ndarray, o: np.ndarray) -> None:
        self.rows = [(bx, by, ox, oy, oth, zi, wi) for (bx, by), (ox, oy, oth), zi, wi
                     in zip(b.tolist(), o.tolist(), z.tolist(), w.tolist())]

    def at(self, x: float, y: float, th: float):
        """(cost Σ w·r², residuals r, normal matrix JᵀWJ as (a00, a01, a02, a11, a12, a22),
        gradient JᵀW·r) at the pose; the same h_i and J as bearing_model."""
        cost = a00 = a01 = a02 = a11 = a12 = a22 = g0 = g1 = g2 = 0.0
        res = []
        pi, two_pi = math.pi, _TWO_PI
        for bx, by, ox, oy, psi, z, w in self.rows:
            sx, sy, dsx, dsy = mount_point(x, y, th, ox, oy)
            dx, dy = bx - sx, by - sy
            q = dx * dx + dy * dy
            if q == 0.0:
                raise UndeterminedPoseError('bearing model: the sensor is at a beacon position')
            h = pi - (pi - (math.atan2(dy, dx) - th - psi)) % two_pi
            r = pi - (pi - (z - h)) % two_pi
            j0 = dy / q
            j1 = -dx / q
            j2 = (dy * dsx - dx * dsy) / q - 1.0
            wr = w * r
            cost += wr * r
            w0, w1, w2 = w * j0, w * j1, w * j2
            a00 += w0 * j0
            a01 += w0 * j1
            a02 += w0 * j2
            a11 += w1 * j1
            a12 += w1 * j2
            a22 += w2 * j2
            g0 += j0 * wr
            g1 += j1 * wr
            g2 += j2 * wr
            res.append(r)
        return cost, res, (a00, a01, a02, a11, a12, a22), (g0, g1, g2)


def _factor(a, message: str):
    """The solver's `not finite or cond₂(A) > 1e14` test (raises UndeterminedPoseError with
    message), and A's Cholesky factor where the cheap bound (see _COND_BOUND) proves A well
    conditioned; None where numpy's SVD had to decide (then numpy's LU solves, as before this
    fast path)."""
    L = cholesky_if_well_conditioned(a, _COND_BOUND)
    if L is not None:
        return L
    A = symmetric(a)
    if not bool(np.all(np.isfinite(A))) or bool(np.linalg.cond(A) > 1e14):
        raise UndeterminedPoseError(message)
    return None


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
    if x0 is None:
        x, triple, inv_d = _best_triple(b, z + o[:, 2])
    else:
        x = np.asarray(x0, dtype=float).reshape(3).copy()
        triple, inv_d = None, float('nan')
    model = _Model(b, z, 1.0 / v, o)
    px, py, pth = x.tolist()
    cost, r, A, g = model.at(px, py, pth)
    it = 0
    for it in range(1, max_iter + 1):
        L = _factor(A, 'bearings: singular geometry (normal matrix not invertible; robot on the '
                       'circle through the beacons?)')
        if L is not None:
            d0, d1, d2 = cholesky_solve(L, g)
        else:
            d0, d1, d2 = np.linalg.solve(symmetric(A), np.array(g)).tolist()
        # backtracking (line_search.backtrack on floats): the first step that does not
        # increase the cost
        step = 1.0
        for _ in range(30):
            cand = (px + step * d0, py + step * d1, wrap_angle(pth + step * d2))
            cn, rn, an, gn = model.at(*cand)
            if cn <= cost * (1.0 + 1e-12) + 1e-300:
                break
            step *= 0.5
        (px, py, pth), cost, r, A, g = cand, cn, rn, an, gn
        if max(abs(step * d0), abs(step * d1), abs(step * d2)) < tol or step < 1e-9:
            break
    L = _factor(A, 'bearings: singular geometry at the solution')
    if L is not None:
        cov = symmetric(cholesky_inverse(L))
    else:
        cov = np.linalg.inv(symmetric(A))
        cov = 0.5 * (cov + cov.T)
    return BearingFix(pose=np.array([px, py, pth]), cov=cov, chi2=cost, dof=b.shape[0] - 3,
                      residuals=np.array(r), iterations=it, start_triple=triple,
                      start_inv_d=inv_d)
