"""ToTal three-object triangulation (Pierlot & Van Droogenbroeck, IEEE T-RO 30(3), 2014).

The BeAMS paper (Pierlot & Van Droogenbroeck, "BeAMS: a Beacon based Angle Measurement Sensor
for mobile robot positioning", Sec. I) cites its triangulation as [34] (the EUROBOT 2011 "power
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

from interfaces_py.planar import wrap_angle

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

_TWO_PI = 2.0 * math.pi
# Rows per block of total_batch: ~25 live (m,) temporaries of 32 KiB stay in a 1-2 MiB L2;
# measured 1024-32768 on this machine, 4096 the fastest.
_BLOCK = 4096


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


def _total_core(x1, y1, x2, y2, x3, y3, t12, t23):
    """Steps 1-5 of ToTal, the same arithmetic for floats (scalar path) and numpy arrays (batch).

    t12, t23: the cotangents cot(α2 − α1), cot(α3 − α2), both paths as cos/sin (1/tan would save
    the batch ~20 % but move ill-conditioned rows by up to 1e-11: not the same numbers).

    Returns (k31, dy12, dx12, den, dh, L²): step 6 is x_R = x2 + k31·dy12/dh, y_R = y2 +
    k31·dx12/dh; den is T31's denominator (T31 is kept as the ratio num/den, which handles a
    bearing difference of 0 or π between B3 and B1 without a division), dh = D·den (so 1/D =
    den/dh), and L² = |B1−B2|² + |B3−B2|² for the reliability test.
    """
    # step 1: B2 at the origin
    x1p, y1p = x1 - x2, y1 - y2
    x3p, y3p = x3 - x2, y3 - y2
    # step 2: T31 = num/den kept as a ratio (homogeneous form, see module doc)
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
    return TotalResult(*_total_scalar(*b.ravel().tolist(), *a.tolist(), max_scaled_inv_d))


def _total_scalar(x1: float, y1: float, x2: float, y2: float, x3: float, y3: float, a1: float,
                  a2: float, a3: float,
                  max_scaled_inv_d: float = DEFAULT_MAX_SCALED_INV_D
                  ) -> tuple[float, float, float, float]:
    """total_with_reliability on floats without the input checks: (x, y, θ, 1/D), or
    UndeterminedPoseError. For callers that loop over a few triples (bearing_ls)."""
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

    k31, dy12, dx12, den, dh, scale2 = _total_core(x1, y1, x2, y2, x3, y3, c12 / s12,
                                                   c23 / s23)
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
    theta = wrap_angle(math.atan2(by1 - yr, bx1 - xr) - al1)
    return xr, yr, theta, den / dh


def total(beacons, angles) -> tuple[float, float, float]:
    """ToTal: robot pose (x [m], y [m], θ [rad]) from three beacons and their bearings.

    beacons: (3, 2) map positions [m]; angles: (3,) bearings [rad] counter-clockwise from the
    robot heading. Raises UndeterminedPoseError (ValueError) when the robot is on the circle
    through the three beacons. See total_with_reliability for 1/D.
    """
    r = total_with_reliability(beacons, angles)
    return r.x, r.y, r.theta


def _block(x1, y1, x2, y2, x3, y3, t12, t23, hx, hy, a1, max_scaled_inv_d: float,
           out: np.ndarray, valid: np.ndarray) -> None:
    """Steps 1-7 on one block of rows, written into out (4, m) = x, y, θ, 1/D and valid (m,).

    x*, y*: beacon coordinates, floats (shared) or (m,) arrays; t12, t23: (m,) cotangents; hx,
    hy, a1: B1 and α1 of the caller's order (step 7, whatever the permutation)."""
    k31, dy12, dx12, den, dh, scale2 = _total_core(x1, y1, x2, y2, x3, y3, t12, t23)
    xr, yr, th, inv_d = out
    # step 6
    f = np.divide(k31, dh, out=k31)
    np.multiply(f, dy12, out=xr)
    xr += x2
    np.multiply(f, dx12, out=yr)
    yr += y2
    # step 7, wrapped to (−π, π] as π − ((π − θ) mod 2π); fmod plus a sign fix-up is numpy's
    # remainder bit for bit (npy_divmod) at a quarter of its cost
    np.arctan2(np.subtract(hy, yr), np.subtract(hx, xr), out=th)
    np.subtract(th, a1, out=th)
    np.subtract(math.pi, th, out=th)
    np.fmod(th, _TWO_PI, out=th)
    np.add(th, _TWO_PI, out=th, where=th < 0.0)
    np.subtract(math.pi, th, out=th)
    np.divide(den, dh, out=inv_d)
    np.less_equal(np.abs(den) * scale2, max_scaled_inv_d * np.abs(dh), out=valid)
    valid &= dh != 0.0
    valid &= np.isfinite(xr)
    valid &= np.isfinite(yr)
    valid &= np.isfinite(th)


def total_batch(beacons, angles,
                max_scaled_inv_d: float = DEFAULT_MAX_SCALED_INV_D) -> TotalBatchResult:
    """Vectorised ToTal over N rows.

    beacons: (N, 3, 2) per-row beacon positions, or (3, 2) shared by all rows [m];
    angles: (N, 3) bearings [rad], counter-clockwise from the robot heading.
    Returns a TotalBatchResult; rows where the pose is undetermined (or input non-finite) have
    valid False and NaN outputs. Same arithmetic as total_with_reliability.

    Rows are processed in blocks of _BLOCK: a block's temporaries stay in the L2 cache and
    numpy reuses their memory, where whole-array temporaries of a large N each cost a fresh
    mmap, its page faults and a pass through main memory (N = 1e6: 5 → 9 M rows/s here).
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
    out = np.empty((4, n))
    valid = np.empty(n, dtype=bool)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        for s in range(0, n, _BLOCK):
            e = min(s + _BLOCK, n)
            ab = a[s:e]
            bb = b if shared else b[s:e]
            _batch_rows(bb, shared, ab, max_scaled_inv_d, out[:, s:e], valid[s:e])
    if not valid.all():
        out[:, ~valid] = np.nan
    return TotalBatchResult(out[0], out[1], out[2], out[3], valid)


def _cot(d: np.ndarray) -> np.ndarray:
    return np.cos(d) / np.sin(d)


def _batch_rows(b: np.ndarray, shared: bool, a: np.ndarray, max_scaled_inv_d: float,
                out: np.ndarray, valid: np.ndarray) -> None:
    """total_batch on one block: b (3, 2) shared or (m, 3, 2); a (m, 3)."""
    if shared:
        (x1, y1), (x2, y2), (x3, y3) = b.tolist()
    else:  # one transposing copy: the ~30 operations below then run on contiguous rows
        x1, y1, x2, y2, x3, y3 = np.ascontiguousarray(b.reshape(-1, 6).T)
    a1, a2, a3 = a[:, 0], a[:, 1], a[:, 2]
    d12 = a2 - a1
    d23 = a3 - a2
    s12 = np.sin(d12)
    s23 = np.sin(d23)
    bad = np.abs(s12) < _PERMUTE_SIN
    bad |= np.abs(s23) < _PERMUTE_SIN
    idx = np.flatnonzero(bad)
    if idx.size:
        sins = np.abs(np.stack([s12[idx], s23[idx], np.sin(a1[idx] - a3[idx])], axis=1))
    t12 = np.cos(d12, out=d12)
    t12 /= s12
    t23 = np.cos(d23, out=d23)
    t23 /= s23
    _block(x1, y1, x2, y2, x3, y3, t12, t23, x1, y1, a1, max_scaled_inv_d, out, valid)
    if idx.size:
        # the rare near-degenerate rows again, cyclically permuted row by row (see module doc)
        k = np.argmin(sins, axis=1)
        order = (k[:, None] + 1 + np.arange(3)[None, :]) % 3  # (m, 3)
        bi = np.broadcast_to(b, (a.shape[0], 3, 2))[idx] if shared else b[idx]
        pa = np.take_along_axis(a[idx], order, axis=1)
        pb = np.take_along_axis(bi, order[:, :, None], axis=1)
        o = np.empty((4, idx.size))
        v = np.empty(idx.size, dtype=bool)
        _block(pb[:, 0, 0], pb[:, 0, 1], pb[:, 1, 0], pb[:, 1, 1], pb[:, 2, 0], pb[:, 2, 1],
               _cot(pa[:, 1] - pa[:, 0]), _cot(pa[:, 2] - pa[:, 1]),
               bi[:, 0, 0], bi[:, 0, 1], a1[idx], max_scaled_inv_d, o, v)
        out[:, idx] = o
        valid[idx] = v
