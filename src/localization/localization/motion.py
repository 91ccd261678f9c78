"""The differential-drive odometry increment model (the pose algebra: ``interfaces_py.planar``).

Poses are (x [m], y [m], θ [rad]). The odometry of a differential-drive base is reported as
poses in the `odom` frame; the filter consumes the body-frame increment between two of them
(dx, dy, dθ), which is independent of the odom→map offset and so can be applied to the map pose:
pose_map(t2) = pose_map(t1) ⊕ (pose_odom(t1) ⊖⁻¹ pose_odom(t2)).

Noise model (probabilistic-robotics "alpha" parameters, Thrun et al. 2005 §5.4, as used by
nav2/AMCL and robot_localization users): the variance of an increment grows with the translation
|Δs| and the rotation |Δθ| it contains:

    σ²_θ    = α1·|Δθ| + α2·|Δs|        (rotation error from rotation, from translation)
    σ²_long = α3·|Δs| + α4·|Δθ|        (along-track error from translation, from rotation)
    σ²_lat  = α5·|Δs|                  (cross-track slip)

plus a time floor q·Δt (robot_localization-style process noise) so a standing robot's covariance
still grows slowly. Deviation from Thrun's form: Thrun uses squared increments (α·Δ²) per odometry
message; because this filter predicts to every bearing instant (dozens of times per second) a
squared form would make the accumulated noise depend on the measurement rate. Variances linear in
the motion (a random walk per metre / per radian, units m²/m, rad²/rad, rad²/m, m²/rad) sum to
the same total however the motion is split. The along/cross-track covariance is rotated to the
direction of the increment (a reversing robot has the same covariance as a forward one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['OdometryNoise']

@dataclass(frozen=True)
class OdometryNoise:
    """Motion-proportional noise of a body-frame odometry increment (see the module doc).

    alpha1 [rad²/rad]: heading variance per radian turned; alpha2 [rad²/m]: heading variance per
    metre driven; alpha3 [m²/m]: along-track variance per metre; alpha4 [m²/rad]: along-track
    variance per radian; alpha5 [m²/m]: cross-track (slip) variance per metre;
    q_xy [m²/s], q_theta [rad²/s]: time floor (per second, also when standing still)."""

    alpha1: float = 1e-4
    alpha2: float = 1e-5
    alpha3: float = 1e-5
    alpha4: float = 1e-6
    alpha5: float = 1e-6
    q_xy: float = 1e-8
    q_theta: float = 1e-8

    def __post_init__(self) -> None:
        for name in ('alpha1', 'alpha2', 'alpha3', 'alpha4', 'alpha5', 'q_xy', 'q_theta'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'OdometryNoise.{name} must be finite and >= 0, got {v!r}')

    @classmethod
    def from_wheel_odometry(cls, linear_std_per_m: float, angular_std_per_rad: float,
                            angular_std_per_m: float, wheel_radius_error: float = 0.0,
                            slip_probability: float = 0.0, *, margin: float = 1.5,
                            q_xy: float = 1e-8, q_theta: float = 1e-8) -> 'OdometryNoise':
        """The filter's increment noise for wheel odometry described as random walks (std after
        1 m / 1 rad, a scenario's ``noise.odometry``), times ``margin`` (>= 1: the filter should
        not be more confident than the odometry it models).

        A systematic wheel-radius error ε scales every increment by 1 + ε: its error grows with
        the distance, not its square root, so it is no random walk. Between two absolute fixes it
        accumulates coherently; it is folded in as the variance it reaches over 1 m / 1 rad
        (ε² per metre, per radian), a conservative bound for fixes that come every few cm.
        ``slip_probability`` has no Gaussian equivalent (a slip loses half a step): it is left
        to the Mahalanobis gate and the kidnap detector. alpha4 (along-track per radian) and
        alpha5 (cross-track per metre) have no scenario key and keep small floors."""
        if not (math.isfinite(margin) and margin >= 1.0):
            raise ValueError(f'margin must be >= 1, got {margin!r}')
        eps2 = float(wheel_radius_error) ** 2
        return cls(alpha1=margin * (angular_std_per_rad ** 2 + eps2),
                   alpha2=margin * angular_std_per_m ** 2,
                   alpha3=margin * (linear_std_per_m ** 2 + eps2),
                   alpha4=1e-6, alpha5=margin * 1e-6, q_xy=q_xy, q_theta=q_theta)

    def _components(self, inc, dt: float) -> tuple[float, float, float, float, float]:
        dx, dy, dth = float(inc[0]), float(inc[1]), float(inc[2])
        ds = math.hypot(dx, dy)
        rot = abs(dth)
        dt = max(float(dt), 0.0)
        v_long = self.alpha3 * ds + self.alpha4 * rot + self.q_xy * dt
        v_lat = self.alpha5 * ds + self.q_xy * dt
        v_th = self.alpha1 * rot + self.alpha2 * ds + self.q_theta * dt
        if ds > 0.0:
            c, s = dx / ds, dy / ds  # direction of the increment in the body frame
        else:
            c, s = 1.0, 0.0
        return c, s, v_long, v_lat, v_th

    def increment_covariance(self, inc, dt: float = 0.0) -> np.ndarray:
        """(3, 3) covariance [m², rad²] of the body-frame increment inc = (dx, dy, dθ) that
        took dt [s]."""
        c, s, v_long, v_lat, v_th = self._components(inc, dt)
        cxx = c * c * v_long + s * s * v_lat
        cyy = s * s * v_long + c * c * v_lat
        cxy = c * s * (v_long - v_lat)
        return np.array([[cxx, cxy, 0.0], [cxy, cyy, 0.0], [0.0, 0.0, v_th]])

    def sample(self, inc, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Draw a noisy version of inc from this model (for simulation and tests)."""
        c, s, v_long, v_lat, v_th = self._components(inc, dt)
        n_long, n_lat, n_th = rng.standard_normal(3) * np.sqrt([v_long, v_lat, v_th])
        return np.asarray(inc, dtype=float) + np.array([c * n_long - s * n_lat,
                                                        s * n_long + c * n_lat, n_th])
