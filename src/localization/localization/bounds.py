"""Fisher information of the measurements, and the Cramér–Rao bounds of a pose (no ROS).

The best any unbiased estimator can do from a set of measurements is the inverse of their Fisher
information J (the Cramér–Rao bound). For Gaussian measurements z = h(x) + n, n ~ N(0, R), it is
J = Hᵀ R⁻¹ H with H = ∂h/∂x, here for the pose x = (x, y, θ) of base_link in map. The same
measurement models as the filter (``bearing_ls.bearing_model``, ``ekf.range_difference_model``)
are used, so the bound speaks about the estimator we run.

- One BeAMS bearing: R = its variance (the sensor model's: BeAMS eq. 22 bound + natural noise,
  Pierlot & Van Droogenbroeck, "BeAMS: a Beacon based Angle Measurement Sensor for mobile robot
  positioning"), :func:`bearing_information`.
- One IR-LPS DPOA batch: the differences d_i = |e − r_i| − |e − r_ref| share the reference
  receiver's noise, R = diag(σ_i²) + σ_ref²·11ᵀ (Martín-Gorostiza et al., "Coverage-Mapping Method
  Based on a Hardware Model for Mobile-Robot Positioning in Intelligent Spaces", eq. 14: each
  channel's phase noise and the main receiver's PLL noise), :func:`range_difference_information`.
  Marginalising the common reference term gives the same information from the ranges themselves
  (:func:`range_difference_information_grid`, the vectorised form of the planner).
- Odometry: the increment noise of ``motion.OdometryNoise``; :class:`PosteriorBound` is the
  recursive posterior CRLB of Tichavský, Muravchik & Nehorai ("Posterior Cramér–Rao bounds for
  discrete-time nonlinear filtering", IEEE TSP 46(5), 1998) for that motion model and these
  measurements, evaluated along the true states.

One revolution of BeAMS bearings alone determines (x, y, θ) only with three beacons off the circle
through them (and the turret): the information matrix becomes singular on that circle (the
ToTal triangulation's 1/D = 0), which is what :func:`position_std` reports as ``inf``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Sequence

import numpy as np

from .bearing_ls import bearing_model
from .triangulation import UndeterminedPoseError
from .ekf import range_difference_model
from interfaces_py.planar import compose, compose_jacobians, mount_point, wrap_angle

from .motion import OdometryNoise
from .range_differences import EmitterAtReceiverError, mounted_range_differences
from .spd3 import cholesky, cholesky_inverse, symmetric

__all__ = ['bearing_information', 'bearing_information_grid', 'range_difference_covariance',
           'range_difference_information', 'range_difference_information_grid',
           'position_std', 'heading_std', 'position_std_known_heading', 'position_std_batch',
           'heading_std_batch', 'true_odometry_noise',
           'PosteriorBound', 'BearingRecord', 'RangeDifferenceRecord', 'bound_along_run',
           'WEAK_REVOLUTION_STD_M', 'cycle_motion', 'SteadyState', 'steady_state_bound']

# A single revolution whose position bound exceeds this [m] is "weak geometry": the robot is near
# the circle through the beacons it sees (or sees them nearly aligned). The site analysis and the
# localization's run-time diagnostics use the same figure.
WEAK_REVOLUTION_STD_M = 0.005


def bearing_information(pose, beacons_xy, variances, turret_offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(3, 3) Fisher information [1/m², 1/(m·rad), 1/rad²] of one bearing to each beacon
    (beacons_xy (N, 2) [m, map], variances (N,) [rad²]) seen from ``pose`` (x, y, θ) with the
    turret at ``turret_offset`` (x [m], y [m], yaw [rad]) on base_link."""
    b = np.asarray(beacons_xy, dtype=float).reshape(-1, 2)
    v = np.asarray(variances, dtype=float).reshape(-1)
    if b.shape[0] != v.shape[0]:
        raise ValueError(f'{b.shape[0]} beacons but {v.shape[0]} variances')
    if b.shape[0] == 0:
        return np.zeros((3, 3))
    _, H = bearing_model(np.asarray(pose, dtype=float).reshape(3), b,
                         np.asarray(turret_offset, dtype=float).reshape(3))
    return (H.T / v) @ H


def bearing_information_grid(points_xy, heading: float, beacons_xy, weights,
                             turret_offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(M, 3, 3) information of one bearing to each beacon from M poses (points_xy (M, 2),
    common heading [rad]); weights (M, N) = 1/variance [1/rad²] where beacon n is seen from
    point m, 0 where it is not. Equal to :func:`bearing_information` at each point.

    The bearing model is invariant under a common translation of robot and beacons, so the
    beacons are moved into each point's frame and ``bearing_model`` evaluates all M·N rows at
    once (a point on a beacon, which no bearing can be measured from, gets weight 0)."""
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(beacons_xy, dtype=float).reshape(-1, 2)
    w = np.asarray(weights, dtype=float).reshape(p.shape[0], b.shape[0])
    if b.shape[0] == 0 or p.shape[0] == 0:
        return np.zeros((p.shape[0], 3, 3))
    rel = b[None, :, :] - p[:, None, :]
    on_beacon = np.hypot(rel[..., 0], rel[..., 1]) < 1e-6
    rel[on_beacon] = (1.0, 0.0)
    w = np.where(on_beacon, 0.0, w)
    _, H = bearing_model((0.0, 0.0, float(heading)), rel.reshape(-1, 2),
                         np.asarray(turret_offset, dtype=float).reshape(3))
    H = H.reshape(p.shape[0], b.shape[0], 3)
    return np.einsum('mni,mn,mnj->mij', H, w, H)


def range_difference_covariance(variances, reference_variance: float) -> np.ndarray:
    """(N, N) covariance [m²] of one DPOA batch: diag(σ_i²) + σ_ref²·11ᵀ, σ_i² the own part of
    each difference (receiver i), σ_ref² the reference (main) receiver's, shared by all."""
    v = np.asarray(variances, dtype=float).reshape(-1)
    return np.diag(v) + float(reference_variance)


def range_difference_information(pose, receivers_xyz, ref_xyz, variances,
                                 reference_variance: float,
                                 emitter_offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(3, 3) Fisher information of one DPOA batch measured from ``pose`` (x, y, θ): receivers_xyz
    (N, 3) [m, map] (not the reference), ref_xyz (3,) the main receiver, variances (N,) [m²] the
    own part of each difference, reference_variance [m²] the shared part (the DPOA layout's
    ``variance − reference_variance`` and ``reference_variance``), emitter_offset (x, y, z) [m]
    on base_link."""
    ri = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
    if ri.shape[0] == 0:
        return np.zeros((3, 3))
    _, H = range_difference_model(np.asarray(pose, dtype=float).reshape(3), ri,
                                  np.asarray(ref_xyz, dtype=float).reshape(3), emitter_offset)
    R = range_difference_covariance(variances, reference_variance)
    if R.shape != (ri.shape[0], ri.shape[0]):
        raise ValueError(f'{ri.shape[0]} receivers but {R.shape[0]} variances')
    return H.T @ np.linalg.solve(R, H)


def range_difference_information_grid(emitters_xyz, heading: float, receivers_xyz, weights,
                                      emitter_offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(M, 3, 3) information of one DPOA batch at each of M emitter positions (emitters_xyz
    (M, 3), robot heading [rad] common), weights (M, N): 1/σ_i² for every receiver of the batch
    (σ_ref² for the main one), 0 for receivers not in it.

    Differences to a reference carry the information of the ranges ρ_i + n_i (n_i ~ N(0, σ_i²),
    the main receiver's σ_ref²) with their common term eliminated: for Σ = diag(σ²) and any
    difference operator A (null space 1), Aᵀ(AΣAᵀ)⁻¹A = W − W11ᵀW / 1ᵀW1 with W = Σ⁻¹. So
    J = Σ w_i g_i g_iᵀ − (Σ w_i g_i)(Σ w_i g_i)ᵀ / Σ w_i with g_i = ∂ρ_i/∂(x, y, θ): equal to
    :func:`range_difference_information` (tested), without choosing the reference row."""
    e = np.asarray(emitters_xyz, dtype=float).reshape(-1, 3)
    r = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
    w = np.asarray(weights, dtype=float).reshape(e.shape[0], r.shape[0])
    ox, oy, _ = (float(v) for v in emitter_offset)
    de_dth = np.array(mount_point(0.0, 0.0, heading, ox, oy)[2:])   # how the emitter moves with θ
    v = e[:, None, :] - r[None, :, :]
    rho = np.linalg.norm(v, axis=2)
    g = np.empty(v.shape)
    g[..., :2] = v[..., :2] / np.maximum(rho, 1e-12)[..., None]
    g[..., 2] = g[..., :2] @ de_dth
    sw = w.sum(axis=1)
    m = np.einsum('mn,mni->mi', w, g)
    J = np.einsum('mni,mn,mnj->mij', g, w, g)
    with np.errstate(invalid='ignore', divide='ignore'):
        J = J - np.where(sw[:, None, None] > 0,
                         m[:, :, None] * m[:, None, :] / sw[:, None, None], 0.0)
    return J


def _covariance(information: np.ndarray) -> np.ndarray | None:
    J = np.asarray(information, dtype=float)
    # Singular (or nearly: 1/D -> 0 on the beacons' circle): no bound, the pose is undetermined.
    if not np.all(np.isfinite(J)) or np.linalg.cond(J) > 1e15:
        return None
    try:
        return np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return None


def position_std(information: np.ndarray) -> float:
    """sqrt(trace of the position block of J⁻¹) [m]: the CRLB of the position error (its RMS
    over both axes); inf when J is singular (the pose is not determined)."""
    C = _covariance(information)
    return math.inf if C is None else math.sqrt(max(C[0, 0] + C[1, 1], 0.0))


def heading_std(information: np.ndarray) -> float:
    """sqrt((J⁻¹)θθ) [rad]; inf when J is singular."""
    C = _covariance(information)
    return math.inf if C is None else math.sqrt(max(C[2, 2], 0.0))


def position_std_known_heading(information: np.ndarray) -> float:
    """sqrt(trace((J_xy)⁻¹)) [m]: the position bound when the heading is known (one DPOA batch
    says nothing about a centred emitter's heading; the fused filter knows it); inf when the
    position block is singular."""
    return position_std(_pad_heading(np.asarray(information, dtype=float)))


def position_std_batch(information, known_heading: bool = False) -> np.ndarray:
    """:func:`position_std` (or :func:`position_std_known_heading`) of a stack (M, 3, 3) of
    information matrices: (M,) [m], inf where singular."""
    J = np.asarray(information, dtype=float).reshape(-1, 3, 3)
    if known_heading:      # the (x, y) block alone
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] ** 2
        tr = J[:, 0, 0] + J[:, 1, 1]
        with np.errstate(divide='ignore', invalid='ignore'):
            ok = np.isfinite(det) & (det > 0) & (tr * tr <= _MAX_COND * det)
            return np.where(ok, np.sqrt(np.abs(tr / det)), math.inf)
    adj, det, ok = _adjugate_batch(J)
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(ok, np.sqrt(np.abs((adj[:, 0] + adj[:, 1]) / det)), math.inf)


def heading_std_batch(information) -> np.ndarray:
    """:func:`heading_std` of a stack (M, 3, 3): (M,) [rad], inf where singular."""
    adj, det, ok = _adjugate_batch(np.asarray(information, dtype=float).reshape(-1, 3, 3))
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(ok, np.sqrt(np.abs(adj[:, 2] / det)), math.inf)


# The single forms call J singular when cond(J) > 1e15. The batch forms use the closed-form 3x3
# inverse (per-matrix SVDs cost 10x more on a grid) and the bound trace(J)·Σ minors / det, which
# is within a factor 9 of cond(J) for a symmetric positive semi-definite J.
_MAX_COND = 1e15


def _adjugate_batch(J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diagonal of adj(J) (M, 3), det(J) (M,) and 'regular' (M,) of symmetric 3x3 matrices."""
    a, b, c = J[:, 0, 0], J[:, 1, 1], J[:, 2, 2]
    d, e, f = J[:, 0, 1], J[:, 1, 2], J[:, 0, 2]
    adj = np.column_stack([b * c - e * e, a * c - f * f, a * b - d * d])
    det = a * adj[:, 0] - d * (d * c - e * f) + f * (d * e - b * f)
    with np.errstate(invalid='ignore', over='ignore'):
        ok = (np.all(np.isfinite(J), axis=(1, 2)) & (det > 0)
              & ((a + b + c) * adj.sum(axis=1) <= _MAX_COND * det))
    return adj, det, ok


def _pad_heading(J: np.ndarray) -> np.ndarray:
    out = np.zeros((3, 3))
    out[:2, :2] = J[:2, :2]
    out[2, 2] = 1.0
    return out


def true_odometry_noise(linear_std_per_m: float, angular_std_per_rad: float,
                        angular_std_per_m: float, **_ignored: float) -> OdometryNoise:
    """The increment noise a scenario's ``noise.odometry`` describes, as the simulated base draws
    it (random walks per metre / per radian, nothing else): ``OdometryNoise.from_wheel_odometry``
    without the filter's margin, floors or time term. The systematic wheel-radius error and
    slips are no random walk and not part of the bound (a filter that suffers them is above it)."""
    n = OdometryNoise.from_wheel_odometry(linear_std_per_m, angular_std_per_rad,
                                          angular_std_per_m, 0.0, margin=1.0, q_xy=0.0,
                                          q_theta=0.0)
    return dataclasses.replace(n, alpha4=0.0, alpha5=0.0)


# ---- the posterior bound along a trajectory -------------------------------------------------

# Prior of a bound started without one: far wider than any room, so the bound is that of the
# measurements alone (within 1e-9 once they determine the pose).
DIFFUSE_PRIOR_STD = (1e3, 1e3, 1e2)


class PosteriorBound:
    """Recursive posterior Cramér–Rao bound (Tichavský, Muravchik & Nehorai 1998) of the pose.

    The state moves by body-frame increments with additive Gaussian noise (the filter's motion
    model, ``motion.compose`` and ``OdometryNoise``); the measurements are Gaussian with the
    models of the filter. With both Jacobians evaluated at the true states, the recursion
    J⁺ = D22 − D21 (J + D11)⁻¹ D12 reduces to the information (or covariance) filter
    P⁻ = F P Fᵀ + G Σ_u Gᵀ,  P = (P⁻⁻¹ + Hᵀ R⁻¹ H)⁻¹  (the EKF's equations at the truth), which
    is what is iterated here; its covariance form also holds for a singular Σ_u (robot still).

    Use: ``b = PosteriorBound(noise, pose0)``; for every step ``b.predict(inc, dt)`` (true
    increment) or ``b.predict_to(true_pose, dt)``; ``b.add_bearings(true_pose, ...)``,
    ``b.add_range_differences(true_pose, ...)`` for each measurement; ``b.std()``.

    The recursion runs on Python floats (a run steps it thousands of times on 3 × 3 matrices,
    where numpy's per-call cost would dominate): the symmetric covariance as its six entries,
    the inverses by Cholesky factors (numpy's inverse where a factor does not exist)."""

    def __init__(self, noise: OdometryNoise, pose=None, prior_cov=None) -> None:
        self.noise = noise
        self.pose = pose
        if prior_cov is None:
            prior_cov = np.diag(np.square(DIFFUSE_PRIOR_STD))
        P = np.asarray(prior_cov, dtype=float)
        if P.shape != (3, 3) or not np.all(np.isfinite(P)):
            raise ValueError('prior_cov must be a finite (3, 3) covariance')
        self.P = P

    @property
    def pose(self) -> np.ndarray | None:
        """The current true pose (x, y, θ) (a copy), None before one is given."""
        return None if self._pose is None else np.array(self._pose)

    @pose.setter
    def pose(self, pose) -> None:
        self._pose = None if pose is None else \
            tuple(np.asarray(pose, dtype=float).reshape(3).tolist())

    @property
    def P(self) -> np.ndarray:
        """The bound's (3, 3) covariance [m², rad²] (a new array)."""
        p00, p01, p02, p11, p12, p22 = self._p
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    @P.setter
    def P(self, P) -> None:
        P = np.asarray(P, dtype=float).reshape(3, 3)
        P = 0.5 * (P + P.T)
        self._p = (P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2])
        self._p = tuple(float(v) for v in self._p)

    @property
    def covariance(self) -> np.ndarray:
        """The bound's (3, 3) covariance [m², rad²] (a copy)."""
        return self.P

    def std(self) -> tuple[float, float]:
        """(position std [m] = sqrt(trace of the position block), heading std [rad])."""
        p = self._p
        return math.sqrt(max(p[0] + p[3], 0.0)), math.sqrt(max(p[5], 0.0))

    def predict(self, inc, dt: float = 0.0, pose=None) -> None:
        """Move by the true body-frame increment inc = (dx, dy, dθ) that took dt [s], from
        ``pose`` (default: the current true pose)."""
        p = self._pose if pose is None else tuple(np.asarray(pose, dtype=float).reshape(3).tolist())
        if p is None:
            raise ValueError('PosteriorBound.predict: no true pose yet (give pose=)')
        u = tuple(np.asarray(inc, dtype=float).reshape(3).tolist())
        self._predict(p[2], u, dt)
        self.pose = compose(np.array(p), np.array(u))

    def _predict(self, th: float, u: tuple, dt: float) -> None:
        """P ← F P Fᵀ + G Σ_u Gᵀ for the increment u from heading th (F, G: the Jacobians of
        ⊕, ``motion.compose_jacobians``; Σ_u ``noise.increment_covariance``)."""
        u0, u1, u2 = u
        c, s = math.cos(th), math.sin(th)
        a = -s * u0 - c * u1               # F = [[1, 0, a], [0, 1, b], [0, 0, 1]]
        b = c * u0 - s * u1
        p00, p01, p02, p11, p12, p22 = self._p
        uc, us, v_long, v_lat, v_th = self.noise._components(u, dt)
        sxx = uc * uc * v_long + us * us * v_lat     # Σ_u's xy block (increment_covariance)
        syy = us * us * v_long + uc * uc * v_lat
        sxy = uc * us * (v_long - v_lat)
        g00 = c * (c * sxx - s * sxy) - s * (c * sxy - s * syy)      # G Σ_u Gᵀ
        g01 = s * (c * sxx - s * sxy) + c * (c * sxy - s * syy)
        g11 = s * (s * sxx + c * sxy) + c * (s * sxy + c * syy)
        q02 = p02 + a * p22
        q12 = p12 + b * p22
        self._p = (p00 + a * p02 + a * q02 + g00,
                   p01 + a * p12 + b * q02 + g01,
                   q02,
                   p11 + b * p12 + b * q12 + g11,
                   q12,
                   p22 + v_th)

    def predict_to(self, true_pose, dt: float = 0.0) -> None:
        """Move to ``true_pose`` (the increment is the true motion from the current true pose)."""
        q = tuple(np.asarray(true_pose, dtype=float).reshape(3).tolist())
        self._predict_to(q, dt)

    def _predict_to(self, q: tuple, dt: float) -> None:
        p = self._pose
        if p is not None:                       # relative(p, q) (planar's one-pose path)
            ax, ay, ath = p
            c, s = math.cos(ath), math.sin(ath)
            ex, ey = q[0] - ax, q[1] - ay
            self._predict(ath, (c * ex + s * ey, -s * ex + c * ey,
                                math.pi - (math.pi - (q[2] - ath)) % _TWO_PI), dt)
        self._pose = q

    def add_information(self, information, true_pose=None) -> None:
        """Add a measurement's Fisher information (3, 3) (at ``true_pose``, which becomes the
        current true pose when given)."""
        if true_pose is not None:
            self.pose = true_pose
        J = np.asarray(information, dtype=float).reshape(3, 3)
        self._add_information(tuple(float(v) for v in (
            J[0, 0], 0.5 * (J[0, 1] + J[1, 0]), 0.5 * (J[0, 2] + J[2, 0]), J[1, 1],
            0.5 * (J[1, 2] + J[2, 1]), J[2, 2])))

    def _add_information(self, j: tuple) -> None:
        """P ← (P⁻¹ + J)⁻¹ for a symmetric J given as its six entries."""
        w = _inverse_sym3(self._p)
        p = _inverse_sym3(tuple(a + b for a, b in zip(w, j))) if w is not None else None
        if p is None:      # no Cholesky factor (singular or indefinite): numpy's inverses
            J = np.linalg.inv(self.P) + symmetric(j)
            self.P = np.linalg.inv(0.5 * (J + J.T))
        else:
            self._p = p

    def add_bearings(self, true_pose, beacons_xy, variances,
                     turret_offset=(0.0, 0.0, 0.0)) -> None:
        """Bearings to beacons_xy (N, 2) [m] with variances (N,) [rad²] measured at true_pose."""
        b = np.asarray(beacons_xy, dtype=float).reshape(-1, 2)
        v = np.asarray(variances, dtype=float).reshape(-1)
        if b.shape[0] == 1 and v.shape == (1,):
            self.pose = true_pose
            self._add_bearing(float(b[0, 0]), float(b[0, 1]), float(v[0]),
                              tuple(np.asarray(turret_offset, dtype=float).reshape(3).tolist()))
            return
        self.add_information(bearing_information(true_pose, beacons_xy, variances, turret_offset),
                             true_pose)

    def _add_bearing(self, bx: float, by: float, variance: float, turret_offset: tuple) -> None:
        """One bearing to (bx, by) from the current true pose: the information of
        ``bearing_information`` (``bearing_ls.bearing_model``'s Jacobian row h: hᵀh / σ²)."""
        x, y, th = self._pose
        ox, oy, _ = turret_offset
        c, s = math.cos(th), math.sin(th)
        dx = bx - (x + c * ox - s * oy)
        dy = by - (y + s * ox + c * oy)
        q = dx * dx + dy * dy
        if q == 0.0:
            raise UndeterminedPoseError('bearing model: the sensor is at a beacon position')
        h0, h1 = dy / q, -dx / q
        h2 = (dy * (-s * ox - c * oy) - dx * (c * ox - s * oy)) / q - 1.0
        w0, w1, w2 = h0 / variance, h1 / variance, h2 / variance
        self._add_information((w0 * h0, w0 * h1, w0 * h2, w1 * h1, w1 * h2, w2 * h2))

    def add_range_differences(self, true_pose, receivers_xyz, ref_xyz, variances,
                              reference_variance: float,
                              emitter_offset=(0.0, 0.0, 0.0)) -> None:
        """One DPOA batch (arguments as :func:`range_difference_information`) at true_pose."""
        self.pose = true_pose
        ri = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
        v = np.asarray(variances, dtype=float).reshape(-1)
        if ri.shape[0] == 0 or v.shape[0] != ri.shape[0]:
            self.add_information(range_difference_information(
                true_pose, receivers_xyz, ref_xyz, variances, reference_variance,
                emitter_offset), true_pose)
            return
        self._add_range_differences(ri.tolist(), tuple(np.asarray(ref_xyz, dtype=float)
                                                       .reshape(3).tolist()),
                                    v.tolist(), float(reference_variance),
                                    tuple(float(o) for o in emitter_offset))

    def _add_range_differences(self, ri: list, r0: tuple, v: list, rv: float,
                               emitter_offset: tuple) -> None:
        """One DPOA batch from the current true pose, on floats: the information of
        :func:`range_difference_information` (the model's Jacobian rows h_i of
        ``range_differences.mounted_range_differences``, R = diag(v) + rv·11ᵀ inverted by
        Sherman–Morrison: J = Σ h_i h_iᵀ / v_i − c·(Σ h_i / v_i)(Σ h_i / v_i)ᵀ, c = rv / (1 + rv·Σ 1/v_i))."""
        x, y, th = self._pose
        ox, oy, oz = emitter_offset
        ex, ey, dex, dey = mount_point(x, y, th, ox, oy)
        try:
            _, rows = mounted_range_differences(ex, ey, dex, dey, oz, ri, r0)
        except EmitterAtReceiverError as exc:
            raise ValueError(f'range differences: {exc}') from None
        j00 = j01 = j02 = j11 = j12 = j22 = 0.0
        m0 = m1 = m2 = sw = 0.0
        for (h0, h1, h2), vi in zip(rows, v):
            w0, w1, w2 = h0 / vi, h1 / vi, h2 / vi
            j00 += w0 * h0
            j01 += w0 * h1
            j02 += w0 * h2
            j11 += w1 * h1
            j12 += w1 * h2
            j22 += w2 * h2
            m0 += w0
            m1 += w1
            m2 += w2
            sw += 1.0 / vi
        k = rv / (1.0 + rv * sw)
        self._add_information((j00 - k * m0 * m0, j01 - k * m0 * m1, j02 - k * m0 * m2,
                               j11 - k * m1 * m1, j12 - k * m1 * m2, j22 - k * m2 * m2))


_TWO_PI = 2.0 * math.pi


def _inverse_sym3(a: tuple) -> tuple | None:
    """The inverse of a symmetric positive definite 3 × 3 matrix (upper triangle) by its
    Cholesky factor; None when A has no factor."""
    L = cholesky(a)
    return None if L is None else cholesky_inverse(L)


@dataclasses.dataclass(frozen=True)
class BearingRecord:
    """One bearing as measured: instant t [s], beacon (x, y) [m, map], variance [rad²]."""

    t: float
    beacon_xy: tuple[float, float]
    variance: float


@dataclasses.dataclass(frozen=True)
class RangeDifferenceRecord:
    """One DPOA batch as measured: instant t [s], receivers (N, 3) and reference (3,) [m, map],
    own variances (N,) and the shared reference variance [m²]; the measured range differences
    (N,) [m] when kept (the bound does not need them)."""

    t: float
    receivers_xyz: np.ndarray
    ref_xyz: np.ndarray
    variances: np.ndarray
    reference_variance: float
    range_differences: np.ndarray | None = None


def _truth_interpolator(truth):
    tr = np.asarray(truth, dtype=float).reshape(-1, 4)
    tr = tr[np.argsort(tr[:, 0], kind='stable')]
    yaw = np.unwrap(tr[:, 3])

    def at(t: float) -> np.ndarray:
        return np.array([np.interp(t, tr[:, 0], tr[:, 1]), np.interp(t, tr[:, 0], tr[:, 2]),
                         wrap_angle(float(np.interp(t, tr[:, 0], yaw)))])
    return tr[0, 0], tr[-1, 0], at


def _truth_at(truth, times) -> list[np.ndarray]:
    """``_truth_interpolator(truth)[2](t)`` for every t of ``times`` (the same values: np.interp
    is elementwise, the heading wrapped one float at a time as there)."""
    return [np.array(p) for p in _truth_at_tuples(truth, times)]


def _truth_at_tuples(truth, times) -> list[tuple[float, float, float]]:
    """:func:`_truth_at` as (x, y, θ) tuples."""
    tr = np.asarray(truth, dtype=float).reshape(-1, 4)
    tr = tr[np.argsort(tr[:, 0], kind='stable')]
    yaw = np.unwrap(tr[:, 3])
    t = np.asarray(times, dtype=float)
    x, y, th = (np.interp(t, tr[:, 0], v).tolist() for v in (tr[:, 1], tr[:, 2], yaw))
    return [(a, b, wrap_angle(c)) for a, b, c in zip(x, y, th)]


def bound_along_run(truth, noise: OdometryNoise, query_times: Sequence[float],
                    bearings: Iterable[BearingRecord] = (),
                    range_differences: Iterable[RangeDifferenceRecord] = (),
                    turret_offset=(0.0, 0.0, 0.0), emitter_offset=(0.0, 0.0, 0.0)
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The posterior bound of a recorded run at ``query_times`` [s]: (position std (Q,) [m],
    heading std (Q,) [rad]); NaN outside the truth's span.

    truth: rows (t, x, y, θ) of the true pose (interpolated between samples); the bound starts
    diffuse at the first measurement and takes every measurement up to each query time (one at
    the same instant as a query counts: a pose published after a batch includes it)."""
    t_first, t_last, at = _truth_interpolator(truth)
    events: list[tuple[float, int, object]] = []
    events += [(float(b.t), 0, b) for b in bearings]
    events += [(float(r.t), 0, r) for r in range_differences]
    q = np.asarray(query_times, dtype=float).reshape(-1)
    events += [(float(t), 1, k) for k, t in enumerate(q)]
    events = [e for e in events if t_first <= e[0] <= t_last]
    events.sort(key=lambda e: (e[0], e[1]))
    poses = _truth_at_tuples(truth, [e[0] for e in events])   # = at(t) of each event, at once
    pos = np.full(q.shape, np.nan)
    head = np.full(q.shape, np.nan)
    bound: PosteriorBound | None = None
    t_prev = None
    offset = tuple(float(v) for v in np.asarray(turret_offset, dtype=float).reshape(3))
    e_offset = tuple(float(v) for v in np.asarray(emitter_offset, dtype=float).reshape(3))
    for (t, kind, item), true_pose in zip(events, poses):
        if bound is None:
            if kind == 1:
                continue        # no measurement yet: no bound
            bound = PosteriorBound(noise, true_pose)
        else:
            bound._predict_to(true_pose, t - t_prev)     # = predict_to, on the floats
        t_prev = t
        if kind == 1:
            pos[item], head[item] = bound.std()
        elif isinstance(item, BearingRecord):
            # = add_bearings(bound.pose, [beacon_xy], [variance], turret_offset)
            bound._add_bearing(float(item.beacon_xy[0]), float(item.beacon_xy[1]),
                               float(item.variance), offset)
        else:
            # = add_range_differences(bound.pose, ...), on the floats
            bound._add_range_differences(
                np.asarray(item.receivers_xyz, dtype=float).reshape(-1, 3).tolist(),
                tuple(np.asarray(item.ref_xyz, dtype=float).reshape(3).tolist()),
                np.asarray(item.variances, dtype=float).reshape(-1).tolist(),
                float(item.reference_variance), e_offset)
    return pos, head


# ---- the steady state of the running bound ---------------------------------------------------

def cycle_motion(noise: OdometryNoise, heading: float, distance: float, rotation: float = 0.0,
                 dt: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) (3, 3) of one motion step of the posterior bound: the robot at ``heading`` [rad]
    drives ``distance`` [m] straight ahead (and turns ``rotation`` [rad]) in ``dt`` [s]; F the
    Jacobian of ``motion.compose`` w.r.t. the pose, Q = G Σ Gᵀ the increment noise in map
    (what :meth:`PosteriorBound.predict` adds for that increment)."""
    inc = np.array([float(distance), 0.0, float(rotation)])
    F, G = compose_jacobians((0.0, 0.0, float(heading)), inc)
    return F, G @ noise.increment_covariance(inc, dt) @ G.T


@dataclasses.dataclass(frozen=True)
class SteadyState:
    """The periodic steady state of the posterior bound (stacks (M, 3, 3), NaN where there is
    none: the measurements do not determine the pose even with the motion): ``prior`` just
    before a cycle's information is added, ``posterior`` just after, ``converged`` (M,)."""

    prior: np.ndarray
    posterior: np.ndarray
    converged: np.ndarray

    @property
    def mean(self) -> np.ndarray:
        """(prior + posterior) / 2: the bound averaged over the cycle (to first order in the
        cycle's process noise, the steady state of the same information spread over it)."""
        return 0.5 * (self.prior + self.posterior)

    def position_std(self, which: str = 'mean') -> np.ndarray:
        """sqrt(trace of the position block) [m] of ``which`` (mean | prior | posterior)."""
        P = getattr(self, which)
        return np.sqrt(np.maximum(P[:, 0, 0] + P[:, 1, 1], 0.0))

    def heading_std(self, which: str = 'mean') -> np.ndarray:
        P = getattr(self, which)
        return np.sqrt(np.maximum(P[:, 2, 2], 0.0))


def _inv3_batch(W: np.ndarray) -> np.ndarray:
    """Inverses of a stack (M, 3, 3) of general 3x3 matrices (the adjugate over the
    determinant; a batched np.linalg.solve costs 10x more at this size); inf/NaN where singular."""
    a, b, c = W[:, 0, 0], W[:, 0, 1], W[:, 0, 2]
    d, e, f = W[:, 1, 0], W[:, 1, 1], W[:, 1, 2]
    g, h, i = W[:, 2, 0], W[:, 2, 1], W[:, 2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    out = np.empty_like(W)
    out[:, 0, 0], out[:, 1, 0], out[:, 2, 0] = A, B, C
    out[:, 0, 1], out[:, 1, 1], out[:, 2, 1] = c * h - b * i, a * i - c * g, b * g - a * h
    out[:, 0, 2], out[:, 1, 2], out[:, 2, 2] = b * f - c * e, c * d - a * f, a * e - b * d
    return out / (a * A + b * B + c * C)[:, None, None]


def steady_state_bound(F, Q, information, tol: float = 1e-8,
                       max_iterations: int = 60) -> SteadyState:
    """The fixed point of the posterior bound's recursion J ← (F J⁻¹ Fᵀ + Q)⁻¹ + I for M
    cycles at once: F, Q (3, 3) or (M, 3, 3) the motion of one cycle (:func:`cycle_motion`),
    information (M, 3, 3) the Fisher information the measurements of one cycle add. The
    robot repeating the same cycle forever: what the recursion of :class:`PosteriorBound`
    tends to where the layout and the motion change slowly along the path.

    In covariance form the prior P of a cycle solves the discrete algebraic Riccati equation
    P = F P (I + J P)⁻¹ Fᵀ + Q; it is solved by the structure-preserving doubling algorithm
    (Chu, Fan, Lin & Wang, "Structure-preserving algorithms for periodic discrete-time
    algebraic Riccati equations", Int. J. Control 77(8), 2004), which converges quadratically:
    A₀ = Fᵀ, G₀ = J, H₀ = Q; W = I + G H; A ← A W⁻¹ A; G ← G + A W⁻¹ G Aᵀ; H ← H + Aᵀ H W⁻¹ A;
    H → P (10-20 doublings: 2^k cycles). A point whose pose stays undetermined (no information
    on some direction the motion does not observe either) has no fixed point: NaN, converged
    False."""
    Jm = np.asarray(information, dtype=float).reshape(-1, 3, 3)
    m = Jm.shape[0]
    A = np.broadcast_to(np.swapaxes(np.asarray(F, dtype=float), -1, -2), (m, 3, 3)).copy()
    H = np.broadcast_to(np.asarray(Q, dtype=float), (m, 3, 3)).copy()
    G = Jm.copy()
    eye = np.eye(3)
    done = np.zeros(m, dtype=bool)
    bad = ~np.all(np.isfinite(Jm), axis=(1, 2))
    with np.errstate(all='ignore'):
        for _ in range(max_iterations):
            Wi = _inv3_batch(eye + G @ H)
            WA = Wi @ A
            At = np.swapaxes(A, -1, -2)
            H_new = H + At @ H @ WA
            H_new = 0.5 * (H_new + np.swapaxes(H_new, -1, -2))
            G = G + A @ (Wi @ G) @ At
            A = A @ WA
            step = np.abs(H_new - H).max(axis=(1, 2))
            scale = np.abs(H_new).max(axis=(1, 2))
            H = H_new
            bad |= ~(scale < 1e12)           # NaN or a pose the cycle never determines
            done = ~bad & (step <= tol * scale)
            if np.all(done | bad):
                break
        ok = done & ~bad
        prior = np.where(ok[:, None, None], H, np.nan)
        # posterior (P⁻¹ + J)⁻¹ = (I + P J)⁻¹ P
        post = _inv3_batch(eye + prior @ Jm) @ prior
        post = 0.5 * (post + np.swapaxes(post, -1, -2))
    return SteadyState(prior, np.where(ok[:, None, None], post, np.nan), ok)
