"""Planar (SE(2)) geometry shared by every package: angle wrap, pose composition, the
sensor-offset transform (no ROS).

Poses are (x [m], y [m], θ [rad]), angles counter-clockwise (REP-103). One convention for every
angle this project wraps: (−π, π]. The single-pose paths work on Python floats (the filter calls
them for every bearing; 3-element numpy ufuncs cost ~5× more); arrays (N, 3) broadcast.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['wrap_angle', 'mount_point', 'compose', 'inverse', 'relative', 'relative_floats',
           'compose_jacobians']

_TWO_PI = 2.0 * math.pi


def wrap_angle(a):
    """Wrap angle(s) [rad] to (−π, π] (scalar or numpy array)."""
    if isinstance(a, np.ndarray):
        return np.pi - np.remainder(np.pi - a, _TWO_PI)
    return math.pi - (math.pi - float(a)) % _TWO_PI


def mount_point(x, y, th, ox, oy):
    """Where a point mounted at (ox, oy) on base_link is, for base_link at (x, y, θ):
    (x, y) + R(θ)·(ox, oy) — the position part of pose ⊕ mount, e.g. the turret centre or the
    IR emitter in map — and its derivative with respect to θ, R'(θ)·(ox, oy) (with respect to x
    and y it is the identity). Returns (px, py, dpx/dθ, dpy/dθ).

    Floats for a scalar θ (math.cos/sin: the filter calls it per bearing); numpy arrays
    broadcast, θ as an array taking numpy's cos/sin."""
    if isinstance(th, np.ndarray):
        c, s = np.cos(th), np.sin(th)
    else:
        c, s = math.cos(th), math.sin(th)
    return x + c * ox - s * oy, y + s * ox + c * oy, -s * ox - c * oy, c * ox - s * oy


def compose(pose, inc) -> np.ndarray:
    """pose ⊕ inc: apply a body-frame increment (dx, dy, dθ) to a pose (x, y, θ).

    Both may be (3,) or (N, 3) (broadcast). Returns the new pose(s), θ wrapped to (−π, π]."""
    p = np.asarray(pose, dtype=float)
    d = np.asarray(inc, dtype=float)
    if p.shape == d.shape == (3,):  # one pose: floats, ~5x faster than 3-element ufuncs
        x, y, th = p.tolist()
        dx, dy, dth = d.tolist()
        px, py, _, _ = mount_point(x, y, th, dx, dy)
        return np.array([px, py, math.pi - (math.pi - (th + dth)) % _TWO_PI])
    x, y, _, _ = mount_point(p[..., 0], p[..., 1], p[..., 2], d[..., 0], d[..., 1])
    th = wrap_angle(np.asarray(p[..., 2] + d[..., 2]))
    return np.stack([x, y, th], axis=-1)


def inverse(pose) -> np.ndarray:
    """⊖pose: the inverse transform, so that compose(pose, inverse(pose)) = 0."""
    p = np.asarray(pose, dtype=float)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -(c * p[..., 0] + s * p[..., 1])
    y = -(-s * p[..., 0] + c * p[..., 1])
    return np.stack([x, y, wrap_angle(np.asarray(-p[..., 2]))], axis=-1)


def relative(pose_a, pose_b) -> np.ndarray:
    """Body-frame increment from pose_a to pose_b: ⊖pose_a ⊕ pose_b = (dx, dy, dθ).

    For two odometry poses this is the motion the base measured between them, expressed in the
    body frame at pose_a. Accepts (3,) or (N, 3) (broadcast)."""
    a = np.asarray(pose_a, dtype=float)
    b = np.asarray(pose_b, dtype=float)
    if a.shape == b.shape == (3,):  # one pair: floats (the filter's predict, every bearing)
        return np.array(relative_floats(a.tolist(), b.tolist()))
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    ex = b[..., 0] - a[..., 0]
    ey = b[..., 1] - a[..., 1]
    return np.stack([c * ex + s * ey, -s * ex + c * ey,
                     wrap_angle(np.asarray(b[..., 2] - a[..., 2]))], axis=-1)


def relative_floats(pose_a, pose_b) -> tuple[float, float, float]:
    """:func:`relative` of one pair of poses given as three floats each, as a tuple."""
    ax, ay, ath = pose_a
    bx, by, bth = pose_b
    c, s = math.cos(ath), math.sin(ath)
    ex, ey = bx - ax, by - ay
    return (c * ex + s * ey, -s * ex + c * ey, math.pi - (math.pi - (bth - ath)) % _TWO_PI)


def compose_jacobians(pose, inc) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of compose(pose, inc) w.r.t. pose (F) and w.r.t. inc (G), each (3, 3)."""
    th = float(pose[2])
    dx, dy = float(inc[0]), float(inc[1])
    _, _, f02, f12 = mount_point(0.0, 0.0, th, dx, dy)
    c, s = math.cos(th), math.sin(th)
    F = np.array([[1.0, 0.0, f02],
                  [0.0, 1.0, f12],
                  [0.0, 0.0, 1.0]])
    G = np.array([[c, -s, 0.0],
                  [s, c, 0.0],
                  [0.0, 0.0, 1.0]])
    return F, G
