"""Extended Kalman filter on the planar pose (x, y, θ) in `map`, built on filterpy 2.0.0 (predict and
the updates, the hot path, are filterpy's equations hand-written on floats: see predict).

- predict: from a body-frame odometry increment u = (dx, dy, dθ) (motion.relative of two odometry
  poses): x⁺ = x ⊕ u, P⁺ = F·P·Fᵀ + G·Σ_u·Gᵀ with Σ_u from motion.OdometryNoise (motion-
  proportional) — F, G the Jacobians of ⊕ (motion.compose_jacobians). filterpy's predict() is
  used with predict_x overridden for the nonlinear motion, as filterpy documents.
- update_bearing: one BeAMS bearing (Pierlot & Van Droogenbroeck, "BeAMS": Φ_b, counter-
  clockwise from the turret x axis) to a known beacon, measured by a turret mounted at
  (x, y, yaw) on base_link; the innovation is wrapped to (−π, π] (a bearing near 0/2π must not
  produce a 2π residual).
- update_range_differences: one IR-LPS DPOA batch (Martín-Gorostiza et al., "Coverage-Mapping
  Method Based on a Hardware Model for Mobile-Robot Positioning in Intelligent Spaces") as ONE
  vector measurement d_i = |e − r_i| − |e − r_ref| with its full covariance (the common
  reference correlates the differences: Q = diag(σ_i²) + σ_ref²·11ᵀ), e the emitter at
  (x, y, z) on base_link.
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

from interfaces_py.planar import compose, mount_point, wrap_angle

from .motion import OdometryNoise
from .range_differences import EmitterAtReceiverError, mounted_range_differences
from .triangulation import UndeterminedPoseError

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


def range_difference_model(pose, receivers_xyz, ref_xyz, emitter_offset_xyz):
    """Predicted range differences (N,) [m] and Jacobian (N, 3) w.r.t. pose (x, y, θ).

    The emitter is at (x, y, 0) + (R(θ)·(o_x, o_y), o_z) in map (base_link on the floor, z = 0)."""
    x, y, th = (float(v) for v in np.asarray(pose, dtype=float).reshape(-1)[:3])
    rows = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3).tolist()
    h, J = _range_difference_rows(x, y, th, rows, np.asarray(ref_xyz, dtype=float).reshape(3),
                                  emitter_offset_xyz)
    return np.array(h), np.array(J).reshape(-1, 3)


def predict_floats(x: tuple, P: tuple, inc: tuple, dt: float,
                   noise: OdometryNoise) -> tuple[tuple, tuple]:
    """One EKF prediction on floats: x ⊕ u and F·P·Fᵀ + G·Σ_u·Gᵀ (F, G the Jacobians of ⊕,
    Σ_u from ``noise``) for x = (x, y, θ), P the 9 row-major covariance entries, inc = (dx, dy,
    dθ) that took dt [s]. Returns (x⁺, P⁺) as tuples (θ wrapped)."""
    # filterpy's predict (x ⊕ u, F·P·Fᵀ + G·Σ·Gᵀ) written out on floats, like update_bearing:
    # 24 µs → ~5 µs (bench_localization.py), four times per revolution; the same numbers to
    # 1e-12 (tests/unit/test_ekf.py)
    u0, u1, u2 = inc
    x, y, th = x
    # x ⊕ u and F = [[1, 0, f02], [0, 1, f12], [0, 0, 1]] (compose, compose_jacobians)
    px, py, f02, f12 = mount_point(x, y, th, u0, u1)
    c, s = math.cos(th), math.sin(th)
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = P
    # F·P
    q00, q01, q02 = p00 + f02 * p20, p01 + f02 * p21, p02 + f02 * p22
    q10, q11, q12 = p10 + f12 * p20, p11 + f12 * p21, p12 + f12 * p22
    # G·Σ·Gᵀ, G = R(θ) ⊕ 1: the increment's xy covariance rotated to map
    uc, us, v_long, v_lat, v_th = noise._components((u0, u1, u2), dt)
    sxx = uc * uc * v_long + us * us * v_lat
    syy = us * us * v_long + uc * uc * v_lat
    sxy = uc * us * (v_long - v_lat)
    g00 = c * (c * sxx - s * sxy) - s * (c * sxy - s * syy)
    g01 = s * (c * sxx - s * sxy) + c * (c * sxy - s * syy)
    g11 = s * (s * sxx + c * sxy) + c * (s * sxy + c * syy)
    return ((px, py, wrap_angle(th + u2)),
            (q00 + f02 * q02 + g00, q01 + f12 * q02 + g01, q02,
             q10 + f02 * q12 + g01, q11 + f12 * q12 + g11, q12,
             p20 + f02 * p22, p21 + f12 * p22, p22 + v_th))


class PoseEKF:
    """EKF on (x [m], y [m], θ [rad]) in map. See the module doc.

    noise: odometry increment noise model; gate_probability: default χ² gate probability.
    The state lives as Python floats (every bearing predicts and updates it: 3 × 3 numpy
    temporaries would dominate); ``kf`` gives it as a filterpy ExtendedKalmanFilter."""

    def __init__(self, noise: OdometryNoise | None = None,
                 gate_probability: float = 0.999) -> None:
        if not (0.0 < gate_probability < 1.0):
            raise ValueError(f'gate_probability must be in (0, 1), got {gate_probability!r}')
        self.noise = noise if noise is not None else OdometryNoise()
        self.gate_probability = float(gate_probability)
        self._kf = _SE2ExtendedKalmanFilter(dim_x=3, dim_z=1)
        self._x = (0.0, 0.0, 0.0)                       # x, y, θ
        self._P = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)   # row-major

    # ---- state -------------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """State (x, y, θ) as a (3,) copy."""
        return np.array(self._x)

    @property
    def P(self) -> np.ndarray:
        """Covariance (3, 3) copy."""
        p = self._P
        return np.array([p[0:3], p[3:6], p[6:9]])

    @property
    def kf(self) -> ExtendedKalmanFilter:
        """The state as filterpy's ExtendedKalmanFilter (x (3, 1), P (3, 3): copies; setting
        them there does not change this filter, set_state does)."""
        self._kf.x = np.array(self._x).reshape(3, 1)
        self._kf.P = self.P
        return self._kf

    def initialise(self, pose, cov) -> None:
        """Set the state to pose (3,) with covariance cov (3, 3) (symmetric positive definite)."""
        p = np.asarray(pose, dtype=float).reshape(3)
        C = np.asarray(cov, dtype=float)
        if C.shape != (3, 3) or not np.all(np.isfinite(C)) or not np.all(np.isfinite(p)):
            raise ValueError('initialise: pose must be finite (3,) and cov finite (3, 3)')
        C = 0.5 * (C + C.T)
        if np.min(np.linalg.eigvalsh(C)) <= 0.0:
            raise ValueError('initialise: cov must be positive definite')
        x, y, th = p.tolist()
        self._x = (x, y, wrap_angle(th))
        self._P = tuple(C.reshape(9).tolist())

    def set_state(self, x, P) -> None:
        """Restore a stored (x, P) without checks (used when rewinding): arrays, or the tuples
        of :attr:`state`."""
        self._x = x if type(x) is tuple and len(x) == 3 else \
            tuple(np.asarray(x, dtype=float).reshape(3).tolist())
        self._P = P if type(P) is tuple and len(P) == 9 else \
            tuple(np.asarray(P, dtype=float).reshape(9).tolist())

    @property
    def state(self) -> tuple[tuple, tuple]:
        """(x, P) as tuples of floats: (x, y, θ) and P's 9 entries row-major (immutable: what
        a log stores and set_state restores)."""
        return self._x, self._P

    # ---- predict -----------------------------------------------------------------------------
    def predict(self, inc, dt: float = 0.0) -> None:
        """Propagate by a body-frame odometry increment inc = (dx [m], dy [m], dθ [rad]) that took
        dt [s]; process noise from the motion-proportional model."""
        # filterpy's predict (x ⊕ u, F·P·Fᵀ + G·Σ·Gᵀ) written out on floats, like update_bearing:
        # 24 µs → ~5 µs (bench_localization.py), four times per revolution; the same numbers to
        # 1e-12 (tests/unit/test_ekf.py)
        if type(inc) is tuple:
            u0, u1, u2 = (float(v) for v in inc)
        else:
            u0, u1, u2 = np.asarray(inc, dtype=float).reshape(3).tolist()
        self._x, self._P = predict_floats(self._x, self._P, (u0, u1, u2), dt, self.noise)

    # ---- updates -----------------------------------------------------------------------------
    def update_bearing(self, beacon_xy, bearing: float, variance: float,
                       turret_offset=(0.0, 0.0, 0.0), gate: float | None = None) -> GateResult:
        """Fuse one bearing [rad] (counter-clockwise from the turret x axis) to the beacon at
        beacon_xy (2,) [m, map], variance [rad²], turret_offset (x [m], y [m], yaw [rad]) on
        base_link; gate: explicit d² threshold (default: χ²₁ at gate_probability)."""
        if not (math.isfinite(bearing) and math.isfinite(variance) and variance > 0.0):
            raise ValueError('update_bearing: bearing must be finite and variance finite > 0')
        # Hand-written scalar path instead of filterpy's update(): the same EKF equations in the
        # same order (K = P·Hᵀ·S⁻¹, Joseph form), but on Python floats. filterpy spends ~60 µs
        # here on 3×3 / 1×1 numpy temporaries, linalg.inv of a 1×1 S and deepcopies (measured,
        # bench_localization.py); the fast path takes ~10 µs and equals it to 1e-12
        # (tests/unit/test_ekf.py); predict and the vector DPOA update are written out too.
        if type(beacon_xy) is tuple and len(beacon_xy) == 2:
            bx, by = float(beacon_xy[0]), float(beacon_xy[1])
        else:
            bx, by = np.asarray(beacon_xy, dtype=float).reshape(2).tolist()
        if type(turret_offset) is tuple and len(turret_offset) == 3:
            ox, oy, oyaw = (float(v) for v in turret_offset)
        else:
            ox, oy, oyaw = np.asarray(turret_offset, dtype=float).reshape(3).tolist()
        x, y, th = self._x
        # bearing_ls.bearing_model for one beacon (h and its Jacobian row H)
        sx, sy, dsx, dsy = mount_point(x, y, th, ox, oy)     # the turret in map, d/dθ
        dx, dy = bx - sx, by - sy
        q = dx * dx + dy * dy
        if q == 0.0:
            raise UndeterminedPoseError('bearing model: the sensor is at a beacon position')
        h = wrap_angle(math.atan2(dy, dx) - th - oyaw)
        h0, h1 = dy / q, -dx / q
        h2 = (dy * dsx - dx * dsy) / q - 1.0
        p00, p01, p02, p10, p11, p12, p20, p21, p22 = self._P
        r = float(variance)
        # P·Hᵀ, S = H·P·Hᵀ + R
        a0 = p00 * h0 + p01 * h1 + p02 * h2
        a1 = p10 * h0 + p11 * h1 + p12 * h2
        a2 = p20 * h0 + p21 * h1 + p22 * h2
        S = h0 * a0 + h1 * a1 + h2 * a2 + r
        nu = wrap_angle(float(bearing) - h)
        d2 = nu * (nu / S) if S != 0.0 else math.inf
        thr = chi2_threshold(self.gate_probability, 1) if gate is None else float(gate)
        innovation = np.array([nu])
        if not d2 <= thr:
            return GateResult(False, d2, thr, 1, innovation)
        si = 1.0 / S
        k0, k1, k2 = a0 * si, a1 * si, a2 * si
        # Joseph form P⁺ = (I − K·H)·P·(I − K·H)ᵀ + K·R·Kᵀ (filterpy's, numerically stable)
        m00, m01, m02 = 1.0 - k0 * h0, -k0 * h1, -k0 * h2
        m10, m11, m12 = -k1 * h0, 1.0 - k1 * h1, -k1 * h2
        m20, m21, m22 = -k2 * h0, -k2 * h1, 1.0 - k2 * h2
        rk0, rk1, rk2 = k0 * r, k1 * r, k2 * r
        self._P = _joseph(self._P, (m00, m01, m02, m10, m11, m12, m20, m21, m22),
                          (rk0 * k0, rk0 * k1, rk0 * k2, rk1 * k0, rk1 * k1, rk1 * k2,
                           rk2 * k0, rk2 * k1, rk2 * k2))
        self._x = (x + k0 * nu, y + k1 * nu, wrap_angle(th + k2 * nu))
        return GateResult(True, d2, thr, 1, innovation)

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
        # A batch is a few rows: filterpy's update (Joseph form) written out on Python floats,
        # like update_bearing (numpy's and scipy's per-call cost on the 3 × N temporaries was
        # most of the ~120 µs a batch took); S⁻¹ applied through S's Cholesky factor (S =
        # J·P·Jᵀ + R is symmetric positive definite), to 1e-12 (tests/unit/test_ekf.py).
        dl = d.tolist()
        keep = [i for i, v in enumerate(dl) if math.isfinite(v)]
        if not keep:
            raise ValueError('update_range_differences: no finite range difference')
        Rl = Rm.tolist()
        rows = ri.tolist()
        if len(keep) < n:
            dl = [dl[i] for i in keep]
            rows = [rows[i] for i in keep]
            Rl = [[Rl[i][j] for j in keep] for i in keep]
        if not all(math.isfinite(v) for row in Rl for v in row):
            raise ValueError('update_range_differences: R must be finite')
        x, y, th = self._x
        h, J = _range_difference_rows(x, y, th, rows, ref_xyz, emitter_offset_xyz)
        nu = [di - hi for di, hi in zip(dl, h)]
        m = len(nu)
        thr = chi2_threshold(self.gate_probability, m) if gate is None else float(gate)
        innovation = np.array(nu)
        p00, p01, p02, p10, p11, p12, p20, p21, p22 = self._P
        PHT = [(p00 * j0 + p01 * j1 + p02 * j2, p10 * j0 + p11 * j1 + p12 * j2,
                p20 * j0 + p21 * j1 + p22 * j2) for j0, j1, j2 in J]       # P·Jᵀ, by column
        # S = J·P·Jᵀ + R = L·Lᵀ, row by row
        L: list[list[float]] = []
        for i, (ji0, ji1, ji2) in enumerate(J):
            Li: list[float] = []
            for j in range(i + 1):
                a0, a1, a2 = PHT[j]
                v = ji0 * a0 + ji1 * a1 + ji2 * a2 + Rl[i][j]
                Lj = L[j] if j < i else Li
                for k in range(j):
                    v -= Li[k] * Lj[k]
                if j < i:
                    Li.append(v / Lj[j])
                elif v > 0.0:
                    Li.append(math.sqrt(v))
                else:                               # S not positive definite
                    return GateResult(False, math.inf, thr, m, innovation)
            L.append(Li)
        # Y = L⁻¹·[P·Jᵀ columns | ν] (forward), then X = L⁻ᵀ·Y = S⁻¹·[...]: X[i][:3] is row i
        # of Kᵀ = S⁻¹·J·P, X[i][3] = (S⁻¹·ν)_i
        Y: list[tuple] = []
        for i, Li in enumerate(L):
            b0, b1, b2 = PHT[i]
            b3 = nu[i]
            for k in range(i):
                lk, yk = Li[k], Y[k]
                b0, b1, b2, b3 = b0 - lk * yk[0], b1 - lk * yk[1], b2 - lk * yk[2], b3 - lk * yk[3]
            di = Li[i]
            Y.append((b0 / di, b1 / di, b2 / di, b3 / di))
        d2 = sum([yi[3] * yi[3] for yi in Y])      # νᵀ·S⁻¹·ν = |L⁻¹·ν|²
        if not d2 <= thr:
            return GateResult(False, d2, thr, m, innovation)
        X: list = [None] * m
        for i in range(m - 1, -1, -1):
            b0, b1, b2, b3 = Y[i]
            for k in range(i + 1, m):
                lk, xk = L[k][i], X[k]
                b0, b1, b2, b3 = b0 - lk * xk[0], b1 - lk * xk[1], b2 - lk * xk[2], b3 - lk * xk[3]
            di = L[i][i]
            X[i] = (b0 / di, b1 / di, b2 / di, b3 / di)
        # K = P·Jᵀ·S⁻¹ (3 × m, column i = X[i][:3]); x⁺ = x + K·ν; Joseph form
        # P⁺ = (I − K·J)·P·(I − K·J)ᵀ + K·R·Kᵀ, the sums over the m pairs in one pass each
        dx0 = dx1 = dx2 = 0.0
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0          # K·J
        c00 = c01 = c02 = c11 = c12 = c22 = 0.0                            # K·R·Kᵀ
        for (k0, k1, k2, _), (j0, j1, j2), nui, Ri in zip(X, J, nu, Rl):
            dx0, dx1, dx2 = dx0 + k0 * nui, dx1 + k1 * nui, dx2 + k2 * nui
            a00, a01, a02 = a00 + k0 * j0, a01 + k0 * j1, a02 + k0 * j2
            a10, a11, a12 = a10 + k1 * j0, a11 + k1 * j1, a12 + k1 * j2
            a20, a21, a22 = a20 + k2 * j0, a21 + k2 * j1, a22 + k2 * j2
            t0 = t1 = t2 = 0.0                                             # (R·Kᵀ) row i
            for r, xj in zip(Ri, X):
                t0, t1, t2 = t0 + r * xj[0], t1 + r * xj[1], t2 + r * xj[2]
            c00, c01, c02 = c00 + k0 * t0, c01 + k0 * t1, c02 + k0 * t2
            c11, c12, c22 = c11 + k1 * t1, c12 + k1 * t2, c22 + k2 * t2
        m00, m01, m02 = 1.0 - a00, -a01, -a02
        m10, m11, m12 = -a10, 1.0 - a11, -a12
        m20, m21, m22 = -a20, -a21, 1.0 - a22
        self._P = _joseph(self._P, (m00, m01, m02, m10, m11, m12, m20, m21, m22),
                          (c00, c01, c02, c01, c11, c12, c02, c12, c22))
        self._x = (x + dx0, y + dx1, wrap_angle(th + dx2))
        return GateResult(True, d2, thr, m, innovation)


def _joseph(P: tuple, m: tuple, c: tuple) -> tuple:
    """filterpy's Joseph form on floats, P⁺ = M·P·Mᵀ + C, with M = I − K·H and C = K·R·Kᵀ
    (row-major 3 × 3 tuples): numerically stable for any gain, the covariance stays symmetric
    positive semi-definite."""
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = P
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    # B = M·P
    b00 = m00 * p00 + m01 * p10 + m02 * p20
    b01 = m00 * p01 + m01 * p11 + m02 * p21
    b02 = m00 * p02 + m01 * p12 + m02 * p22
    b10 = m10 * p00 + m11 * p10 + m12 * p20
    b11 = m10 * p01 + m11 * p11 + m12 * p21
    b12 = m10 * p02 + m11 * p12 + m12 * p22
    b20 = m20 * p00 + m21 * p10 + m22 * p20
    b21 = m20 * p01 + m21 * p11 + m22 * p21
    b22 = m20 * p02 + m21 * p12 + m22 * p22
    return (b00 * m00 + b01 * m01 + b02 * m02 + c[0],
            b00 * m10 + b01 * m11 + b02 * m12 + c[1],
            b00 * m20 + b01 * m21 + b02 * m22 + c[2],
            b10 * m00 + b11 * m01 + b12 * m02 + c[3],
            b10 * m10 + b11 * m11 + b12 * m12 + c[4],
            b10 * m20 + b11 * m21 + b12 * m22 + c[5],
            b20 * m00 + b21 * m01 + b22 * m02 + c[6],
            b20 * m10 + b21 * m11 + b22 * m12 + c[7],
            b20 * m20 + b21 * m21 + b22 * m22 + c[8])


def _range_difference_rows(x: float, y: float, th: float, receivers: list, ref_xyz,
                           emitter_offset_xyz) -> tuple[list, list]:
    """range_difference_model on floats: (h, J rows) for receivers [[x, y, z], ...] with the
    emitter mounted at ``emitter_offset_xyz`` on base_link."""
    ox, oy, oz = (float(v) for v in emitter_offset_xyz)
    ex, ey, dex, dey = mount_point(x, y, th, ox, oy)
    try:
        return mounted_range_differences(ex, ey, dex, dey, oz, receivers, ref_xyz)
    except EmitterAtReceiverError as exc:
        raise ValueError(f'range differences: {exc}') from None
