"""Fisher information of the measurements, and the Cramér–Rao bound of a pose (no ROS).

The best any unbiased estimator can do from a set of measurements is the inverse of their Fisher
information J (the Cramér–Rao bound). For Gaussian measurements z = h(x) + n, n ~ N(0, R), it is
J = Hᵀ R⁻¹ H with H = ∂h/∂x, here for the pose x = (x, y, θ) of base_link in map. The same
measurement models as the filter (``bearing_ls.bearing_model``) are used, so the bound speaks about the
estimator we run.

One revolution of BeAMS bearings alone determines (x, y, θ) only with three beacons off the circle
through them (and the turret): the information matrix becomes singular on that circle (the
ToTal triangulation's 1/D = 0), which is what :func:`position_std` reports as ``inf``.
"""

from __future__ import annotations

import math

import numpy as np

from .bearing_ls import bearing_model

__all__ = ['bearing_information', 'position_std', 'heading_std', 'WEAK_REVOLUTION_STD_M']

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
