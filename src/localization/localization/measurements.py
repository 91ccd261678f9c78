"""Sensor records into the filter: the record-level rules of the localization's input (no ROS).

The localization node decodes a message, checks its frame, its stamp against its clock and that
it is no duplicate; what is left is a batch of records (``interfaces_py.layouts`` BEARINGS or
DPOA) and the batch's stamp. ``LocalizationInputs`` applies the rules that depend on the records
and on the filter — which records are bearings, which values a map can hold, which receivers
belong to the known cell, how a DPOA row's variance splits into its own and the shared
reference part, what is too old to replay — feeds FusionCore and the consistency monitor, and
returns what it dropped, by reason. The node, the offline pipeline (``beams-sim``) and a
recording's replay call this same code, so a figure measured offline speaks about the node.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from interfaces_py import layouts
from interfaces_py.checks import MAX_COORDINATE_M, MAX_VARIANCE, MIN_VARIANCE

from .consistency import ConsistencyMonitor
from .fusion import Fix, FusionCore


@dataclass(frozen=True)
class Drop:
    """``n`` records (or a whole batch) not fused, for ``reason`` (a diagnostics key)."""

    reason: str
    detail: str
    n: int = 1


@dataclass
class Outcome:
    """What one batch did: the drops, the stand-alone fix of the batch (ToTal / bearing LS, or
    TDOA), and whether anything reached the filter."""

    drops: list[Drop] = field(default_factory=list)
    fix: Fix | None = None
    fused: bool = False


class LocalizationInputs:
    """Bearings and DPOA batches into ``core`` (a FusionCore) and ``consistency``.

    receiver_layout: {receiver id: (x, y, z)} of the known cell, or None (no check); a DPOA row
    naming another receiver, or placing one more than ``receiver_tolerance_m`` away, is dropped
    ('unknown_receiver')."""

    def __init__(self, core: FusionCore, consistency: ConsistencyMonitor,
                 receiver_layout: dict[int, np.ndarray] | None = None,
                 receiver_tolerance_m: float = 0.01) -> None:
        self.core = core
        self.consistency = consistency
        self.receiver_layout = receiver_layout
        self.receiver_tolerance_m = float(receiver_tolerance_m)
        self._last_odom_t = -math.inf          # stamp of the last odometry fused [s]
        self._odom_stamps: deque[float] = deque(maxlen=256)   # recent fused odometry stamps
        self._last_odom_clock = -math.inf      # receiving clock when it arrived [s]

    # A receiving clock that goes back by more than this is a restarted simulation or a looping
    # recording, not a late message [s].
    CLOCK_JUMP_S = 1.0

    @property
    def last_odometry_t(self) -> float:
        """Stamp of the last odometry fused [s] (−inf before the first)."""
        return self._last_odom_t

    # ---- odometry ----
    def odometry(self, t: float, x: float, y: float, yaw: float,
                 clock_now: float = math.nan) -> Outcome:
        """One odometry pose (odom frame) stamped t [s], received at ``clock_now`` (the
        receiving clock, for the jump rule). Odometry is the prediction input: it must arrive in
        time order; a late sample is not fused (robot_localization drops it too) and never
        resets the filter ('duplicate' / 'out_of_order'). When the receiving clock jumps back the
        order starts afresh (FusionCore resets itself on the time jump)."""
        out = Outcome()
        if clock_now < self._last_odom_clock - self.CLOCK_JUMP_S:
            self._last_odom_t = -math.inf
            self._odom_stamps.clear()
        if math.isfinite(clock_now):
            self._last_odom_clock = clock_now
        if t <= self._last_odom_t:
            if t in self._odom_stamps:
                out.drops.append(Drop('duplicate', f'stamp {t:.6f} already received'))
            else:
                out.drops.append(Drop('out_of_order', f'stamp {self._last_odom_t - t:.3f} s '
                                                      f'older than the last odometry'))
            return out
        if not self.core.add_odometry(t, x, y, yaw):
            out.drops.append(Drop('out_of_order', f'stamp {t:.6f}'))
            return out
        self._last_odom_t = t
        self._odom_stamps.append(t)
        out.fused = True
        return out

    def _too_old(self, t: float) -> Drop | None:
        """Older than history_length behind the newest data: outside the rewind/replay window
        (a measurement inside it is inserted in time order and the filter replays)."""
        horizon = self.core.latest_time - self.core.config.history_s
        if self.core.initialised and t < horizon:
            return Drop('too_old', f'{horizon - t:.3f} s beyond the '
                                   f'{self.core.config.history_s:g} s history')
        return None

    def _feed_innovations(self) -> None:
        for sensor, t, d2, dof in self.core.drain_innovations():
            self.consistency.add_nis(sensor, t, d2, dof)

    # ---- BeAMS ----
    def bearings(self, t0: float, batch: np.ndarray) -> Outcome:
        """One revolution's BEARINGS records (finite values) stamped t0 [s]."""
        out = Outcome()
        # a batch is a detection or two: its columns as Python lists (numpy's per-call cost
        # would dominate), the same tests
        status = batch['status'].tolist()
        n_bad = sum(st not in layouts.STATUS_NAMES for st in status)
        if n_bad:
            out.drops.append(Drop('invalid_record', 'status not 0 (ok), 1 (collision), '
                                  '2 (unknown) or 3 (invalid)', n_bad))
        ok = [i for i, st in enumerate(status) if st == layouts.STATUS_OK]
        if not ok:                           # collision/unknown/invalid: none
            return out
        var, bearing = batch['variance'].tolist(), batch['bearing'].tolist()
        time, beacon = batch['time'].tolist(), batch['beacon_id'].tolist()
        history_s = self.core.config.history_s
        top = 2 * math.pi + 1e-9
        valid = [i for i in ok if MIN_VARIANCE <= var[i] <= MAX_VARIANCE
                 and 0 <= bearing[i] < top and abs(time[i]) <= history_s]
        if len(valid) < len(ok):
            out.drops.append(Drop('invalid_record', f'variance outside [{MIN_VARIANCE:g}, '
                                  f'{MAX_VARIANCE:g}], bearing outside [0, 2pi) or time offset '
                                  f'beyond history_length', len(ok) - len(valid)))
        if not valid:
            return out
        times = [time[i] for i in valid]
        old = self._too_old(t0 + max(times))
        if old is not None:
            out.drops.append(old)
            return out
        ids = [beacon[i] for i in valid]
        result = self.core.add_bearings(t0, times, ids, [bearing[i] for i in valid],
                                        [var[i] for i in valid])
        known = self.core.beacon_map
        self.consistency.add_bearings(t0, ids, [i in known for i in ids])
        self._feed_innovations()
        unknown = sum(o == 'unknown_beacon' for o in result.outcomes)
        if unknown:
            out.drops.append(Drop('unknown_beacon_id', f'{unknown} detection(s) of beacon(s) '
                                  f'{sorted(set(ids) - set(known))}', unknown))
        if result.fix is not None:
            f = result.fix
            self.consistency.add_revolution_fix(
                f.t, math.sqrt(max(f.cov[0, 0] + f.cov[1, 1], 0.0)) if f.good else math.inf)
        out.fix, out.fused = result.fix, True
        return out

    # ---- IR-LPS ----
    def known_receivers(self, batch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per row: does its receiver, does its reference match the known layout (id and
        position within receiver_tolerance_m)? All True when no layout is known."""
        rx, ref = self._known_receivers(_columns(batch))
        return np.array(rx, dtype=bool), np.array(ref, dtype=bool)

    def _known_receivers(self, c: dict) -> tuple[list, list]:
        """known_receivers on a batch's columns (_columns; a batch is a few rows: Python floats;
        the distance √(dx² + dy² + dz²) summed in numpy's order)."""
        layout = self.receiver_layout
        n = len(c['receiver_id'])
        if layout is None:
            return [True] * n, [True] * n
        tol = self.receiver_tolerance_m

        def match(ids, xs, ys, zs) -> list:
            out = []
            for i, x, y, z in zip(ids, xs, ys, zs):
                p = layout.get(int(i))
                if p is None:
                    out.append(False)
                    continue
                dx, dy, dz = float(p[0]) - x, float(p[1]) - y, float(p[2]) - z
                out.append(math.sqrt(dx * dx + dy * dy + dz * dz) <= tol)
            return out

        return (match(c['receiver_id'], c['x'], c['y'], c['z']),
                match(c['reference_id'], c['ref_x'], c['ref_y'], c['ref_z']))

    def dpoa(self, t0: float, batch: np.ndarray) -> Outcome:
        """One DPOA batch (finite values) stamped t0 [s], fused jointly with its covariance
        diag(own variances) + reference_variance·11ᵀ."""
        out = Outcome()
        # a batch is a few rows: the record rules on its columns as Python lists (the same
        # tests; numpy's per-call cost on four rows would dominate)
        c = _columns(batch)
        refs = sorted(set(c['reference_id']))
        if len(refs) != 1:
            out.drops.append(Drop('mixed_references', f'reference ids {refs}'))
            return out
        # Positions and differences a map can hold (without a receiver layout nothing else
        # bounds them, and the filter squares them).
        coords = [c[f] for f in ('x', 'y', 'z', 'ref_x', 'ref_y', 'ref_z')]
        in_domain = [all(math.isfinite(v) and abs(v) <= MAX_COORDINATE_M for v in row)
                     and abs(d) <= 2 * MAX_COORDINATE_M
                     for row, d in zip(zip(*coords), c['range_difference'])]
        if not all(in_domain):
            out.drops.append(Drop('invalid_record', f'position beyond ±{MAX_COORDINATE_M:g} m',
                                  in_domain.count(False)))
            c = _select(c, in_domain)
            if not c['time']:
                return out
        rx_known, ref_known = self._known_receivers(c)
        rx_ids, ref_ids = c['receiver_id'], c['reference_id']
        self.consistency.add_receivers(t0, rx_ids + ref_ids[:1], rx_known + ref_known[:1])
        known = [a and b and i != r for a, b, i, r in zip(rx_known, ref_known, rx_ids, ref_ids)]
        if not all(known):
            ids = sorted({i for i, k in zip(rx_ids, known) if not k}
                         | {r for r, k in zip(ref_ids, known) if not k})
            out.drops.append(Drop('unknown_receiver', f'receiver/reference ids {ids} not in the '
                                  f'layout or misplaced by > {self.receiver_tolerance_m:g} m',
                                  known.count(False)))
            c = _select(c, known)
            if not c['time']:
                return out
        var, ref_var = c['variance'], c['reference_variance']
        if any(v - r < 0 or r < 0 or v > MAX_VARIANCE or v < MIN_VARIANCE
               for v, r in zip(var, ref_var)):
            out.drops.append(Drop('invalid_variance', f'variance < reference_variance, or '
                                  f'outside [{MIN_VARIANCE:g}, {MAX_VARIANCE:g}]', len(var)))
            return out
        times = c['time']
        if any(abs(x) > self.core.config.history_s for x in times):
            out.drops.append(Drop('invalid_record', f'time offset up to '
                                  f'{max(map(abs, times)):.3g} s beyond '
                                  f'history_length', len(times)))
            return out
        t = t0 + sum(times) / len(times)     # |time| bounded above: no overflow
        old = self._too_old(t)
        if old is not None:
            out.drops.append(old)
            return out
        ref = (c['ref_x'][0], c['ref_y'][0], c['ref_z'][0])
        receivers = list(zip(c['x'], c['y'], c['z']))
        result = self.core.add_range_differences(t, receivers, ref, c['range_difference'],
                                                 [v - r for v, r in zip(var, ref_var)],
                                                 ref_var[0])
        self._feed_innovations()
        out.fix, out.fused = result.fix, True
        return out


def _columns(batch: np.ndarray) -> dict[str, list]:
    """A structured batch's columns as Python lists, by field name."""
    return {f: batch[f].tolist() for f in batch.dtype.names}


def _select(columns: dict[str, list], keep: list) -> dict[str, list]:
    """The rows of ``columns`` where ``keep`` is True."""
    return {f: [v for v, k in zip(col, keep) if k] for f, col in columns.items()}
