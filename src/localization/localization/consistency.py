"""Is the world the filter assumes the one its sensors see? Run-time consistency checks (no ROS).

A wrong mounting offset, a receiver layout other than the one the receivers use, a beacon map
that lacks an id: each leaves the filter running but systematically wrong, with nothing in a
single message to show it. Each has a signature over a few seconds, which this monitor looks for:

- **NIS** (normalised innovation squared, d² = νᵀ S⁻¹ ν, per fused or gated measurement): for a
  consistent filter d² follows χ² with the measurement's dimension as degrees of freedom, so its
  mean is that dimension and only 5 % of the values lie above the χ² 95 % quantile. A share far
  above 5 % means the model (mounting, layout, noise) disagrees with the data. The share is
  robust to a few outliers (reflections, which the gate removes) and does not depend on the
  dimension, so one rule serves bearings (1-D) and DPOA batches (N-D). robot_localization shows
  nothing of the kind; on a real robot it is how a mis-tuned process noise or a wrong mounting
  shows up.
- **Unknown receivers**: every DPOA record of a receiver id dropped as not in the layout.
- **Unknown beacons**: bearings decoded for an id the beacon map does not have.
- **Unseen beacons**: map beacons no bearing came from (out of range, hidden), and fewer than
  three beacons seen (no triangulation: the pose rests on odometry and IR-LPS).
- **Weak geometry**: the revolutions' stand-alone fixes are poor (the robot near the circle through
  the beacons it sees): the same bound the site analysis computes, measured.

``evaluate`` returns the diagnostic values (always, so a user can watch the NIS) and the findings;
a finding at ERROR level is what the node logs once and reports in ``/diagnostics``.
"""

from __future__ import annotations

import functools
import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from .bounds import WEAK_REVOLUTION_STD_M

OK, WARN, ERROR = 0, 1, 2   # diagnostic_msgs/DiagnosticStatus levels

SENSORS = ('bearing', 'range_difference')


@functools.lru_cache(maxsize=64)
def _chi2_quantile(q: float, dof: int) -> float:
    return float(chi2.ppf(q, dof))


@dataclass(frozen=True)
class Finding:
    """One inconsistency: ``key`` identifies it across evaluations (a finding is logged when it
    appears, not at every evaluation), ``level`` OK/WARN/ERROR, ``message`` carries the figures."""

    key: str
    level: int
    message: str


@dataclass(frozen=True)
class ConsistencyConfig:
    """window_s: how far back every check looks [s]; min_nis_samples: fewest NIS values before the
    NIS check speaks; nis_quantile: the χ² quantile counted (0.95: 5 % expected above);
    nis_error_share: share of NIS values above it that is an ERROR (10x the expectation);
    min_unknown_records: fewest dropped records of one id before 'unknown' is systematic;
    min_unknown_span_s: and the time they span [s] for a beacon id (the beacon map arrives
    message by message as DDS discovers each beacon node: an id missing for a moment at start-up
    is a race, not a mismatch; at most half the window);
    weak_revolution_std_m: median single-revolution fix std above which the geometry is weak."""

    window_s: float = 3.0
    min_nis_samples: int = 20
    nis_quantile: float = 0.95
    nis_error_share: float = 0.5
    min_unknown_records: int = 5
    min_unknown_span_s: float = 1.5
    weak_revolution_std_m: float = WEAK_REVOLUTION_STD_M

    def __post_init__(self) -> None:
        if not (self.window_s > 0 and self.min_nis_samples >= 1 and 0 < self.nis_quantile < 1
                and 1 - self.nis_quantile < self.nis_error_share <= 1
                and self.min_unknown_records >= 1 and self.min_unknown_span_s >= 0):
            raise ValueError(f'inconsistent ConsistencyConfig {self}')


class ConsistencyMonitor:
    """Sliding-window consistency checks of one localization filter (see the module doc)."""

    def __init__(self, config: ConsistencyConfig | None = None) -> None:
        self.config = config or ConsistencyConfig()
        n = 1 << 14       # far more than a window holds at 10 rev/s x 15 beacons + 50 Hz DPOAs
        self._nis = {s: deque(maxlen=n) for s in SENSORS}        # (t, d2, dof, above quantile)
        self._receivers = deque(maxlen=n)                        # (t, receiver id, known)
        self._bearings = deque(maxlen=n)                         # (t, beacon id, in map)
        self._fixes = deque(maxlen=n)                            # (t, position std [m])
        self._latest = -math.inf

    # ---- inputs (times: the measurements' own stamps, so a replayed log gives the same) ----
    def add_nis(self, sensor: str, t: float, d2: float, dof: int) -> None:
        """One innovation of ``sensor`` ('bearing' or 'range_difference') at time t."""
        if sensor not in self._nis or not (math.isfinite(t) and dof >= 1) or math.isnan(d2):
            return
        limit = _chi2_quantile(self.config.nis_quantile, int(dof))
        self._nis[sensor].append((t, float(d2), int(dof), bool(d2 > limit)))
        self._latest = max(self._latest, t)

    def add_receivers(self, t: float, ids, known) -> None:
        """Receiver ids of one DPOA batch (receiver and reference of every record) and whether
        each is in the layout the filter knows."""
        if not math.isfinite(t):
            return
        for i, k in zip(np.asarray(ids).tolist(), np.asarray(known).tolist()):
            self._receivers.append((t, int(i), bool(k)))
        self._latest = max(self._latest, t)

    def add_bearings(self, t: float, ids, in_map) -> None:
        """Beacon ids of one revolution's valid detections and whether each is in the map."""
        if not math.isfinite(t):
            return
        for i, k in zip(np.asarray(ids).tolist(), np.asarray(in_map).tolist()):
            self._bearings.append((t, int(i), bool(k)))
        self._latest = max(self._latest, t)

    def add_revolution_fix(self, t: float, position_std_m: float) -> None:
        """The position std [m] of one revolution's stand-alone fix (ToTal / bearing LS): how
        well the beacons seen determine the pose there (inf: not at all)."""
        if math.isfinite(t) and not math.isnan(position_std_m):
            self._fixes.append((t, float(position_std_m)))
            self._latest = max(self._latest, t)

    # ---- evaluation ----
    def _recent(self, rows: deque, now: float) -> list:
        start = now - self.config.window_s
        while rows and rows[0][0] < start - self.config.window_s:
            rows.popleft()        # bounded: older than two windows is never looked at again
        return [r for r in rows if r[0] >= start]

    def evaluate(self, map_ids, receivers_expected=None,
                 now: float | None = None) -> tuple[dict, list[Finding]]:
        """(diagnostic values, findings) over the window ending at ``now`` (default: the newest
        input). map_ids: the beacon ids of the map; receivers_expected: the layout's receiver
        ids (None: no layout known)."""
        c = self.config
        now = self._latest if now is None else now
        values: dict = {}
        findings: list[Finding] = []
        if not math.isfinite(now):
            return values, findings
        expected_share = 1.0 - c.nis_quantile
        for sensor in SENSORS:
            rows = self._recent(self._nis[sensor], now)
            key = f'nis.{sensor}'
            values[f'{key}.samples'] = len(rows)
            if not rows:
                continue
            d2 = np.array([r[1] for r in rows])
            dof = np.array([r[2] for r in rows])
            share = float(np.mean([r[3] for r in rows]))
            values[f'{key}.mean'] = float(np.mean(d2))
            values[f'{key}.expected_mean'] = float(np.mean(dof))
            values[f'{key}.share_above_q{round(100 * c.nis_quantile)}'] = share
            if len(rows) >= c.min_nis_samples and share >= c.nis_error_share:
                findings.append(Finding(key, ERROR, (
                    f'{sensor} innovations inconsistent with the model: mean NIS '
                    f'{np.mean(d2):.3g} vs {np.mean(dof):.3g} expected, {100 * share:.0f} % of '
                    f'{len(rows)} above the chi2 {round(100 * c.nis_quantile)} % quantile '
                    f'({100 * expected_share:.0f} % expected) over {c.window_s:g} s: a wrong '
                    f'mounting offset, sensor layout or noise setting?')))
        findings += self._receiver_findings(now, receivers_expected, values)
        findings += self._beacon_findings(now, set(int(i) for i in map_ids), values)
        return values, findings

    def _receiver_findings(self, now: float, expected, values: dict) -> list[Finding]:
        rows = self._recent(self._receivers, now)
        if not rows:
            return []
        seen = Counter(r[1] for r in rows)
        known = Counter(r[1] for r in rows if r[2])
        values['receivers_seen'] = ' '.join(map(str, sorted(seen)))
        unknown = sorted(i for i, n in seen.items()
                         if known[i] == 0 and n >= self.config.min_unknown_records)
        values['receivers_unknown'] = ' '.join(map(str, unknown))
        if not unknown:
            return []
        exp = ' '.join(map(str, sorted(expected))) if expected is not None else '?'
        return [Finding('receivers.unknown', ERROR, (
            f'every DPOA record of receiver(s) {", ".join(map(str, unknown))} dropped over the '
            f'last {self.config.window_s:g} s: not in the receiver layout (expected ids {exp}; '
            f'seen {values["receivers_seen"]}) or placed elsewhere: the receivers node and the '
            f'localization describe different cells'))]

    def _beacon_findings(self, now: float, map_ids: set[int], values: dict) -> list[Finding]:
        rows = self._recent(self._bearings, now)
        seen = Counter(r[1] for r in rows)
        first: dict[int, float] = {}
        for t, i, _ in rows:
            first.setdefault(i, t)
        in_map = sorted(i for i in seen if i in map_ids)
        unknown = sorted(i for i, n in seen.items() if i not in map_ids
                         and n >= self.config.min_unknown_records
                         and now - first[i] >= min(self.config.min_unknown_span_s,
                                                   0.5 * self.config.window_s))
        unseen = sorted(map_ids - set(seen))
        values['beacons_seen'] = ' '.join(map(str, in_map))
        values['beacons_unseen'] = ' '.join(map(str, unseen))
        values['beacons_not_in_map'] = ' '.join(map(str, unknown))
        out = []
        # Geometry changes as the robot drives: judge it over the last second only.
        fixes = [f for f in self._recent(self._fixes, now) if f[0] >= now - 1.0]
        if fixes:
            stds = np.array([f[1] for f in fixes])
            median = float(np.median(stds))
            values['revolution_fix_std_m.median'] = median
            if len(fixes) >= 5 and median > self.config.weak_revolution_std_m:
                out.append(Finding('beacons.weak_geometry', WARN, (
                    f'the beacons seen determine a single revolution poorly here: median fix '
                    f'std {1e3 * median:.3g} mm over the last {len(fixes)} revolutions (> '
                    f'{1e3 * self.config.weak_revolution_std_m:g} mm: near the circle through '
                    f'them, or nearly aligned); the pose leans on odometry and IR-LPS')))
        if unknown:
            out.append(Finding('beacons.unknown', ERROR, (
                f'bearings of beacon id(s) {", ".join(map(str, unknown))} are not in the beacon '
                f'map ({" ".join(map(str, sorted(map_ids))) or "empty"}): never fused; is the '
                f'beacon node of that id running, or the code assigned to another id?')))
        if rows and len(in_map) < 3:
            out.append(Finding('beacons.fewer_than_3', WARN, (
                f'bearings from {len(in_map)} beacon(s) ({" ".join(map(str, in_map)) or "none"})'
                f' in the last {self.config.window_s:g} s, unseen: '
                f'{" ".join(map(str, unseen)) or "none"}: no triangulation, the pose rests on '
                f'the bearings that remain, odometry and IR-LPS')))
        return out
