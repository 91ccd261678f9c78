"""Whether the fusion core has a pose, and how it gets one: (re)initialisation and kidnap detection.

Why it exists: an EKF linearises about its estimate (Thrun, Burgard & Fox, Probabilistic Robotics
(2005), §3.3), so it must start near the truth and cannot recover by itself once the estimate is
far off — a kidnapped robot (ibid. Ch. 7) makes every measurement fail the gate. The filter is
therefore started, and restarted, from stand-alone fixes (fixes.py) that need no prior.

What it holds (the state machine behind FusionCore.status):
- initialised / lost / the time and kind of the last reset;
- the revolution fix last computed: a good one (≥ 3 beacons, residual test passed, standard
  deviations within fix_max_position_std / fix_max_heading_std) initialises the filter, and
  re-initialises it after a kidnap if it is at most fix_max_age_s old;
- the recent good TDOA fixes while there is no pose: TDOA gives the emitter position but no
  heading, so two fixes the robot has driven ≥ tdoa_init_min_travel between are paired — the
  rotation map←odom is the angle between the emitter's displacement in map and in odom;
- the kidnap rule: over kidnap_window_s, at least kidnap_min_rejections gated absolute
  measurements that are at least kidnap_reject_fraction of those tried → 'lost'.
The core applies the reset itself (filter, measurement log); this module decides.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from interfaces_py.planar import compose, mount_point, relative, wrap_angle

from .ekf import chi2_threshold
from .fixes import Fix
from .fusion_config import FusionConfig

__all__ = ['Initialisation']


class Initialisation:
    """Initialisation state, the fixes that can (re)initialise, and the kidnap rule."""

    def __init__(self, config: FusionConfig) -> None:
        self.config = config
        self.initialised = False
        self.lost = False
        self.reset_t = -math.inf
        self.reinitialised = False  # a re-initialisation (not the first one) happened
        self.last_bearing_fix: Fix | None = None
        self.last_fix_confirmed = False    # the last revolution fix may (re)initialise
        # good TDOA fixes while a pose is needed: (t, emitter xy, its cov (2, 2), odometry pose,
        # emitter in odom), oldest first, at most tdoa_init_max_age_s behind the newest
        self._tdoa_fixes: deque = deque()

    @property
    def needs_fix(self) -> bool:
        """True while uninitialised or lost: a good fix would (re)initialise the filter."""
        return not self.initialised or self.lost

    def fix_ok(self, fix: Fix) -> bool:
        """Good enough to initialise from: good (fixes.Fix.good) and precise enough (position,
        and for a revolution fix heading, standard deviation within the configured bounds)."""
        c = self.config
        if not fix.good:
            return False
        if fix.kind == 'bearings':
            return (math.sqrt(max(fix.cov[0, 0] + fix.cov[1, 1], 0.0)) <= c.fix_max_position_std
                    and math.sqrt(max(fix.cov[2, 2], 0.0)) <= c.fix_max_heading_std)
        return math.sqrt(max(fix.cov[0, 0] + fix.cov[1, 1], 0.0)) <= c.fix_max_position_std

    def confirm(self, fix: Fix, previous: Fix | None, odom_at) -> bool:
        """May this revolution fix (re)initialise? A fix with redundant bearings (dof > 0)
        passed its residual test. One of exactly three bearings (dof = 0) cannot be checked by
        itself, and near the circle through its beacons its linearised covariance is far too
        small (seen: 16 cm off with 3 cm claimed): it must agree with the previous revolution's
        good fix moved by the odometry between them, χ² at fix_probability with the sum of the
        two covariances. ``odom_at(t)``: the odometry pose at t. Remembered for the kidnap
        recovery (``recovery_fix``)."""
        ok = self.fix_ok(fix)
        if ok and fix.dof == 0:
            c = self.config
            ok = (previous is not None and previous.kind == 'bearings' and self.fix_ok(previous)
                  and 0.0 < fix.t - previous.t <= c.fix_max_age_s)
            if ok:
                moved = compose(previous.pose, relative(odom_at(previous.t), odom_at(fix.t)))
                d = fix.pose - moved
                d[2] = wrap_angle(float(d[2]))
                S = np.asarray(fix.cov) + np.asarray(previous.cov)
                try:
                    d2 = float(d @ np.linalg.solve(S, d))
                except np.linalg.LinAlgError:
                    d2 = math.inf
                ok = d2 <= chi2_threshold(c.fix_probability, 3)
        self.last_fix_confirmed = ok
        return ok

    def add_tdoa_fix(self, fix: Fix, odom_pose: np.ndarray) -> None:
        """Keep a good TDOA fix (pose needed) with the odometry pose at its instant."""
        ox, oy, _ = self.config.emitter_offset
        em_odom = compose(odom_pose, np.array([ox, oy, 0.0]))[:2]  # emitter in odom at t
        self._tdoa_fixes.append((fix.t, fix.emitter_xy, fix.cov[:2, :2], odom_pose, em_odom))
        oldest = fix.t - self.config.tdoa_init_max_age_s
        while self._tdoa_fixes and self._tdoa_fixes[0][0] < oldest:
            self._tdoa_fixes.popleft()

    def tdoa_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Pose (x, y, θ) and covariance from the newest TDOA fix and an older one the robot
        drove away from: θ = θ_odom + φ, φ the angle from the emitter's displacement in odom to
        that in map; var θ from the fixes' covariance across the displacement. None while no
        pair qualifies, or when the two displacements disagree in length."""
        if len(self._tdoa_fixes) < 2:
            return None
        c = self.config
        t2, e2, C2, od2, em_odom2 = self._tdoa_fixes[-1]
        ox, oy, _ = c.emitter_offset
        older = list(self._tdoa_fixes)[:-1]
        travel = np.hypot(*(em_odom2[None, :] - np.array([f[4] for f in older])).T)
        far = np.flatnonzero(travel >= c.tdoa_init_min_travel)
        if far.size:
            t1, e1, C1, od1, em_odom1 = older[int(far[-1])]  # the newest one far enough away
            do = em_odom2 - em_odom1
            dm = e2 - e1
            dist = float(np.hypot(*do))
            sig = math.sqrt(float(np.trace(C1 + C2)))
            if abs(float(np.hypot(*dm)) - dist) > 3.0 * sig + 0.05 * dist:
                return None  # map and odom displacements disagree: wait for better fixes
            phi = math.atan2(dm[1], dm[0]) - math.atan2(do[1], do[0])
            th = wrap_angle(float(od2[2]) + phi)
            xy = e2 - np.array(mount_point(0.0, 0.0, th, ox, oy)[:2])   # base_link under it
            u_perp = np.array([-dm[1], dm[0]]) / max(float(np.hypot(*dm)), 1e-12)
            var_th = float(u_perp @ (C1 + C2) @ u_perp) / dist ** 2
            P = np.zeros((3, 3))
            P[:2, :2] = C2
            P[2, 2] = var_th
            return np.array([xy[0], xy[1], th]), P * c.init_cov_inflation
        return None

    def kidnapped(self, n_accepted: int, n_gated: int) -> bool:
        """The kidnap rule over the recent window's accepted / gated absolute measurements."""
        c = self.config
        return n_gated >= c.kidnap_min_rejections and \
            n_gated >= c.kidnap_reject_fraction * (n_gated + n_accepted)

    def lose(self) -> None:
        """A kidnap was detected: 'lost' until a fix re-initialises."""
        self.lost = True
        self._tdoa_fixes.clear()

    def recovery_fix(self, t_now: float) -> Fix | None:
        """The last revolution fix if it may re-initialise now: confirmed (``confirm``) and at
        most fix_max_age_s older than t_now [s]."""
        fix = self.last_bearing_fix
        if fix is not None and self.last_fix_confirmed \
                and fix.t >= t_now - self.config.fix_max_age_s:
            return fix
        return None

    def reset(self, t: float, reason: str) -> str:
        """Record a (re)initialisation at t [s] ('bearings', 'tdoa', 'kidnap', 'initialpose');
        returns the event it counts as: 'initialisations' or 'reinitialisations'."""
        was_initialised = self.initialised
        self.initialised = True
        self.lost = False
        self.reset_t = t
        self._tdoa_fixes.clear()
        if was_initialised or reason == 'initialpose':
            self.reinitialised = True
            return 'reinitialisations'
        return 'initialisations'
