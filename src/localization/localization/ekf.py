"""Extended Kalman filter on the planar pose (x, y, θ) in `map`, built on filterpy 2.0.0.

- predict: from a body-frame odometry increment u = (dx, dy, dθ) (motion.relative of two odometry
  poses): x⁺ = x ⊕ u, P⁺ = F·P·Fᵀ + G·Σ_u·Gᵀ with Σ_u from motion.OdometryNoise (motion-
  proportional) — F, G the Jacobians of ⊕ (motion.compose_jacobians). filterpy's predict() is
  used with predict_x overridden for the nonlinear motion, as filterpy documents.
- update_bearing: one BeAMS bearing (seed 000: Φ_b, counter-clockwise from the turret x axis) to a
  known beacon, measured by a turret mounted at (x, y, yaw) on base_link; the innovation is
  wrapped to (−π, π] (a bearing near 0/2π must not produce a 2π residual).
- update_range_differences: one IR-LPS DPOA batch (seed 002) as ONE vector measurement
  d_i = |e − r_i| − |e − r_ref| with its full covariance (the common reference correlates the
  differences: Q = diag(σ_i²) + σ_ref²·11ᵀ), e the emitter at (x, y, z) on base_link.
- Mahalanobis gating: d² = νᵀ S⁻¹ ν with S = H P Hᵀ + R; rejected when d² exceeds the χ²
  quantile of the measurement dimension at gate_probability (or an explicit gate threshold).
  A rejected measurement leaves the state untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from .bearing_ls import bearing_model
from .motion import OdometryNoise, compose, compose_jacobians, wrap_angle

__all__ = ['GateResult', 'PoseEKF', 'chi2_threshold', 'range_difference_model']


@lru_cache(maxsize=256)
def chi2_threshold(probability: float, dof: int) -> float:
    """χ² quantile for gating: P(d² ≤ threshold) = probability for a consistent measurement."""
    return float(chi2.ppf(probability, dof))


@dataclass(frozen=True)
class GateResult:
    """Outcome of an update: accepted, d2 (squared Mahalanobis distance of the innovation),
    threshold (the gate applied), dof (measurement dimension), innovation (ν, wrapped for
    angles)."""

    accepted: bool
    d2: float
    threshold: float
    dof: int
    innovation: np.ndarray


class _SE2ExtendedKalmanFilter(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction is pose composition (x ⊕ u) instead of F·x + B·u."""

    def predict_x(self, u=0):
        self.x = compose(self.x.reshape(3), np.asarray(u, dtype=float)).reshape(3, 1)


def _wrap_residual(a, b):
    return wrap_angle(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))


def range_difference_model(pose, receivers_xyz, ref_xyz, emitter_offset_xyz):
    """Predicted range differences (N,) [m] and Jacobian (N, 3) w.r.t. pose (x, y, θ).

    The emitter is at (x, y, 0) + (R(θ)·(o_x, o_y), o_z) in map (base_link on the floor, z = 0)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    ox, oy, oz = (float(v) for v in emitter_offset_xyz)
    c, s = math.cos(th), math.sin(th)
    e = np.array([x + c * ox - s * oy, y + s * ox + c * oy, oz])
    de_dth = np.array([-s * ox - c * oy, c * ox - s * oy])
    ri = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
    r0 = np.asarray(ref_xyz, dtype=float).reshape(3)
    vi = e[None, :] - ri
    v0 = e - r0
    rho_i = np.linalg.norm(vi, axis=1)
    rho_0 = float(np.linalg.norm(v0))
    if rho_0 == 0.0 or np.any(rho_i == 0.0):
        raise ValueError('range differences: the emitter is at a receiver position')
    g = vi[:, :2] / rho_i[:, None] - v0[None, :2] / rho_0  # ∂h/∂e_xy
    J = np.empty((ri.shape[0], 3))
    J[:, :2] = g
    J[:, 2] = g @ de_dth
    return rho_i - rho_0, J


class PoseEKF:
    """EKF on (x [m], y [m], θ [rad]) in map. See the module doc.

    noise: odometry increment noise model; gate_probability: default χ² gate probability."""

    def __init__(self, noise: OdometryNoise | None = None,
                 gate_probability: float = 0.999) -> None:
        if not (0.0 < gate_probability < 1.0):
            raise ValueError(f'gate_probability must be in (0, 1), got {gate_probability!r}')
        self.noise = noise if noise is not None else OdometryNoise()
        self.gate_probability = float(gate_probability)
        self.kf = _SE2ExtendedKalmanFilter(dim_x=3, dim_z=1)
        self.kf.P = np.eye(3)

    # ---- state -------------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """State (x, y, θ) as a (3,) copy."""
        return self.kf.x.reshape(3).copy()

    @property
    def P(self) -> np.ndarray:
        """Covariance (3, 3) copy."""
        return self.kf.P.copy()

    def initialise(self, pose, cov) -> None:
        """Set the state to pose (3,) with covariance cov (3, 3) (symmetric positive definite)."""
        p = np.asarray(pose, dtype=float).reshape(3)
        C = np.asarray(cov, dtype=float)
        if C.shape != (3, 3) or not np.all(np.isfinite(C)) or not np.all(np.isfinite(p)):
            raise ValueError('initialise: pose must be finite (3,) and cov finite (3, 3)')
        C = 0.5 * (C + C.T)
        if np.min(np.linalg.eigvalsh(C)) <= 0.0:
            raise ValueError('initialise: cov must be positive definite')
        self.kf.x = np.array([[p[0]], [p[1]], [wrap_angle(float(p[2]))]])
        self.kf.P = C

    def set_state(self, x, P) -> None:
        """Restore a stored (x, P) without checks (used when rewinding)."""
        self.kf.x = np.asarray(x, dtype=float).reshape(3, 1).copy()
        self.kf.P = np.asarray(P, dtype=float).copy()

    # ---- predict -----------------------------------------------------------------------------
    def predict(self, inc, dt: float = 0.0) -> None:
        """Propagate by a body-frame odometry increment inc = (dx [m], dy [m], dθ [rad]) that took
        dt [s]; process noise from the motion-proportional model."""
        u = np.asarray(inc, dtype=float).reshape(3)
        F, G = compose_jacobians(self.kf.x.reshape(3), u)
        self.kf.F = F
        self.kf.Q = G @ self.noise.increment_covariance(u, dt) @ G.T
        self.kf.predict(u=u)

    # ---- updates -----------------------------------------------------------------------------
    def _gate(self, nu, H, R, gate):
        S = H @ self.kf.P @ H.T + R
        try:
            d2 = float(nu @ np.linalg.solve(S, nu))
        except np.linalg.LinAlgError:
            d2 = math.inf
        dof = nu.shape[0]
        thr = chi2_threshold(self.gate_probability, dof) if gate is None else float(gate)
        return d2, thr, dof

    def update_bearing(self, beacon_xy, bearing: float, variance: float,
                       turret_offset=(0.0, 0.0, 0.0), gate: float | None = None) -> GateResult:
        """Fuse one bearing [rad] (counter-clockwise from the turret x axis) to the beacon at
        beacon_xy (2,) [m, map], variance [rad²], turret_offset (x [m], y [m], yaw [rad]) on
        base_link; gate: explicit d² threshold (default: χ²₁ at gate_probability)."""
        if not (math.isfinite(bearing) and math.isfinite(variance) and variance > 0.0):
            raise ValueError('update_bearing: bearing must be finite and variance finite > 0')
        h, J = bearing_model(self.kf.x.reshape(3), np.asarray(beacon_xy, dtype=float)
                             .reshape(1, 2), np.asarray(turret_offset, dtype=float))
        nu = np.array([wrap_angle(float(bearing) - float(h[0]))])
        R = np.array([[float(variance)]])
        d2, thr, dof = self._gate(nu, J, R, gate)
        if not d2 <= thr:
            return GateResult(False, d2, thr, dof, nu)
        self.kf.update(np.array([[float(bearing)]]), HJacobian=lambda _x: J,
                       Hx=lambda _x: h.reshape(1, 1), R=R, residual=_wrap_residual)
        self.kf.x[2, 0] = wrap_angle(float(self.kf.x[2, 0]))
        return GateResult(True, d2, thr, dof, nu)

    def update_range_differences(self, receivers_xyz, ref_xyz, range_diffs, R,
                                 emitter_offset_xyz=(0.0, 0.0, 0.0),
                                 gate: float | None = None) -> GateResult:
        """Fuse one batch of range differences d_i = |e − r_i| − |e − r_ref| [m] jointly.

        receivers_xyz: (N, 3) [m, map] (not including the reference); ref_xyz: (3,) reference
        receiver; range_diffs: (N,) [m] (NaN entries are dropped with their rows/columns of R);
        R: (N, N) covariance [m²]; emitter_offset_xyz: emitter position on base_link [m];
        gate: explicit d² threshold (default: χ²_N at gate_probability)."""
        d = np.asarray(range_diffs, dtype=float).reshape(-1)
        ri = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
        Rm = np.asarray(R, dtype=float)
        n = d.shape[0]
        if ri.shape[0] != n or Rm.shape != (n, n):
            raise ValueError(f'update_range_differences: receivers_xyz ({ri.shape}), '
                             f'range_diffs ({d.shape}) and R ({Rm.shape}) disagree in size')
        keep = np.isfinite(d)
        if not keep.any():
            raise ValueError('update_range_differences: no finite range difference')
        if not keep.all():
            d, ri, Rm = d[keep], ri[keep], Rm[np.ix_(keep, keep)]
        if not np.all(np.isfinite(Rm)):
            raise ValueError('update_range_differences: R must be finite')
        h, J = range_difference_model(self.kf.x.reshape(3), ri, ref_xyz, emitter_offset_xyz)
        nu = d - h
        d2, thr, dof = self._gate(nu, J, Rm, gate)
        if not d2 <= thr:
            return GateResult(False, d2, thr, dof, nu)
        self.kf.update(d.reshape(-1, 1), HJacobian=lambda _x: J, Hx=lambda _x: h.reshape(-1, 1),
                       R=Rm)
        self.kf.x[2, 0] = wrap_angle(float(self.kf.x[2, 0]))
        return GateResult(True, d2, thr, dof, nu)
