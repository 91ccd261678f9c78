"""The wheel-odometry pose history of the fusion core: poses in `odom` by time, queried anywhere.

Why it exists: every absolute measurement is fused at its own instant, and a late one is fused
after a rewind (measurement_log), so the filter needs the odometry pose at arbitrary past instants,
not only the newest one. The prediction between two instants uses the body-frame increment of the
odometry poses there, u = ⊖o(t₁) ⊕ o(t₂) (interfaces_py.planar.relative) — the odometry motion
model of Thrun, Burgard & Fox, Probabilistic Robotics (2005), §5.4, whose noise is
motion.OdometryNoise — so any odometry rate works.

What it holds: the samples (t, (x, y, θ)) in strictly increasing time (the caller enforces the
order and the clock-jump rule), in the one pose history (interfaces_py.pose_history), θ wrapped
(the SE(2) algebra of the core works on wrapped poses). A query between samples interpolates
along the short arc; before the first sample it returns the first; past the last it
extrapolates at the constant velocity of the last two samples for at most
``max_extrapolation_s`` and says so (exact=False), which is how the core marks a measurement
provisional — this policy is what the subclass adds. Pruning keeps it bounded: the core says
from when on it may still be asked.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from interfaces_py.planar import compose, relative
from interfaces_py.pose_history import PoseHistory

__all__ = ['OdometryBuffer', 'OdometrySample']


@dataclass(frozen=True)
class OdometrySample:
    """One stored odometry pose: t [s], pose (x [m], y [m], θ [rad]) of base_link in `odom`
    (a copy: changing it changes nothing stored)."""

    t: float
    pose: np.ndarray


class OdometryBuffer(PoseHistory):
    """Odometry poses by time: the pose history held before its first sample and extrapolated
    at bounded constant velocity after its newest."""

    def __init__(self, max_extrapolation_s: float) -> None:
        """max_extrapolation_s [s]: how far past the last sample at() extrapolates at most."""
        super().__init__(None, angle=2, wrapped=True)
        self.max_extrapolation_s = max_extrapolation_s

    def at(self, t: float) -> tuple[np.ndarray, bool]:
        """Odometry pose at t: interpolated (exact=True), or extrapolated past the last sample
        at constant velocity for at most max_extrapolation_s (exact=False). Empty: zeros, False."""
        p, exact = self.at_floats(t)
        return np.array(p), exact

    def at_floats(self, t: float) -> tuple[tuple[float, float, float], bool]:
        """:meth:`at` as three floats (the filter's replay asks it at every measurement)."""
        ts = self._t
        if not ts:
            return (0.0, 0.0, 0.0), False
        if t <= ts[0]:
            return self._rows[0], True
        if t <= ts[-1]:
            return PoseHistory.at(self, t), True
        return tuple(self._extrapolated(t).tolist()), False

    def _extrapolated(self, t: float) -> np.ndarray:
        ts = self._t
        last = np.array(self._rows[-1])
        if len(ts) < 2:
            return last
        dt_ext = min(t - ts[-1], self.max_extrapolation_s)
        vel = relative(np.array(self._rows[-2]), last) / (ts[-1] - ts[-2])
        return compose(last, vel * dt_ext)

    def covers(self, t_from: float, t_to: float) -> bool:
        """True when at() is backed by samples over [t_from, t_to]: no earlier than the first
        sample and no later than the last plus the extrapolation limit."""
        return bool(self._t) and t_from >= self._t[0] \
            and t_to <= self._t[-1] + self.max_extrapolation_s

    def velocity(self, window_s: float) -> np.ndarray:
        """Body-frame velocity (vx [m/s], vy [m/s], ω [rad/s]) at the newest sample, from the
        motion over the last window_s [s] (expressed at the mid-heading of the chord); zeros
        with fewer than two samples."""
        ts = self._t
        if len(ts) < 2:
            return np.zeros(3)
        t1 = ts[-1]
        i = max(0, min(bisect.bisect_right(ts, t1 - window_s) - 1, len(ts) - 2))
        dt = t1 - ts[i]
        rel = relative(np.array(self._rows[i]), np.array(self._rows[-1]))
        h = -0.5 * float(rel[2])
        c, s = math.cos(h), math.sin(h)
        return np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]]) / dt

    def samples(self) -> tuple[OdometrySample, ...]:
        """The stored samples, oldest first (copies)."""
        return tuple(OdometrySample(t, np.array(p)) for t, p in zip(self._t, self._rows))
