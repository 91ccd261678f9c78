"""FusionCore: the whole localization filter logic, without ROS — the facade over its parts.

The localization node is a thin adapter around one FusionCore: it converts messages to the plain
arguments below (seconds, metres, radians, numpy arrays) and publishes what FusionCore returns.

FusionCore composes, and is the only user of, one module per concept:
- odometry_buffer.OdometryBuffer: the odometry pose history (interpolation, extrapolation, pruning);
- measurement_log.MeasurementLog: the time-ordered log of absolute measurements, rewind/replay,
  finalisation of what leaves the rewind window;
- initialisation.Initialisation: initialised / lost, which fix may (re)initialise, the kidnap rule;
- fixes: the stand-alone revolution and TDOA fixes (Fix);
- ekf.PoseEKF: predict / update / gate (Thrun et al., Probabilistic Robotics, Table 3.3);
- fusion_config.FusionConfig: the parameters.
What stays here: the input checks, the collection of a revolution's bearings for its fix, the
filter step that the log replays (predict with odometry, update, counts), the status and the
outputs.

Inputs (all times in seconds on one clock, e.g. header.stamp of the messages):
- add_odometry(t, x, y, yaw): wheel-odometry poses in `odom` (nav_msgs/Odometry). Kept in a
  bounded history; the filter is predicted with the body-frame increment between the odometry
  poses interpolated at the two instants (planar.relative), so any odometry rate works.
- set_beacon_map({id: (x, y)}): BeAMS beacon positions in `map` (/beams/beacons).
- add_bearings(t0, times, beacon_ids, bearings, variances): bearings of one turret revolution,
  all of it or the part just decoded (/beams/bearings: header.stamp = t0 the revolution's start,
  per-point `time`); EACH bearing is fused at its own instant t0 + time, at once (the turret
  sweeps for ~100 ms while the robot moves, BeAMS paper Sec. IV); the revolution's fix is computed
  once it is complete.
- add_range_differences(t, receivers_xyz, ref_xyz, rd, variances, reference_variance): one IR-LPS
  DPOA batch (/irlps/dpoa), fused jointly with the full covariance
  Q = diag(variances) + reference_variance·11ᵀ (common reference receiver).
- set_pose(t, x, y, yaw, cov): /initialpose.

Outputs: pose(t=None) -> (t, state, cov) or None; map_to_odom(); velocity(); status;
counters()/diagnostics(); read-only views of the internals for checks and tests: history() (the
logged measurements with their state), odometry_pose(t), odometry_span, odometry_history(); the
per-sensor fixes returned by add_bearings (.fix, ToTal / bearing LS on the revolution, motion-
compensated, for /beams/triangulated_pose) and add_range_differences (.fix, TDOA Gauss–Newton, for
/irlps/position); also callable alone as triangulate_revolution() and solve_tdoa().

Filter mechanics
- Every absolute measurement becomes an entry in a time-ordered log that stores the filter state
  after it. A measurement older than the newest fused one is inserted in order: the filter rewinds
  to the state stored just before it and replays the later entries (bounded history: entries
  older than history_s behind the newest are finalised; a measurement older than that is rejected
  and counted as 'too_old'). In-order and out-of-order arrival therefore give the same estimate.
- A measurement newer than the latest odometry is fused at once with odometry extrapolated at
  constant velocity (at most max_extrapolation_s) and marked provisional; when odometry covering it
  arrives the filter replays from the first provisional entry, so the result is again the same as
  if the odometry had been there first (low latency without losing exactness).
- Initialisation: from the first good revolution fix (≥ 3 known beacons, bearing LS started from
  ToTal, quality thresholds), or from two TDOA fixes the robot has driven ≥ tdoa_init_min_travel
  between (the heading is the angle between the emitter's displacement in map and in odom), or
  from set_pose. TDOA alone gives no heading, hence the two-fix rule.
- Kidnap detection: when, over kidnap_window_s, at least kidnap_min_rejections absolute
  measurements were gated out and they are at least kidnap_reject_fraction of those tried, the
  robot is 'lost'; the filter re-initialises from the next good revolution fix (or TDOA pair).
- Status: 'uninitialised', 'tracking', 'reinitialised' (for reinitialised_status_s after a
  kidnap recovery or set_pose), 'lost' (kidnap detected, waiting for a fix), 'dead_reckoning' (no
  absolute measurement accepted for more than dead_reckoning_timeout_s: the covariance grows with
  the odometry noise model, which diagnostics report).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np

from interfaces_py.checks import MAX_COORDINATE_M, MAX_VARIANCE, MIN_VARIANCE
from interfaces_py.planar import compose, inverse, relative_floats, wrap_angle

from .ekf import PoseEKF, predict_floats
from .fixes import Fix, revolution_fix, tdoa_fix, tdoa_fix_at_base
from .fusion_config import FusionConfig
from .initialisation import Initialisation
from .measurement_log import BEARING, RANGE_DIFFERENCE, Entry, HistoryEntry, MeasurementLog
from .odometry_buffer import OdometryBuffer, OdometrySample

__all__ = ['FusionConfig', 'Fix', 'BearingsResult', 'RangeDifferencesResult', 'FusionCore',
           'HistoryEntry', 'OdometrySample', 'STATUSES']

STATUSES = ('uninitialised', 'tracking', 'reinitialised', 'lost', 'dead_reckoning')

# Numeric domain of the inputs (the contract's, interfaces_py.checks): beyond it a value is no
# measurement, and the squares and products the filter takes of it could overflow. Times are
# message stamps (int32 seconds); measurements outside these bounds are counted 'invalid'.
MAX_TIME_S = 2.0 ** 32


def _float_list(a) -> list[float]:
    """A 1-D sequence of numbers as a list of Python floats (a list without numpy)."""
    if type(a) is list:
        return [float(x) for x in a]
    return np.asarray(a, dtype=float).reshape(-1).tolist()


def _in_domain(*values) -> bool:
    return all(math.isfinite(v) and abs(v) <= MAX_COORDINATE_M for v in values)


@dataclass(frozen=True)
class BearingsResult:
    """Outcome of add_bearings: per-bearing outcome at the time of the call ('accepted', 'gated',
    'unknown_beacon', 'too_old', 'uninitialised', 'used_for_init', 'invalid'; a later replay may
    change 'accepted'/'gated', see counters()), and the revolution fix (None if < 3 usable)."""

    outcomes: tuple[str, ...]
    fix: Fix | None

    @property
    def accepted(self) -> int:
        return sum(o == 'accepted' for o in self.outcomes)


@dataclass(frozen=True)
class RangeDifferencesResult:
    """Outcome of add_range_differences: outcome (see BearingsResult), d2 (Mahalanobis distance²,
    NaN if not gated), fix (TDOA fix or None)."""

    outcome: str
    d2: float
    fix: Fix | None


class FusionCore:
    """EKF fusion of wheel odometry, BeAMS bearings and IR-LPS range differences (see module doc).

    All public methods take seconds, metres and radians; angles are counter-clockwise (REP-103)."""

    def __init__(self, config: FusionConfig | None = None, **overrides) -> None:
        """config: a FusionConfig; or keyword overrides of its fields, e.g.
        FusionCore(turret_offset=(0.1, 0.0, 0.0), emitter_offset=(0.0, 0.0, 0.35))."""
        if config is None:
            config = FusionConfig(**overrides)
        elif overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        c = self.config
        self._ekf = PoseEKF(c.noise, c.gate_probability)
        self._beacons: dict[int, tuple[float, float]] = {}
        self._odom = OdometryBuffer(c.max_extrapolation_s)
        # odometry poses already interpolated, by time: exact ones only (at or before the newest
        # sample: a later sample does not change them; a prune that removes samples clears it)
        self._odom_poses: dict[float, tuple[tuple, bool]] = {}
        self._log = MeasurementLog(c.max_history)
        self._init = Initialisation(c)
        self._latest_t = -math.inf
        self._counts: dict[str, dict[str, int]] = {}
        # the revolution being collected for its fix: (t0, [(t, id, bearing, variance), ...])
        self._revolution: tuple[float, list] | None = None
        self._events: dict[str, int] = {'rewinds': 0, 'odometry_replays': 0, 'kidnaps': 0,
                                        'reinitialisations': 0, 'initialisations': 0}
        # (sensor, t, d², dof) of every measurement fused or gated, for consistency checks
        self._innovations: deque = deque(maxlen=4096)

    # ================================================================ configuration / inputs
    def set_beacon_map(self, beacons: Mapping[int, Iterable[float]]) -> None:
        """Replace the beacon map: {beacon_id: (x [m], y [m])} in map."""
        m: dict[int, tuple[float, float]] = {}
        for k, v in beacons.items():
            xy = tuple(float(a) for a in v)[:2]
            if len(xy) != 2 or not _in_domain(*xy):
                raise ValueError(f'beacon map: beacon {k!r} needs finite (x, y) [m] within '
                                 f'±{MAX_COORDINATE_M:g}, got {v!r}')
            m[int(k)] = xy
        self._beacons = m

    @staticmethod
    def split_pair_variances(pair_variances) -> tuple[np.ndarray, float]:
        """Split the total variances of range differences (σ_i² + σ_ref², as one DPOA row
        carries) into the per-receiver parts and the shared reference part, assuming the
        reference (main) receiver, chosen for the best signal, is no noisier than any other:
        σ_ref² = min/2. Returns (variances (N,), reference_variance) for add_range_differences."""
        v = np.asarray(pair_variances, dtype=float).reshape(-1)
        ok = np.isfinite(v)
        if not ok.any() or np.any(v[ok] <= 0):
            raise ValueError('pair_variances must contain finite values > 0 [m²]')
        ref = 0.5 * float(np.min(v[ok]))
        return v - ref, ref

    @property
    def beacon_map(self) -> dict[int, tuple[float, float]]:
        """The current beacon map (a copy)."""
        return dict(self._beacons)

    def add_odometry(self, t: float, x: float, y: float, yaw: float) -> bool:
        """Add a wheel-odometry pose (odom frame) at time t [s]. Returns False (and counts
        'out_of_order' / 'invalid') if it was not used: odometry must arrive in time order."""
        t, x, y, yaw = float(t), float(x), float(y), float(yaw)
        if not (_in_domain(x, y) and math.isfinite(yaw) and abs(t) <= MAX_TIME_S):
            self._count('odometry', 'invalid')
            return False
        if t <= self._odom.last_time:  # (−inf before any odometry)
            if t < self._odom.last_time - 1.0:
                self._events['time_jumps'] = self._events.get('time_jumps', 0) + 1
                self.reset()
                return self.add_odometry(t, x, y, yaw)
            self._count('odometry', 'out_of_order')
            return False
        self._odom.add(t, (x, y, wrap_angle(yaw)))
        self._count('odometry', 'accepted')
        self._latest_t = max(self._latest_t, t)
        # provisional entries now (partly) covered by odometry: redo them with the real motion
        first = self._log.first_provisional()
        if first is not None and self._init.initialised:
            self._events['odometry_replays'] += 1
            self._replay_from(first)
        if self._init.initialised:
            self._prune_log()
        self._prune_odometry()
        return True

    def set_pose(self, t: float, x: float, y: float, yaw: float, cov) -> None:
        """Reset the filter to a pose (/initialpose): t [s], map pose, cov (3, 3) [m², rad²]
        (x, y, yaw block of the message covariance). A stamp t ≤ 0 (tools that leave it zero)
        or older than the history window is taken as the newest data time."""
        C = np.asarray(cov, dtype=float)
        if C.shape != (3, 3):
            raise ValueError(f'set_pose: cov must be (3, 3), got {C.shape}')
        p = np.array([float(x), float(y), float(yaw)])
        t = float(t)
        if not (_in_domain(p[0], p[1]) and math.isfinite(p[2]) and abs(t) <= MAX_TIME_S
                and np.all(np.isfinite(C)) and np.max(np.abs(C)) <= MAX_VARIANCE
                and np.linalg.eigvalsh(0.5 * (C + C.T))[0] >= MIN_VARIANCE):
            raise ValueError(f'set_pose: pose, stamp or covariance out of range ({p}, {t}, '
                             f'cov {C.tolist()})')
        if math.isfinite(self._latest_t) and (t <= 0.0 or
                                              t < self._latest_t - self.config.history_s):
            t = self._latest_t
        self._count('initialpose', 'accepted')
        self._reset(t, p, C, 'initialpose')

    def reset(self) -> None:
        """Forget everything but the configuration and the beacon map (back to 'uninitialised').
        Called automatically when the odometry time jumps back by more than 1 s (a restarted
        simulation or a looping bag)."""
        beacons = self._beacons
        counts = self._counts
        events = self._events
        self.__init__(self.config)
        self._beacons = beacons
        self._counts = counts
        self._events = events

    # Batches whose stamps differ by less than this are of the same revolution [s] (stamps go
    # through float seconds and integer nanoseconds: equal stamps may differ by ~1 µs).
    SAME_REVOLUTION_S = 0.01

    def add_bearings(self, t0: float, times, beacon_ids, bearings, variances,
                     compute_fix: bool = True,
                     revolution_complete: bool = False) -> BearingsResult:
        """Add BeAMS bearings of one turret revolution: the whole revolution, or the detections
        of it that are new (the turret publishes each one as soon as its window closes).

        t0 [s]: header stamp, the revolution's start; times (N,) [s] relative to t0 (bearing i
        was measured at t0 + times[i]); beacon_ids (N,) (−1 or unknown ids are not fused);
        bearings (N,) [rad] counter-clockwise from the turret x axis; variances (N,) [rad²].
        Every bearing is fused at its own instant, at once.

        The revolution's stand-alone fix (ToTal / bearing LS over all its bearings: the
        initialisation, the kidnap recovery and /beams/triangulated_pose) needs the whole
        revolution: the bearings are collected per t0 and the fix is computed when a batch of a
        newer revolution arrives, or at once with ``revolution_complete`` (the caller knows this
        batch ends it, e.g. it is a whole revolution). The returned ``.fix`` is that of the
        revolution completed by this call (None if none was). compute_fix: False skips the fix
        when the filter is tracking (it is always computed while uninitialised or lost)."""
        t0 = float(t0)
        # a revolution's part is a bearing or two: Python lists from here (lists of numbers as
        # the input rules pass them skip numpy; np.maximum's NaN-propagating floor written out)
        tm, z, v = (_float_list(a) for a in (times, bearings, variances))
        ids = beacon_ids if type(beacon_ids) is list else \
            np.asarray(beacon_ids).reshape(-1).tolist()
        n = len(z)
        if not (len(tm) == len(ids) == len(v) == n):
            raise ValueError(f'add_bearings: times ({len(tm)}), beacon_ids ({len(ids)}), '
                             f'bearings ({n}) and variances ({len(v)}) must all have shape (N,)')
        floor = self.config.bearing_variance_floor
        v = [x if not x < floor else floor for x in v]
        outcomes: list[str | None] = [None] * n
        usable = []
        beacons = self._beacons
        t0_ok = abs(t0) <= MAX_TIME_S
        for i in range(n):
            if not (t0_ok and abs(tm[i]) <= MAX_TIME_S and math.isfinite(z[i])
                    and MIN_VARIANCE <= v[i] <= MAX_VARIANCE):
                outcomes[i] = 'invalid'
            elif int(ids[i]) not in beacons:
                outcomes[i] = 'unknown_beacon'
            else:
                usable.append(i)
        for o in outcomes:
            if o is not None:
                self._count(BEARING, o)
        if usable:
            self._latest_t = max(self._latest_t, t0 + max(tm[i] for i in usable))
        fix = None
        rev = self._revolution
        if rev is not None and t0 > rev[0] + self.SAME_REVOLUTION_S:
            fix = self._close_revolution(compute_fix)       # a newer revolution began
        if usable and (self._revolution is None
                       or t0 >= self._revolution[0] - self.SAME_REVOLUTION_S):
            if self._revolution is None:
                self._revolution = (t0, [])
            self._revolution[1].extend((t0 + tm[i], int(ids[i]), z[i], v[i]) for i in usable)
        if revolution_complete and self._init.needs_fix \
                and self._revolution is not None:
            inits = self._events['initialisations'] + self._events['reinitialisations']
            fix = self._close_revolution(compute_fix)
            if self._events['initialisations'] + self._events['reinitialisations'] > inits:
                for i in usable:                  # this revolution (re)initialised the filter
                    outcomes[i] = 'used_for_init'
                    self._count(BEARING, 'used_for_init')
                return BearingsResult(tuple(outcomes), fix)
        if not self._init.initialised:
            for i in usable:
                outcomes[i] = 'uninitialised'
                self._count(BEARING, 'uninitialised')
            return BearingsResult(tuple(outcomes), fix)
        entries = [self._log.new_entry(t0 + tm[i], BEARING, (beacons[int(ids[i])], z[i], v[i]))
                   for i in usable]
        self._insert(entries)
        for i, e in zip(usable, entries):
            outcomes[i] = e.outcome
        self._after_measurements()
        if revolution_complete and self._revolution is not None:
            fix = self._close_revolution(compute_fix)
        return BearingsResult(tuple(outcomes), fix)

    def _close_revolution(self, compute_fix: bool) -> Fix | None:
        """The collected revolution is complete: its fix (≥ 3 bearings of beacons still in the
        map), and the (re)initialisation from it while uninitialised or lost."""
        _, rows = self._revolution
        self._revolution = None
        rows = [r for r in rows if r[1] in self._beacons]
        if len(rows) < 3 or not (compute_fix or self._init.needs_fix):
            return None
        t_abs, ids, z, v = (np.array(col) for col in zip(*rows))
        fix = self._revolution_fix(t_abs, ids, z, v)
        if fix is None:
            self._count('bearing_fix', 'failed')
            return None
        previous, self._init.last_bearing_fix = self._init.last_bearing_fix, fix
        self._count('bearing_fix', 'good' if self._init.fix_ok(fix) else 'poor')
        if self._init.confirm(fix, previous, self.odometry_pose) and self._init.needs_fix:
            self._reset(fix.t, fix.pose, fix.cov * self.config.init_cov_inflation, 'bearings')
        return fix

    def add_range_differences(self, t: float, receivers_xyz, ref_xyz, rd, variances,
                              reference_variance: float,
                              compute_fix: bool = True) -> RangeDifferencesResult:
        """Add one IR-LPS batch of range differences measured at t [s].

        receivers_xyz (N, 3) [m, map] (the non-reference receivers); ref_xyz (3,) the main
        (reference) receiver; rd (N,) [m] = |e − r_i| − |e − r_ref| (NaN = unusable);
        variances (N,) [m²]: the part of each difference's variance that is NOT shared
        (σ_i², receiver i's own range noise); reference_variance [m²]: σ_ref², the reference
        receiver's range noise, common to all differences. Covariance used:
        Q = diag(variances) + reference_variance·11ᵀ. compute_fix: also solve the TDOA fix."""
        t = float(t)
        ri = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
        r0 = np.asarray(ref_xyz, dtype=float).reshape(-1)
        d = np.asarray(rd, dtype=float).reshape(-1)
        v = np.asarray(variances, dtype=float).reshape(-1)
        n = d.shape[0]
        if ri.shape[0] != n or v.shape != (n,) or r0.shape != (3,):
            raise ValueError(f'add_range_differences: receivers_xyz {ri.shape}, rd {d.shape}, '
                             f'variances {v.shape} must agree (N, 3)/(N,)/(N,); ref_xyz (3,)')
        rv = float(reference_variance)
        # a batch is a few rows: the domain tests on Python floats
        vl = v.tolist()
        keep = [abs(di) <= 2 * MAX_COORDINATE_M and 0 <= vi <= MAX_VARIANCE
                and all(abs(c) <= MAX_COORDINATE_M for c in row)
                for di, vi, row in zip(d.tolist(), vl, ri.tolist())]
        if (not abs(t) <= MAX_TIME_S or not _in_domain(*r0) or not 0 <= rv <= MAX_VARIANCE
                or not any(keep)):
            self._count(RANGE_DIFFERENCE, 'invalid')
            return RangeDifferencesResult('invalid', math.nan, None)
        if not all(keep):
            k = np.array(keep, dtype=bool)
            ri, d, v = ri[k], d[k], v[k]
            vl = v.tolist()
        Q = np.diag(v) + rv
        # its inverse weighs the update: λmin(Q) ≥ MIN_VARIANCE. Q = diag(v) + rv·11ᵀ (rv ≥ 0)
        # has λmin ≥ min(v); with that far enough above the bound the eigenvalues (accurate to
        # ~n·ε·‖Q‖) cannot fall below it and are not computed.
        if not (min(vl) - MIN_VARIANCE > 1e-12 * (max(vl) + len(vl) * rv)) \
                and not np.min(np.linalg.eigvalsh(Q)) >= MIN_VARIANCE:
            self._count(RANGE_DIFFERENCE, 'invalid')
            return RangeDifferencesResult('invalid', math.nan, None)
        self._latest_t = max(self._latest_t, t)
        fix = self._tdoa_fix(t, ri, r0, d, Q) if compute_fix or self._init.needs_fix else None
        if fix is not None:
            self._count('tdoa_fix', 'good' if fix.good else 'poor')
        if self._init.needs_fix:
            if fix is not None and fix.good:
                init = self._init.tdoa_pose() if self._odom else None
                if init is not None:
                    self._reset(t, init[0], init[1], 'tdoa')
                    self._count(RANGE_DIFFERENCE, 'used_for_init')
                    return RangeDifferencesResult('used_for_init', math.nan,
                                                  self._tdoa_fix_output(fix))
            if not self._init.initialised:
                self._count(RANGE_DIFFERENCE, 'uninitialised')
                return RangeDifferencesResult('uninitialised', math.nan,
                                              self._tdoa_fix_output(fix) if fix else None)
        e = self._log.new_entry(t, RANGE_DIFFERENCE, (ri, r0, d, Q))
        self._insert([e])
        self._after_measurements()
        return RangeDifferencesResult(e.outcome or 'too_old', e.d2,
                                      self._tdoa_fix_output(fix) if fix else None)

    # ================================================================ outputs
    @property
    def initialised(self) -> bool:
        """True once the filter has a pose (fix, TDOA pair or set_pose)."""
        return self._init.initialised

    @property
    def status(self) -> str:
        """One of STATUSES (see module doc), evaluated at the newest data time."""
        if not self._init.initialised:
            return 'uninitialised'
        if self._init.lost:
            return 'lost'
        now = self._latest_t
        last = self._last_absolute_t()
        if now - last > self.config.dead_reckoning_timeout_s:
            return 'dead_reckoning'
        if self._init.reinitialised and \
                now - self._init.reset_t <= self.config.reinitialised_status_s:
            return 'reinitialised'
        return 'tracking'

    @property
    def latest_time(self) -> float:
        """Newest time [s] seen on any input (−inf before any)."""
        return self._latest_t

    def pose(self, t: float | None = None) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t, state (x, y, θ), cov (3, 3)) of base_link in map, or None when uninitialised.

        t None: at the latest odometry time (or the newest fused measurement if later);
        otherwise at t [s] (not older than the rewind window; odometry-interpolated)."""
        if not self._init.initialised:
            return None
        t_state, x, P = self._log.stored_state_before(math.inf)
        if t is None:
            t = max(t_state, self._odom.last_time if self._odom else t_state)
        t = float(t)
        if t < self._log.base_t:
            raise ValueError(f'pose: t = {t:.6f} s is older than the filter history '
                             f'(from {self._log.base_t:.6f} s)')
        if t < t_state:
            t_state, x, P = self._log.stored_state_before(t)
        if t > t_state:
            return (t, *self._propagate(t_state, t, x, P))
        return t, np.array(x, dtype=float).reshape(3), np.array(P, dtype=float).reshape(3, 3)

    def map_to_odom(self, t: float | None = None) -> np.ndarray | None:
        """The map→odom transform (x, y, yaw) at t (for TF): pose_map ⊕ ⊖pose_odom."""
        p = self.pose(t)
        if p is None or not self._odom:
            return None
        od, _ = self._odom.at(p[0])
        return compose(p[1], inverse(od))

    def velocity(self, window_s: float = 0.1) -> np.ndarray:
        """Body-frame velocity (vx [m/s], vy [m/s], ω [rad/s]) at the latest odometry, from the
        odometry motion over the last window_s [s] (expressed at the mid-heading of the chord)."""
        return self._odom.velocity(window_s)

    def history(self) -> tuple[HistoryEntry, ...]:
        """The measurements still in the rewind window, oldest first, as frozen copies
        (measurement_log.HistoryEntry: t, kind, outcome, d2, the state (x, P) after it,
        provisional); older ones are finalised and gone."""
        return self._log.history()

    def odometry_pose(self, t: float) -> np.ndarray:
        """The odometry pose (x, y, θ) of base_link in `odom` at t [s], as the filter uses it:
        interpolated between samples, extrapolated past the newest one at constant velocity
        (at most max_extrapolation_s); zeros before any odometry."""
        return self._odom.at(float(t))[0]

    @property
    def odometry_span(self) -> tuple[float, float] | None:
        """(oldest, newest) time [s] of the stored odometry, or None before any."""
        return (self._odom.first_time, self._odom.last_time) if self._odom else None

    def odometry_history(self) -> tuple[OdometrySample, ...]:
        """The stored odometry samples (t, pose in `odom`), oldest first, as frozen copies; the
        history is pruned to the rewind window plus odom_history_s."""
        return self._odom.samples()

    def drain_innovations(self) -> list[tuple[str, float, float, int]]:
        """The innovations since the last call: (sensor 'bearing' | 'range_difference', t [s],
        NIS d² = νᵀS⁻¹ν, its degrees of freedom), gated measurements included."""
        out = list(self._innovations)
        self._innovations.clear()
        return out

    def counters(self) -> dict[str, dict[str, int]]:
        """Counts per sensor and outcome, e.g. {'bearing': {'accepted': 812, 'gated': 3, ...},
        'range_difference': {...}, 'odometry': {...}, 'bearing_fix': {...}, 'tdoa_fix': {...},
        'initialpose': {...}} plus 'events' (rewinds, odometry_replays, kidnaps,
        reinitialisations, initialisations). 'accepted'/'gated' reflect the latest replay."""
        out = {k: dict(v) for k, v in self._counts.items()}
        out['events'] = dict(self._events)
        return out

    def diagnostics(self) -> dict[str, object]:
        """Flat key → value dict for a DiagnosticStatus: status, counters, history size, age of
        the last accepted absolute measurement [s], position / heading standard deviation."""
        d: dict[str, object] = {'status': self.status, 'history_entries': len(self._log),
                                'odometry_samples': len(self._odom)}
        for sensor, counts in self.counters().items():
            for reason, k in counts.items():
                d[f'{sensor}.{reason}'] = k
        if self._init.initialised:
            d['last_absolute_age_s'] = self._latest_t - self._last_absolute_t()
            p = self.pose()
            if p is not None:
                d['position_std_m'] = math.sqrt(max(p[2][0, 0] + p[2][1, 1], 0.0))
                d['heading_std_rad'] = math.sqrt(max(p[2][2, 2], 0.0))
        return d

    # ================================================================ stand-alone fixes
    def triangulate_revolution(self, t0: float, times, beacon_ids, bearings,
                               variances) -> Fix | None:
        """Pose fix from one revolution (≥ 3 bearings to known beacons; ToTal for 3, bearing LS
        started from ToTal for more), motion-compensated with the odometry: the fix is the
        base_link pose at the instant of the last bearing. None if it cannot be computed."""
        tm = np.asarray(times, dtype=float).reshape(-1)
        ids = np.asarray(beacon_ids).reshape(-1)
        z = np.asarray(bearings, dtype=float).reshape(-1)
        v = np.maximum(np.asarray(variances, dtype=float).reshape(-1),
                       self.config.bearing_variance_floor)
        ok = np.array([int(i) in self._beacons for i in ids], dtype=bool)
        ok &= np.isfinite(tm) & np.isfinite(z) & (v >= MIN_VARIANCE) & (v <= MAX_VARIANCE)
        if ok.sum() < 3:
            return None
        return self._revolution_fix(float(t0) + tm[ok], ids[ok], z[ok], v[ok])

    def solve_tdoa(self, t: float, receivers_xyz, ref_xyz, rd, variances,
                   reference_variance: float) -> Fix | None:
        """TDOA fix (Gauss–Newton, Chan start) of one DPOA batch (arguments as
        add_range_differences). The position is base_link's (emitter offset removed with the
        filter's heading when initialised, else the emitter's). None if it cannot be computed."""
        ri = np.asarray(receivers_xyz, dtype=float).reshape(-1, 3)
        d = np.asarray(rd, dtype=float).reshape(-1)
        v = np.asarray(variances, dtype=float).reshape(-1)
        keep = np.isfinite(d) & np.isfinite(v)
        Q = np.diag(v[keep]) + float(reference_variance)
        fix = self._tdoa_fix(float(t), ri[keep], np.asarray(ref_xyz, dtype=float), d[keep], Q)
        return self._tdoa_fix_output(fix) if fix is not None else None

    # ================================================================ internals: odometry
    def _prune_odometry(self) -> None:
        keep_from = self._latest_t - self.config.history_s - self.config.odom_history_s
        if math.isfinite(self._log.base_t):
            keep_from = min(keep_from, self._log.base_t)
        n = len(self._odom)
        self._odom.prune(keep_from)
        if len(self._odom) != n:
            self._odom_poses.clear()

    def _odom_pose(self, t: float) -> tuple[tuple, bool]:
        """``self._odom.at(t)`` as (three floats, exact), remembered when exact."""
        out = self._odom_poses.get(t)
        if out is None:
            p, exact = self._odom.at_floats(t)
            out = (tuple(p), exact)
            if exact:
                if len(self._odom_poses) > 512:
                    self._odom_poses.clear()
                self._odom_poses[t] = out
        return out

    def _propagate(self, t_from: float, t_to: float, x, P) -> tuple[np.ndarray, np.ndarray]:
        """Prediction without touching the filter (for pose())."""
        a, _ = self._odom_pose(t_from)
        b, _ = self._odom_pose(t_to)
        if type(x) is not tuple:
            x = tuple(np.asarray(x, dtype=float).reshape(3).tolist())
        if type(P) is not tuple:
            P = tuple(np.asarray(P, dtype=float).reshape(9).tolist())
        xn, Pn = predict_floats(x, P, relative_floats(a, b), t_to - t_from, self.config.noise)
        return np.array(xn), np.array(Pn).reshape(3, 3)

    # ================================================================ internals: log / replay
    def _count(self, sensor: str, reason: str, k: int = 1) -> None:
        d = self._counts.setdefault(sensor, {})
        d[reason] = d.get(reason, 0) + k

    def _insert(self, entries: list[Entry]) -> None:
        """Insert new entries in time order and (re)process from the earliest one."""
        first, rewind = self._log.insert(entries)
        for e in entries:
            if e.outcome == 'too_old':
                self._count(self._sensor(e), 'too_old')
        if first is None:
            return
        if rewind:  # inserted before already-fused entries: rewind and replay
            self._events['rewinds'] += 1
        self._replay_from(first)
        for e in entries:      # their innovation when first fused (replays refine it little)
            if e.outcome in ('accepted', 'gated'):
                dof = 1 if e.kind == BEARING else int(e.data[2].shape[0])
                self._innovations.append((self._sensor(e), e.t, e.d2, dof))
        self._prune_log()

    @staticmethod
    def _sensor(e: Entry) -> str:
        return BEARING if e.kind == BEARING else RANGE_DIFFERENCE

    def _replay_from(self, i: int) -> None:
        """Restore the state stored before entry i and re-process entries i, i+1, ..."""
        self._log.replay_from(i, self._ekf.set_state, self._fuse)

    def _fuse(self, t_from: float, e: Entry) -> tuple:
        """Predict from t_from to the entry's instant, update with it: (outcome, d2, x, P,
        provisional) for the log (the counts follow the entry's new outcome)."""
        provisional = self._predict(t_from, e.t)
        if e.outcome in ('accepted', 'gated'):
            self._count(self._sensor(e), e.outcome, -1)
        res = self._update(e)
        outcome = 'accepted' if res.accepted else 'gated'
        self._count(self._sensor(e), outcome)
        x, P = self._ekf.state
        return outcome, res.d2, x, P, provisional

    def _predict(self, t_from: float, t_to: float) -> bool:
        """Predict the filter from t_from to t_to with odometry; True if odometry was
        extrapolated (entry provisional)."""
        if t_to <= t_from:
            return False
        a, ea = self._odom_pose(t_from)
        b, eb = self._odom_pose(t_to)
        self._ekf.predict(relative_floats(a, b), t_to - t_from)
        return not (ea and eb)

    def _update(self, e: Entry):
        if e.kind == BEARING:
            b, z, var = e.data
            return self._ekf.update_bearing(b, z, var, self.config.turret_offset)
        ri, r0, d, Q = e.data
        return self._ekf.update_range_differences(ri, r0, d, Q, self.config.emitter_offset)

    def _prune_log(self) -> None:
        horizon = self._latest_t - self.config.history_s
        log = self._log
        log.prune(horizon)
        if not log and log.base_t < horizon and self._odom and horizon <= self._odom.last_time:
            # dead reckoning (no entries): move the base forward so history stays bounded
            log.set_base(horizon, *self._propagate(log.base_t, horizon, log.base_x, log.base_P))

    def _last_absolute_t(self) -> float:
        t = self._log.last_accepted_t()
        return t if t is not None else max(self._log.finalised_accept_t, self._init.reset_t)

    # ==================================================== internals: (re)initialisation, kidnap
    def _reset(self, t: float, x, P, reason: str) -> None:
        """(Re)initialise at time t; entries up to t are finalised, later ones replayed."""
        self._ekf.initialise(x, P)
        self._log.restart(t, *self._ekf.state)
        self._latest_t = max(self._latest_t, t)
        self._events[self._init.reset(t, reason)] += 1
        if self._log:
            self._replay_from(0)

    def _after_measurements(self) -> None:
        """Kidnap detection over the recent window, and recovery when a fix is available."""
        if self._init.needs_fix:
            return
        c = self.config
        t_end = self._latest_t
        if self._init.kidnapped(*self._log.outcomes_since(t_end - c.kidnap_window_s)):
            self._events['kidnaps'] += 1
            self._init.lose()
            fix = self._init.recovery_fix(t_end)
            if fix is not None:
                self._reset(fix.t, fix.pose, fix.cov * c.init_cov_inflation, 'kidnap')

    # ================================================================ internals: fixes
    def _revolution_fix(self, t_abs, ids, z, v) -> Fix | None:
        """Motion-compensated revolution fix at the last bearing's instant (fixes.revolution_fix
        over the odometry)."""
        c = self.config
        return revolution_fix(t_abs, ids, z, v, self._beacons, self._odom, c.turret_offset,
                              c.fix_probability)

    def _tdoa_fix(self, t, ri, r0, d, Q) -> Fix | None:
        """Emitter TDOA fix (fixes.tdoa_fix), kept for the TDOA-pair initialisation while the
        filter needs a pose."""
        c = self.config
        fix = tdoa_fix(t, ri, r0, d, Q, c.emitter_offset[2], c.fix_probability)
        if fix is not None and fix.good and self._init.needs_fix:
            self._init.add_tdoa_fix(fix, self._odom.at(t)[0])
        return fix

    def _tdoa_fix_output(self, fix: Fix) -> Fix:
        """Move an emitter fix to base_link using the filter's heading, when there is one."""
        if not self._init.initialised or fix.t < self._log.base_t:
            return fix
        p = self.pose(fix.t)
        if p is None:
            return fix
        return tdoa_fix_at_base(fix, float(p[1][2]), p[2][2, 2], self.config.emitter_offset)
