"""ToTal three-object triangulation (Pierlot & Van Droogenbroeck, IEEE T-RO 30(3), 2014).

The BeAMS paper (seed 000, Sec. I) cites its triangulation as [34] (the EUROBOT 2011 "power
center of three circles" paper, of which the T-RO 2014 article is the journal version).
Given three beacons B1, B2, B3 at known map positions (m) and the three bearings α1, α2, α3 (rad,
counter-clockwise from the robot heading, the BeAMS / REP-103 convention), ToTal returns the robot
position (x_R, y_R) and heading θ.

The algorithm (the paper's final version of ToTal, steps as published; equation symbols as there):

1. translate so that B2 is the origin: x'_1 = x_1 − x_2, y'_1 = y_1 − y_2, x'_3 = x_3 − x_2, ...
2. the three cotangents T12 = cot(α2 − α1), T23 = cot(α3 − α2), T31 = (1 − T12·T23)/(T12 + T23);
3. the modified centres of the three circles through (robot, B_i, B_j):
   x'_12 = x'_1 + T12·y'_1,  y'_12 = y'_1 − T12·x'_1,
   x'_23 = x'_3 − T23·y'_3,  y'_23 = y'_3 + T23·x'_3,
   x'_31 = (x'_3 + x'_1) + T31·(y'_3 − y'_1),  y'_31 = (y'_3 + y'_1) − T31·(x'_3 − x'_1);
4. k'_31 = x'_1·x'_3 + y'_1·y'_3 + T31·(x'_1·y'_3 − x'_3·y'_1);
5. D = (x'_12 − x'_23)(y'_23 − y'_31) − (y'_12 − y'_23)(x'_23 − x'_31); D = 0 ⇔ the robot is on
   the circle through the three beacons (the three circle centres are collinear) and the pose is
   undetermined;
6. x_R = x_2 + k'_31·(y'_12 − y'_23)/D,  y_R = y_2 + k'_31·(x'_23 − x'_12)/D;
7. θ = atan2(y_1 − y_R, x_1 − x_R) − α1.

1/D is the paper's reliability measure (1/m²; its magnitude grows without bound towards the
beacons' circumcircle and is 0 on a line through two beacons).

Special cases: a bearing difference of 0 or π (robot on the line through two beacons) makes one
cotangent infinite; the authors' implementation replaces it by a large finite value (PyGeodesy's
`pierlot` does the same, its `pierlotx` takes exact limits). We handle them exactly:
- T31 enters only through the ratio num/den = (1 − T12·T23)/(T12 + T23); steps 3–6 are multiplied
  through by den (homogeneous form), so T31 = ∞ (den = 0) needs no division and gives the exact
  limit (the circle through B3, B1 degenerates to the line B3B1; 1/D = den/(den·D) = 0).
- if T12 or T23 would be (nearly) infinite, the beacons are permuted cyclically so that the pair
  with the smallest |sin(Δα)| becomes the pair (3, 1); a cyclic permutation leaves the robot
  position, the sign of D and |D| unchanged. At most one pair can be degenerate unless the robot
  coincides with a beacon or is collinear with all three, both of which lie on the circumcircle.
Collinear beacons are fine (their "circle" is their line): only a robot on that line is
undetermined.

No rclpy here: pure numpy / math, unit-tested in tests/unit/test_triangulation.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    'TotalResult',
    'TotalBatchResult',
    'UndeterminedPoseError',
    'total',
    'total_with_reliability',
    'total_batch',
    'DEFAULT_MAX_SCALED_INV_D',
]

# Below this |sin(Δα)| the cotangent of a pair is considered (nearly) infinite and the beacons are
# permuted so that this pair becomes the (3, 1) pair, handled exactly by the homogeneous form.
# Any value in (0, 0.5) is exact; 1e-3 keeps |T12·T23| < 1e6 so no precision is lost.
_PERMUTE_SIN = 1e-3

# Undetermined when |1/D|·L² exceeds this, with L² = |B1 − B2|² + |B3 − B2|² (dimensionless).
# |1/D| grows as 1/δ² at a distance δ from the circumcircle, while the position error of
# noise-free input grows only as 1/δ: measured, error ≈ 4e-15·sqrt(|1/D|·L²)·L, so 1e12 rejects
# only robots within ~2e-7·R of the circle and keeps the noise-free error below ~4e-9·L.
# (The circle itself gives D = 0 in exact arithmetic.)
DEFAULT_MAX_SCALED_INV_D = 1e12


class UndeterminedPoseError(ValueError):
    """The pose cannot be determined (robot on the beacons' circumcircle, or degenerate input)."""


@dataclass(frozen=True)
class TotalResult:
    """One ToTal solution.

    x, y: robot position [m, map]; theta: heading [rad, in (−π, π]]; inv_d: the paper's 1/D
    [1/m², signed; |inv_d| is the reliability measure, small = reliable]."""

    x: float
    y: float
    theta: float
    inv_d: float

    @property
    def reliability(self) -> float:
        """|1/D| [1/m²]: the paper's reliability measure (larger = less reliable)."""
        return abs(self.inv_d)


@dataclass(frozen=True)
class TotalBatchResult:
    """Batch ToTal solutions, one entry per row; invalid rows hold NaN.

    x, y [m], theta [rad], inv_d [1/m²] are (N,) float64 arrays; valid is an (N,) bool mask."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    inv_d: np.ndarray
    valid: np.ndarray


def _wrap(a: float) -> float:
    """Wrap an angle to (−π, π]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def _check_scalar_input(beacons, angles) -> tuple[np.ndarray, np.ndarray]:
    b = np.asarray(beacons, dtype=float)
    a = np.asarray(angles, dtype=float)
    if b.shape != (3, 2):
        raise ValueError(f'beacons must have shape (3, 2) [m], got {b.shape}')
    if a.shape != (3,):
        raise ValueError(f'angles must have shape (3,) [rad], got {a.shape}')
    if not np.all(np.isfinite(b)):
        raise ValueError('beacons must be finite')
    if not np.all(np.isfinite(a)):
        raise ValueError('angles must be finite')
    return b, a


def _total_core(x1, y1, x2, y2, x3, y3, c12, s12, c23, s23):
    """Steps 1-5 of ToTal, the same arithmetic for floats (scalar path) and numpy arrays (batch).

    Returns (k31, dy12, dx12, den, dh, L²): step 6 is x_R = x2 + k31·dy12/dh, y_R = y2 +
    k31·dx12/dh; den is T31's denominator (T31 is kept as the ratio num/den, which handles a
    bearing difference of 0 or π between B3 and B1 without a division), dh = D·den (so 1/D =
    den/dh), and L² = |B1−B2|² + |B3−B2|² for the reliability test.
    """
    # step 1: B2 at the origin
    x1p, y1p = x1 - x2, y1 - y2
    x3p, y3p = x3 - x2, y3 - y2
    # step 2: cotangents; T31 = num/den kept as a ratio (homogeneous form, see module doc)
    t12 = c12 / s12
    t23 = c23 / s23
    num = 1.0 - t12 * t23
    den = t12 + t23
    # step 3: modified circle centres (the (3,1) centre multiplied by den)
    x12 = x1p + t12 * y1p
    y12 = y1p - t12 * x1p
    x23 = x3p - t23 * y3p
    y23 = y3p + t23 * x3p
    x31 = den * (x3p + x1p) + num * (y3p - y1p)
    y31 = den * (y3p + y1p) - num * (x3p - x1p)
    # step 4: k'_31 (times den)
    k31 = den * (x1p * x3p + y1p * y3p) + num * (x1p * y3p - x3p * y1p)
    # step 5: D (times den)
    dy12 = y12 - y23
    dx12 = x23 - x12
    # = (x'12 − x'23)(den·y'23 − y'31) − (y'12 − y'23)(den·x'23 − x'31), rearranged
    dh = dy12 * (x31 - den * x23) + dx12 * (y31 - den * y23)
    scale2 = x1p * x1p + y1p * y1p + x3p * x3p + y3p * y3p
    return k31, dy12, dx12, den, dh, scale2


def total_with_reliability(beacons, angles,
                           max_scaled_inv_d: float = DEFAULT_MAX_SCALED_INV_D) -> TotalResult:
    """ToTal for one set of three bearings, with the reliability 1/D.

    beacons: (3, 2) map positions [m]; angles: (3,) bearings [rad], counter-clockwise from the
    robot heading (any range: only differences and α1 are used). max_scaled_inv_d: the pose is
    declared undetermined when |1/D|·(|B1−B2|² + |B3−B2|²) exceeds it (dimensionless).

    Raises UndeterminedPoseError (a ValueError) when the robot is on (or numerically at) the
    circle through the three beacons, and ValueError for malformed input.
    """
    b, a = _check_scalar_input(beacons, angles)
    (x1, y1), (x2, y2), (x3, y3) = b.tolist()
    a1, a2, a3 = a.tolist()
    bx1, by1, al1 = x1, y1, a1  # heading uses the caller's B1 (step 7), whatever the permutation

    s12, c12 = math.sin(a2 - a1), math.cos(a2 - a1)
    s23, c23 = math.sin(a3 - a2), math.cos(a3 - a2)
    if abs(s12) < _PERMUTE_SIN or abs(s23) < _PERMUTE_SIN:
        s31 = math.sin(a1 - a3)
        k = min(range(3), key=lambda i: abs((s12, s23, s31)[i]))
        # rotate (1, 2, 3) so that the degenerate pair k becomes the (3, 1) pair
        pts = ((x1, y1, a1), (x2, y2, a2), (x3, y3, a3))
        (x1, y1, a1), (x2, y2, a2), (x3, y3, a3) = (pts[(k + 1) % 3], pts[(k + 2) % 3],
                                                    pts[k % 3])
        s12, c12 = math.sin(a2 - a1), math.cos(a2 - a1)
        s23, c23 = math.sin(a3 - a2), math.cos(a3 - a2)
        if s12 == 0.0 or s23 == 0.0:
            raise UndeterminedPoseError(
                'ToTal: pose undetermined: two bearing differences are 0 or π '
                '(robot at a beacon or collinear with all three beacons)')

    k31, dy12, dx12, den, dh, scale2 = _total_core(x1, y1, x2, y2, x3, y3, c12, s12, c23, s23)
    if dh == 0.0 or not math.isfinite(dh) or abs(den) * scale2 > max_scaled_inv_d * abs(dh):
        raise UndeterminedPoseError(
            'ToTal: pose undetermined: the robot is on (or too close to) the circle through the '
            f'three beacons (|1/D|·L² = {abs(den) * scale2 / abs(dh) if dh else math.inf:.3g} '
            f'> {max_scaled_inv_d:.3g})')
    # step 6: position
    f = k31 / dh
    xr = x2 + f * dy12
    yr = y2 + f * dx12
    # step 7: heading from B1
    theta = _wrap(math.atan2(by1 - yr, bx1 - xr) - al1)
    return TotalResult(xr, yr, theta, den / dh)


def total(beacons, angles) -> tuple[float, float, float]:
    """ToTal: robot pose (x [m], y [m], θ [rad]) from three beacons and their bearings.

    beacons: (3, 2) map positions [m]; angles: (3,) bearings [rad] counter-clockwise from the
    robot heading. Raises UndeterminedPoseError (ValueError) when the robot is on the circle
    through the three beacons. See total_with_reliability for 1/D.
    """
    r = total_with_reliability(beacons, angles)
    return r.x, r.y, r.theta


def total_batch(beacons, angles,
                max_scaled_inv_d: float = DEFAULT_MAX_SCALED_INV_D) -> TotalBatchResult:
    """Vectorised ToTal over N rows.

    beacons: (N, 3, 2) per-row beacon positions, or (3, 2) shared by all rows [m];
    angles: (N, 3) bearings [rad], counter-clockwise from the robot heading.
    Returns a TotalBatchResult; rows where the pose is undetermined (or input non-finite) have
    valid False and NaN outputs. Same arithmetic as total_with_reliability.
    """
    a = np.asarray(angles, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f'angles must have shape (N, 3) [rad], got {a.shape}')
    n = a.shape[0]
    b = np.asarray(beacons, dtype=float)
    if b.shape == (3, 2):
        shared = True
    elif b.shape == (n, 3, 2):
        shared = False
    else:
        raise ValueError(f'beacons must have shape (3, 2) or ({n}, 3, 2) [m], got {b.shape}')

    a1, a2, a3 = a[:, 0], a[:, 1], a[:, 2]
    d12 = a2 - a1
    d23 = a3 - a2
    s12, c12 = np.sin(d12), np.cos(d12)
    s23, c23 = np.sin(d23), np.cos(d23)
    if shared:
        x1, y1 = b[0]
        x2, y2 = b[1]
        x3, y3 = b[2]
    else:
        x1, y1 = b[:, 0, 0], b[:, 0, 1]
        x2, y2 = b[:, 1, 0], b[:, 1, 1]
        x3, y3 = b[:, 2, 0], b[:, 2, 1]
    bx1, by1 = x1, y1

    bad = (np.abs(s12) < _PERMUTE_SIN) | (np.abs(s23) < _PERMUTE_SIN)
    idx = np.flatnonzero(bad)
    if idx.size:
        # per-row cyclic permutation of the rare near-degenerate rows (see module doc)
        s31 = np.sin(a1[idx] - a3[idx])
        k = np.argmin(np.abs(np.stack([s12[idx], s23[idx], s31], axis=1)), axis=1)
        order = (k[:, None] + 1 + np.arange(3)[None, :]) % 3  # (m, 3)
        bb = np.broadcast_to(b, (n, 3, 2))[idx] if shared else b[idx]
        pa = np.take_along_axis(a[idx], order, axis=1)
        pb = np.take_along_axis(bb, order[:, :, None], axis=1)
        x1, y1, x2, y2, x3, y3 = (np.array(np.broadcast_to(v, (n,)), dtype=float)
                                  for v in (x1, y1, x2, y2, x3, y3))
        x1[idx], y1[idx] = pb[:, 0, 0], pb[:, 0, 1]
        x2[idx], y2[idx] = pb[:, 1, 0], pb[:, 1, 1]
        x3[idx], y3[idx] = pb[:, 2, 0], pb[:, 2, 1]
        q12 = pa[:, 1] - pa[:, 0]
        q23 = pa[:, 2] - pa[:, 1]
        s12, c12, s23, c23 = s12.copy(), c12.copy(), s23.copy(), c23.copy()
        s12[idx], c12[idx] = np.sin(q12), np.cos(q12)
        s23[idx], c23[idx] = np.sin(q23), np.cos(q23)

    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        k31, dy12, dx12, den, dh, scale2 = _total_core(x1, y1, x2, y2, x3, y3, c12, s12, c23,
                                                       s23)
        # step 6
        f = k31 / dh
        xr = x2 + f * dy12
        yr = y2 + f * dx12
        # step 7
        theta = np.arctan2(by1 - yr, bx1 - xr) - a1
        theta = np.pi - np.remainder(np.pi - theta, 2.0 * np.pi)  # wrap to (−π, π]
        inv_d = den / dh
        valid = (np.abs(den) * scale2 <= max_scaled_inv_d * np.abs(dh)) & (dh != 0.0)
        valid &= np.isfinite(xr) & np.isfinite(yr) & np.isfinite(theta)
    if not valid.all():
        inv = ~valid
        xr = np.where(inv, np.nan, xr)
        yr = np.where(inv, np.nan, yr)
        theta = np.where(inv, np.nan, theta)
        inv_d = np.where(inv, np.nan, inv_d)
    return TotalBatchResult(np.asarray(xr, dtype=float), np.asarray(yr, dtype=float),
                            np.asarray(theta, dtype=float), np.asarray(inv_d, dtype=float), valid)
