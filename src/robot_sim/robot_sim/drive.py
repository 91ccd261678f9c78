"""Differential-drive ground truth along a waypoint trajectory, and noisy wheel odometry.

Pure Python/numpy (no ROS): the node in ``robot_sim_node`` only publishes what this computes. A real
robot's base driver replaces the whole package by publishing ``odom`` itself.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from interfaces_py.planar import wrap_angle




@dataclass
class State:
    x: float
    y: float
    yaw: float
    v: float = 0.0      # forward speed, m/s
    w: float = 0.0      # yaw rate, rad/s


class PurePursuit:
    """Follows a polyline at constant speed; the curvature toward a look-ahead point on the path
    (pure pursuit, omega = 2 v sin(alpha) / L) rounds the corners like a real base would."""

    def __init__(self, waypoints, speed_mps: float, loop: bool = True,
                 lookahead_m: float = 0.2, max_yaw_rate_rps: float = 2.0) -> None:
        self.points = np.asarray(waypoints, dtype=float)
        if loop:
            self.points = np.vstack([self.points, self.points[:1]])
        self.speed = speed_mps
        self.loop = loop
        self.lookahead = lookahead_m
        self.max_yaw_rate = max_yaw_rate_rps
        seg = np.diff(self.points, axis=0)
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length = float(self.cum[-1])
        # the same as lists and contiguous columns (point_at / _project run every control step)
        self._cum_list, self._seg_list = self.cum.tolist(), self.seg_len.tolist()
        self._pts_list = self.points.tolist()
        self._px = np.ascontiguousarray(self.points[:, 0])
        self._py = np.ascontiguousarray(self.points[:, 1])
        self.progress = 0.0        # arc length of the closest path point reached so far
        self.finished = False

    def point_at(self, s: float) -> np.ndarray:
        return np.array(self._point_at(s))

    def _point_at(self, s: float) -> tuple[float, float]:
        """:meth:`point_at` as floats."""
        if self.loop:
            s = s % self.length
        s = min(max(s, 0.0), self.length)
        cum, seg = self._cum_list, self._seg_list
        i = min(bisect.bisect_right(cum, s) - 1, len(seg) - 1)
        u = (s - cum[i]) / seg[i] if seg[i] > 0 else 0.0
        (ax, ay), (bx, by) = self._pts_list[i], self._pts_list[i + 1]
        return ax + u * (bx - ax), ay + u * (by - ay)

    def points_at(self, s: np.ndarray) -> np.ndarray:
        """(N, 2) path points at arc lengths ``s`` (vectorised :meth:`point_at`)."""
        s = np.asarray(s, dtype=float)
        s = s % self.length if self.loop else np.clip(s, 0.0, self.length)
        return np.column_stack([np.interp(s, self.cum, self.points[:, 0]),
                                np.interp(s, self.cum, self.points[:, 1])])

    # Where the closest path point is searched, around the progress so far [m].
    _SEARCH = np.linspace(-0.1, 0.5, 61)

    def _project(self, x: float, y: float) -> float:
        """Arc length of the closest point of the path near the current progress."""
        k = self._closest_on_one_segment(x, y)
        if k is not None:
            return max(self.progress + self._search_list[k], self.progress)
        s = self.progress + self._SEARCH
        sm = s % self.length if self.loop else np.clip(s, 0.0, self.length)   # = points_at(s)
        dx = np.interp(sm, self.cum, self._px) - x
        dy = np.interp(sm, self.cum, self._py) - y
        return max(float(s[int(np.argmin(dx * dx + dy * dy))]), self.progress)

    _search_list = _SEARCH.tolist()

    def _closest_on_one_segment(self, x: float, y: float) -> int | None:
        """The index :meth:`_project`'s argmin finds, when every searched point lies on one
        segment of the path (None otherwise): there the squared distance is a convex quadratic
        of the arc length, whose smallest sample is next to its minimum; the samples around it
        are computed as np.interp and the argmin compute them (same formula, same order)."""
        if not self.loop:
            return None
        p, L, S = self.progress, self.length, self._search_list
        first, last = (p + S[0]) % L, (p + S[-1]) % L
        cum = self._cum_list
        j = bisect.bisect_right(cum, first) - 1
        if not (last > first and 0 <= j < len(cum) - 1 and last < cum[j + 1]):
            return None                                   # wraps or crosses a vertex
        c0, c1 = cum[j], cum[j + 1]
        (ax, ay), (bx, by) = self._pts_list[j], self._pts_list[j + 1]
        gx, gy = (bx - ax) / (c1 - c0), (by - ay) / (c1 - c0)      # np.interp's slopes
        gg = gx * gx + gy * gy
        if not (gg > 0.0 and math.isfinite(gg)):
            return None
        s_min = c0 + ((x - ax) * gx + (y - ay) * gy) / gg          # the continuous minimum
        n = len(S)
        k0 = int(min(max((s_min - first) / (S[1] - S[0]), -1.0), n)) - 1

        def dist2(k: int) -> float:
            sm = (p + S[k]) % L
            px = ax if sm == c0 else gx * (sm - c0) + ax
            py = ay if sm == c0 else gy * (sm - c0) + ay
            dx, dy = px - x, py - y
            return dx * dx + dy * dy

        best_k, best_d = None, math.inf
        for k in range(max(k0 - 1, 0), min(k0 + 4, n)):
            d = dist2(k)
            if d < best_d:                                # the first of equal ones, as argmin
                best_k, best_d = k, d
        return best_k

    def command(self, st: State) -> tuple[float, float]:
        """(v, omega) toward the look-ahead point."""
        self.progress = self._project(st.x, st.y)
        if not self.loop and self.progress >= self.length - 1e-3:
            self.finished = True
            return 0.0, 0.0
        target = self._point_at(self.progress + self.lookahead)
        alpha = wrap_angle(math.atan2(target[1] - st.y, target[0] - st.x) - st.yaw)
        if abs(alpha) > math.pi / 2:       # facing away: turn in place first
            return 0.0, math.copysign(self.max_yaw_rate, alpha)
        v = self.speed
        w = 2.0 * v * math.sin(alpha) / self.lookahead
        w = max(-self.max_yaw_rate, min(self.max_yaw_rate, w))
        return v, w


def integrate(st: State, v: float, w: float, dt: float) -> State:
    """Exact differential-drive motion over dt at constant (v, omega) (arc of a circle)."""
    if abs(w) < 1e-9:
        x = st.x + v * dt * math.cos(st.yaw)
        y = st.y + v * dt * math.sin(st.yaw)
    else:
        r = v / w
        x = st.x + r * (math.sin(st.yaw + w * dt) - math.sin(st.yaw))
        y = st.y - r * (math.cos(st.yaw + w * dt) - math.cos(st.yaw))
    return State(x, y, wrap_angle(st.yaw + w * dt), v, w)


@dataclass(frozen=True)
class WheelOdometryErrors:
    """Motion-proportional errors of the simulated wheel odometry: what the world does to it.
    (The localization's model of them is ``localization.motion.OdometryNoise``, built from these
    figures by ``OdometryNoise.from_wheel_odometry``.)

    Random parts grow like a random walk: after travelling 1 m the position error has a standard
    deviation of ``linear_std_per_m`` (variance proportional to the distance); the same for heading
    with ``angular_std_per_rad`` per radian turned and ``angular_std_per_m`` per metre travelled.
    ``wheel_radius_error`` is systematic (a 2 % error scales every increment by 1.02);
    ``slip_probability`` is the chance per update that the wheels slip and half the step is lost.
    """

    linear_std_per_m: float = 0.01
    angular_std_per_rad: float = 0.02
    angular_std_per_m: float = 0.005
    wheel_radius_error: float = 0.0
    slip_probability: float = 0.0


class WheelOdometry:
    """Integrates noisy body-frame increments into the ``odom`` frame (starts at the origin)."""

    def __init__(self, noise: WheelOdometryErrors, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng
        self.x = self.y = self.yaw = 0.0
        self.last_ds = self.last_dyaw = 0.0
        self.slips = 0

    def step(self, ds: float, dyaw: float) -> tuple[float, float]:
        """Apply a true increment (distance ds, rotation dyaw); return the measured one."""
        n = self.noise
        scale = 1.0 + n.wheel_radius_error
        ds_m = ds * scale + self.rng.normal(0.0, n.linear_std_per_m * math.sqrt(abs(ds)))
        dyaw_std = math.sqrt(n.angular_std_per_rad ** 2 * abs(dyaw)
                             + n.angular_std_per_m ** 2 * abs(ds))
        dyaw_m = dyaw * scale + self.rng.normal(0.0, dyaw_std)
        if n.slip_probability > 0 and self.rng.random() < n.slip_probability:
            ds_m *= 0.5
            self.slips += 1
        # Midpoint integration of the measured increment.
        mid = self.yaw + 0.5 * dyaw_m
        self.x += ds_m * math.cos(mid)
        self.y += ds_m * math.sin(mid)
        self.yaw = wrap_angle(self.yaw + dyaw_m)
        self.last_ds, self.last_dyaw = ds_m, dyaw_m
        return ds_m, dyaw_m


class SimulatedBase:
    """A differential-drive base following its trajectory: the true state and the wheel
    odometry after each control period. The robot_sim node and the offline pipeline step it."""

    def __init__(self, waypoints, speed_mps: float, loop: bool, max_yaw_rate_rps: float,
                 initial_pose: tuple[float, float, float], noise: WheelOdometryErrors,
                 rng: np.random.Generator) -> None:
        self.follower = PurePursuit(waypoints, speed_mps, loop, max_yaw_rate_rps=max_yaw_rate_rps)
        self.state = State(*initial_pose)
        self.odometry = WheelOdometry(noise, rng)

    def step(self, dt: float) -> tuple[float, float]:
        """Advance by dt [s]: the commanded (v [m/s], ω [rad/s]) it drove with."""
        v, w = self.follower.command(self.state)
        self.state = integrate(self.state, v, w, dt)
        self.odometry.step(v * dt, w * dt)
        return v, w

    def teleport(self, x: float, y: float, yaw: float) -> None:
        """Move the true robot (a kidnapping); the odometry does not see it."""
        self.state = State(x, y, yaw)
