"""Time-indexed poses: where the robot (or a point on it) was at t, from timestamped samples.

Why one class: the turret simulator (ground truth, at arrays of times and with the rate for its
Newton search), the receivers (the emitter's position over a time slot) and the fusion core
(odometry poses at every measurement's instant) all store samples by time and interpolate them;
only what they do past the samples differs. So the storage (strictly increasing time), the
lookup (bisection), the interpolation and the pruning are here, once, and each extrapolation
policy is a small subclass that says so:

- :class:`PoseHistory` itself: ``at`` gives None outside the samples; ``state`` and
  ``evaluate`` continue the end segments in a straight line (``beams_sensor.turret.Trajectory``);
- :class:`TwistPoseHistory`: the first sample held before, the newest sample's body twist
  integrated along its arc after (ground truth that carries its velocity);
- ``localization.odometry_buffer.OdometryBuffer``: held before, constant velocity for a bounded
  time after, flagged as extrapolated.

Samples are rows of floats: (x, y, θ) for a planar pose, or any fixed width (the receivers store
the emitter's (x, y, z)); at most one column (``angle``) is an angle. Between samples
t₀ < t < t₁ the interpolation is linear with the angle along the short arc; at a sample's time
it is the sample itself. The angle is kept in one of two representations, chosen once:

- continuous (default): each sample's angle is unwrapped against the previous one on add, every
  column is interpolated as ``np.interp`` does, v₀ + (v₁ − v₀)/(t₁ − t₀) · (t − t₀) — the
  vectorised path is ``np.interp`` itself — and angles come out continuous;
- ``wrapped=True``: the angle is stored as given and interpolated as
  wrap(θ₀ + u · wrap(θ₁ − θ₀)), the other columns as v₀ + u (v₁ − v₀), u = (t − t₀)/(t₁ − t₀),
  and comes out in (−π, π] (the SE(2) algebra of ``interfaces_py.planar`` works on these).

Both are the same interpolation; they round differently, and both roundings are kept because
the simulation and the filter are checked bit for bit: the turret's ground truth always used
``np.interp``, the odometry the short-arc formula, and moving either changes ``beams-sim``
(the odometry's in the last digits of every figure; the truth's by moving a window by an ulp,
which moves a capture chunk's end and with it the turret's random stream). Scalar and vectorised
queries of one history do the same arithmetic. Pruning (``max_age_s`` on every add, or
``prune``) keeps the last sample before the horizon, so a query at the horizon still
interpolates.
"""

from __future__ import annotations

import bisect
import math
from typing import Sequence

import numpy as np

__all__ = ['PoseHistory', 'TwistPoseHistory', 'twist_arc']

_TWO_PI = 2.0 * math.pi
_PI = math.pi


class PoseHistory:
    """Rows of floats by strictly increasing time [s], with lookup, interpolation and pruning."""

    def __init__(self, max_age_s: float | None = None, *, angle: int | None = 2,
                 wrapped: bool = False) -> None:
        """max_age_s [s]: on every add, forget what is older than the newest sample minus this
        (None: only ``prune`` forgets). angle: index of the angular column (None: no angle).
        wrapped: keep the angle as given and interpolate it wrapped (see the module doc)."""
        if max_age_s is not None and not max_age_s > 0:
            raise ValueError(f'max_age_s must be > 0, got {max_age_s}')
        self.max_age_s = None if max_age_s is None else float(max_age_s)
        self.angle = angle
        self.wrapped = bool(wrapped)
        self._t: list[float] = []
        self._rows: list[tuple[float, ...]] = []
        self._columns: tuple | None = None  # times (n,), columns (width, n): built when asked
        self.last_time = -math.inf
        """Time of the newest sample [s] (−inf when empty); read it, do not set it (a plain
        attribute: the callers' order checks cost one read)."""

    # ------------------------------------------------------------------ storage
    def __len__(self) -> int:
        return len(self._t)

    @property
    def first_time(self) -> float:
        """Time of the oldest sample [s] (IndexError when empty)."""
        return self._t[0]

    def add(self, t: float, row: Sequence[float]) -> bool:
        """Store a sample; False (nothing stored) when t is not after the newest one.
        ValueError when t or a value is not finite, or the row's width changed."""
        row = tuple(map(float, row))
        if not (math.isfinite(t) and all(map(math.isfinite, row))):
            raise ValueError('pose sample must be finite')
        if t <= self.last_time:
            return False
        rows = self._rows
        if rows:
            if len(row) != len(rows[-1]):
                raise ValueError(f'pose sample: {len(row)} values, the history holds '
                                 f'{len(rows[-1])}')
            k = self.angle
            if k is not None and not self.wrapped:   # unwrap against the previous sample
                prev = rows[-1][k]
                row = row[:k] + (prev + ((row[k] - prev + _PI) % _TWO_PI - _PI),) + row[k + 1:]
        t = float(t)
        self._t.append(t)
        rows.append(row)
        self.last_time = t
        self._columns = None
        if self.max_age_s is not None:
            self.prune(t - self.max_age_s)
        return True

    def prune(self, keep_from: float) -> None:
        """Forget the samples older than keep_from [s], keeping the last one before it (so a
        query at keep_from still interpolates)."""
        i = bisect.bisect_left(self._t, keep_from) - 1
        if i > 0:
            del self._t[:i]
            del self._rows[:i]
            self._columns = None

    def times(self) -> list[float]:
        """The sample times [s], oldest first (a copy)."""
        return list(self._t)

    def samples(self) -> list[tuple[float, tuple[float, ...]]]:
        """The samples (t, row), oldest first."""
        return list(zip(self._t, self._rows))

    def between(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """(times (k,), rows (k, width)) of the samples strictly inside (t0, t1)."""
        i, j = bisect.bisect_right(self._t, t0), bisect.bisect_left(self._t, t1)
        width = len(self._rows[0]) if self._rows else 0
        if j <= i:
            return np.zeros(0), np.zeros((0, width))
        return np.array(self._t[i:j]), np.array(self._rows[i:j])

    # ------------------------------------------------------------------ queries
    def at(self, t: float) -> tuple[float, ...] | None:
        """The row at t: a sample's own at its time, interpolated between samples; None before
        the first sample or after the newest."""
        ts = self._t
        if not ts or t < ts[0] or t > ts[-1]:
            return None
        i = bisect.bisect_left(ts, t)
        if ts[i] == t:
            return self._rows[i]
        return self._segment(t, i - 1)[:len(self._rows[i])]

    def state(self, t: float) -> tuple[float, ...]:
        """The row at t followed by its rate d row/dt, one flat tuple: as ``at`` between the
        samples, with the rate of the segment t lies on (at a sample: the segment that starts
        there; at the newest: the last one); outside, the end segment continued in a straight
        line; one sample: it, at rate zero. ValueError when empty."""
        ts = self._t
        n = len(ts)
        if n < 2:
            if not n:
                raise ValueError('pose history is empty')
            r = self._rows[0]
            return r + (0.0,) * len(r)
        j = bisect.bisect_right(ts, t) - 1
        if j > n - 2:
            j = n - 2
        elif j < 0:
            j = 0
        out = self._segment(t, j)
        if t == ts[j]:                             # at a sample: the sample itself
            return self._rows[j] + out[len(self._rows[j]):]
        if t == ts[-1]:
            return self._rows[-1] + out[len(self._rows[-1]):]
        return out

    def evaluate(self, t) -> np.ndarray:
        """``state``'s rows at the times t (any shape), as an array t.shape + (width,) (the same
        arithmetic; continuous angles: vectorised by ``np.interp``). ValueError when empty."""
        t = np.asarray(t, dtype=float)
        if not self._t:
            raise ValueError('pose history is empty')
        width = len(self._rows[0])
        if self.wrapped or len(self._t) < 2:
            flat = [self.state(v)[:width] for v in t.reshape(-1).tolist()]
            return np.array(flat, dtype=float).reshape(t.shape + (width,))
        cols = self.interpolate_columns(t)
        ts = self._t
        for end, j in ((t < ts[0], 0), (t > ts[-1], len(ts) - 2)):
            if end.any():       # outside: the end segment continued, as _segment does it
                te = t[end]
                r0, r1 = self._rows[j], self._rows[j + 1]
                for c, a, b in zip(cols, r0, r1):
                    c[end] = (b - a) / (ts[j + 1] - ts[j]) * (te - ts[j]) + a
        return np.stack(cols, axis=-1)

    def interpolate_columns(self, t: np.ndarray) -> list[np.ndarray]:
        """Each column at the times t (an array) by ``np.interp``: the continuous
        representation's interpolation, the end samples held outside."""
        if self._columns is None:   # contiguous columns: np.interp would copy strided ones
            self._columns = (np.array(self._t), np.array(self._rows, dtype=float).T.copy())
        ts, cols = self._columns
        return [np.interp(t, ts, c) for c in cols]

    # ------------------------------------------------------------------ internals
    def _segment(self, t: float, j: int) -> tuple[float, ...]:
        """Row and rate (one flat tuple) at t on the segment from sample j to j + 1 (t may lie
        beyond it: the straight line continued)."""
        t0 = self._t[j]
        dt = self._t[j + 1] - t0
        r0, r1 = self._rows[j], self._rows[j + 1]
        k = self.angle
        if k == 2 and len(r0) == 3:     # (x, y, θ), unrolled: asked per bearing, per Newton step
            x0, y0, a0 = r0
            x1, y1, a1 = r1
            if not self.wrapped:                   # np.interp's arithmetic
                rx, ry, ra = (x1 - x0) / dt, (y1 - y0) / dt, (a1 - a0) / dt
                u = t - t0
                return rx * u + x0, ry * u + y0, ra * u + a0, rx, ry, ra
            u = (t - t0) / dt
            dx, dy = x1 - x0, y1 - y0
            da = _PI - (_PI - (a1 - a0)) % _TWO_PI
            return (x0 + u * dx, y0 + u * dy, _PI - (_PI - (a0 + u * da)) % _TWO_PI,
                    dx / dt, dy / dt, da / dt)
        if not self.wrapped:
            rate = tuple((b - a) / dt for a, b in zip(r0, r1))
            u = t - t0
            return (*(s * u + a for s, a in zip(rate, r0)), *rate)
        u = (t - t0) / dt
        d = [b - a for a, b in zip(r0, r1)]
        row = [a + u * e for a, e in zip(r0, d)]
        if k is not None:                          # the short arc, wrapped to (−π, π]
            d[k] = _PI - (_PI - d[k]) % _TWO_PI
            row[k] = _PI - (_PI - (r0[k] + u * d[k])) % _TWO_PI
        return (*row, *(e / dt for e in d))


def twist_arc(th1: float, wz: float, dt, m=math):
    """Heading and the arc factors (sx, cx) of a constant body twist after ``dt`` [s] from heading
    ``th1``: the exact integration (an arc; a straight line when wz ~ 0). ``m``: ``math`` for one
    time, ``numpy`` for an array of them (the same arithmetic). A body velocity (vx, vy) then
    moves the pose by (vx sx − vy cx, vx cx + vy sx)."""
    th = th1 + wz * dt
    if abs(wz) > 1e-9:
        return th, (m.sin(th) - math.sin(th1)) / wz, (math.cos(th1) - m.cos(th)) / wz
    return th, dt * math.cos(th1), dt * math.sin(th1)


class TwistPoseHistory(PoseHistory):
    """Planar poses (x, y, θ continuous) with the body twist of the newest sample: a pose
    function of time built from ground-truth odometry as it arrives.

    Before the first sample: that sample's pose (at rate zero). After the newest: its body twist
    (vx, vy [m/s], wz [rad/s]) integrated along the arc, so a revolution that ends after the
    latest message is still simulated with the robot moving. Called with an array of times it
    gives (x, y, θ) arrays; ``state`` adds the velocity (dx/dt, dy/dt, dθ/dt)."""

    def __init__(self, max_age_s: float | None = 2.0) -> None:
        super().__init__(max_age_s, angle=2)
        self.twist = (0.0, 0.0, 0.0)
        """Body twist (vx, vy, wz) of the newest sample."""

    def add(self, t: float, pose: Sequence[float],
            twist: Sequence[float] = (0.0, 0.0, 0.0)) -> bool:
        """Store a pose and its body twist; False (nothing stored) when t is not after the newest
        sample. ValueError when a value is not finite."""
        twist = tuple(map(float, twist))
        if not all(map(math.isfinite, twist)):
            raise ValueError('pose sample must be finite')
        if not super().add(t, pose):
            return False
        self.twist = twist
        return True

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._t:
            raise ValueError('pose history is empty')
        t = np.asarray(t, dtype=float)
        x, y, yaw = self.interpolate_columns(t)    # the first sample held before it
        t1 = self._t[-1]
        late = t > t1
        if late.any():
            x1, y1, th1 = self._rows[-1]
            vx, vy, wz = self.twist
            th, sx, cx = twist_arc(th1, wz, t[late] - t1, np)
            # the body velocity rotated by the heading along the arc
            x[late] = x1 + vx * sx - vy * cx
            y[late] = y1 + vx * cx + vy * sx
            yaw[late] = th
        return x, y, yaw

    def motion_bound(self, t0: float, t1: float) -> tuple[float, float]:
        """(speed [m/s], |yaw rate| [rad/s]): the largest the pose function reaches over
        [t0, t1] (its segments between samples, the twist after the newest; still before the
        first), e.g. to bound how far the robot gets within that span (the turret's window
        search, beams_sensor.turret._screened_crossings)."""
        rows, times = self._rows, self._t
        if not rows:
            raise ValueError('pose history is empty')
        v = w = 0.0
        if t1 > times[-1]:
            vx, vy, wz = self.twist
            v, w = math.hypot(vx, vy), abs(wz)
        i = max(bisect.bisect_right(times, t0) - 1, 0)
        j = min(bisect.bisect_left(times, t1), len(rows) - 1)
        for k in range(i, j):
            a, b = rows[k], rows[k + 1]
            dt = times[k + 1] - times[k]
            v = max(v, math.hypot(b[0] - a[0], b[1] - a[1]) / dt)
            w = max(w, abs(b[2] - a[2]) / dt)
        return v, w

    def state(self, t: float) -> tuple[float, float, float, float, float, float]:
        """(x, y, θ, dx/dt, dy/dt, dθ/dt) at one time t [s]: the pose as ``self(t)`` gives it
        (same arithmetic) and the velocity it moves with there."""
        ts = self._t
        if not ts:
            raise ValueError('pose history is empty')
        t1 = ts[-1]
        if t > t1:
            x1, y1, th1 = self._rows[-1]
            vx, vy, wz = self.twist
            th, sx, cx = twist_arc(th1, wz, t - t1)
            c, s = math.cos(th), math.sin(th)
            return (x1 + vx * sx - vy * cx, y1 + vx * cx + vy * sx, th,
                    vx * c - vy * s, vx * s + vy * c, wz)
        if t <= ts[0]:
            return (*self._rows[0], 0.0, 0.0, 0.0)
        # PoseHistory.state's segment arithmetic (continuous θ: np.interp's) inlined: the
        # turret's window search asks this for every grid count and Newton step
        j = bisect.bisect_right(ts, t) - 1
        if j > len(ts) - 2:
            j = len(ts) - 2
        (x0, y0, a0), (x1, y1, a1) = self._rows[j], self._rows[j + 1]
        t0 = ts[j]
        dt = ts[j + 1] - t0
        rx, ry, ra = (x1 - x0) / dt, (y1 - y0) / dt, (a1 - a0) / dt
        if t == t0:                                # at a sample: the sample itself
            return x0, y0, a0, rx, ry, ra
        if t == t1:
            return x1, y1, a1, rx, ry, ra
        u = t - t0
        return rx * u + x0, ry * u + y0, ra * u + a0, rx, ry, ra
