"""The fusion core's time-ordered measurement log: rewind, replay, and finalisation of old entries.

Why it exists: bearings and range differences reach the filter late and out of order (a turret
revolution is published after it ends, batches travel different paths), yet each must be fused at
the instant it was measured. An EKF is sequential — the update of Thrun, Burgard & Fox,
Probabilistic Robotics (2005), Table 3.3, takes the prediction to the measurement's instant
first — so a late measurement is inserted in time order and the filter is rewound to the state
stored just before it and re-run over the later entries. In-order and out-of-order arrival then
give the same estimate.

What it holds: the entries (time, sequence number, kind, measurement data, outcome, the filter
state (x, P) after it, provisional flag) in (t, seq) order, and the base state (t, x, P) that the
oldest entry was fused from. It does not know the filter: replay_from() hands each entry to the
caller's fuse function. Bounded history: entries older than the rewind window (or beyond the
maximum count) are finalised — dropped, their state becomes the base — and a measurement older
than the base is marked 'too_old'. The newest accepted time of the finalised entries is kept for
the dead-reckoning status.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ['BEARING', 'RANGE_DIFFERENCE', 'Entry', 'HistoryEntry', 'MeasurementLog']

BEARING = 'bearing'
RANGE_DIFFERENCE = 'range_difference'


@dataclass
class Entry:
    """One logged measurement (mutable: the log rewrites outcome, d2, x, P, provisional when it
    replays). kind BEARING: data = (beacon xy, bearing [rad], variance [rad²]); kind
    RANGE_DIFFERENCE: data = (receivers (N, 3), reference (3,), d (N,), Q (N, N)). x, P: the
    filter state after it as the fuse function gives it (FusionCore: the 3 and the 9 row-major
    floats of PoseEKF's state); read as arrays through state_before and history."""

    t: float
    seq: int
    kind: str
    data: tuple
    outcome: str | None = None
    d2: float = math.nan
    x: np.ndarray | None = None
    P: np.ndarray | None = None
    provisional: bool = False

    @property
    def key(self) -> tuple[float, int]:
        return (self.t, self.seq)


@dataclass(frozen=True)
class HistoryEntry:
    """A read-only view of one logged measurement: t [s]; kind 'bearing' | 'range_difference';
    outcome 'accepted' | 'gated' (as of the latest replay); d2 the Mahalanobis distance² of its
    innovation; x (3,), P (3, 3): the filter state after it (copies); provisional: fused with
    extrapolated odometry, to be replayed when the odometry covering it arrives."""

    t: float
    kind: str
    outcome: str | None
    d2: float
    x: np.ndarray | None
    P: np.ndarray | None
    provisional: bool


# fuse(t_from, entry) -> (outcome, d2, x, P, provisional) of the filter after the entry
FuseFn = Callable[[float, Entry], tuple]


class MeasurementLog:
    """Entries in time order over a base state, with rewind/replay and finalisation."""

    def __init__(self, max_entries: int) -> None:
        """max_entries: at most this many entries are kept (older ones are finalised)."""
        self.max_entries = max_entries
        self._entries: list[Entry] = []
        self._n_provisional = 0      # entries with provisional set (first_provisional's count)
        self._seq = 0
        self.base_t = -math.inf
        self.base_x: np.ndarray | None = None
        self.base_P: np.ndarray | None = None
        # newest time of an accepted entry that has been finalised (−inf if none)
        self.finalised_accept_t = -math.inf

    def __len__(self) -> int:
        return len(self._entries)

    def new_entry(self, t: float, kind: str, data: tuple) -> Entry:
        """A new entry (not yet in the log) with the next sequence number."""
        self._seq += 1
        return Entry(t=t, seq=self._seq, kind=kind, data=data)

    def set_base(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        """Move the base state (the state before the oldest entry) to (t, x, P)."""
        self.base_t, self.base_x, self.base_P = t, x, P

    def state_before(self, t: float) -> tuple[float, np.ndarray, np.ndarray]:
        """Stored (t, x, P) of the last entry with time ≤ t (or the base state), copies."""
        t_state, x, P = self.stored_state_before(t)
        return t_state, np.array(x, dtype=float).reshape(3), np.array(P, dtype=float).reshape(3, 3)

    def stored_state_before(self, t: float) -> tuple[float, object, object]:
        """:meth:`state_before` as stored (the fuse function's x and P objects themselves:
        read them, do not change them)."""
        log = self._entries
        if not log:
            i = 0
        elif t >= log[-1].t:
            i = len(log)  # the common case: the newest state
        else:
            i = bisect.bisect_right([e.t for e in log], t)
        if i == 0:
            return self.base_t, self.base_x, self.base_P
        e = log[i - 1]
        return e.t, e.x, e.P

    def insert(self, entries: list[Entry]) -> tuple[int | None, bool]:
        """Insert new entries in (t, seq) order; those older than the base are not inserted and
        get outcome 'too_old'. Returns (index of the earliest inserted entry or None, whether it
        went before already-fused entries, i.e. the filter must rewind)."""
        log = self._entries
        first = None
        n_old = len(log)
        keys = None
        for e in sorted(entries, key=lambda e: e.key):
            if e.t < self.base_t:
                e.outcome = 'too_old'
                continue
            if not log or e.key >= log[-1].key:
                i = len(log)  # in order: append
                if keys is not None:
                    keys.append(e.key)
                log.append(e)
            else:
                if keys is None:
                    keys = [x.key for x in log]
                i = bisect.bisect_right(keys, e.key)
                keys.insert(i, e.key)
                log.insert(i, e)
            self._n_provisional += bool(e.provisional)
            first = i if first is None else min(first, i)
        return first, first is not None and first < n_old

    def replay_from(self, i: int, restore: Callable[[np.ndarray, np.ndarray], None],
                    fuse: FuseFn) -> None:
        """Rewind to the state stored before entry i (restore(x, P) sets the filter to it) and
        re-fuse entries i, i+1, … in order: fuse(t_from, entry) predicts the filter from t_from
        to entry.t, updates it with the entry and returns (outcome, d2, x, P, provisional),
        which the entry stores."""
        if i == 0:
            t, x, P = self.base_t, self.base_x, self.base_P
        else:
            prev = self._entries[i - 1]
            t, x, P = prev.t, prev.x, prev.P
        restore(x, P)
        t_state = t
        for e in self._entries[i:]:
            was = e.provisional
            e.outcome, e.d2, e.x, e.P, e.provisional = fuse(t_state, e)
            self._n_provisional += bool(e.provisional) - bool(was)
            t_state = e.t

    def first_provisional(self) -> int | None:
        """Index of the oldest provisional entry, or None."""
        if not self._n_provisional:          # the usual case: odometry covered every entry
            return None
        return next((i for i, e in enumerate(self._entries) if e.provisional), None)

    def _finalise(self, k: int) -> None:
        for e in self._entries[:k]:
            if e.outcome == 'accepted':
                self.finalised_accept_t = max(self.finalised_accept_t, e.t)
            if e.provisional:
                self._n_provisional -= 1
        del self._entries[:k]

    def prune(self, horizon: float) -> None:
        """Finalise the entries older than horizon [s] and those beyond max_entries: the state
        after the last of them becomes the base."""
        log = self._entries
        k = 0
        n = len(log)
        while k < n and (log[k].t < horizon or n - k > self.max_entries):
            k += 1
        if k:
            last = log[k - 1]
            self.base_t, self.base_x, self.base_P = last.t, last.x, last.P
            self._finalise(k)

    def restart(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        """(Re)initialisation at t with state (x, P): the entries up to t are finalised, (t, x, P)
        becomes the base; later entries stay, to be replayed from the new base."""
        self._finalise(bisect.bisect_right([e.t for e in self._entries], t))
        self.set_base(t, x, P)

    def last_accepted_t(self) -> float | None:
        """Time of the newest accepted entry still in the log, or None."""
        for e in reversed(self._entries):
            if e.outcome == 'accepted':
                return e.t
        return None

    def outcomes_since(self, t_from: float) -> tuple[int, int]:
        """(accepted, gated) counts of the entries from the newest back to t_from [s]."""
        n_acc = n_gated = 0
        for e in reversed(self._entries):
            if e.t < t_from:
                break
            if e.outcome == 'accepted':
                n_acc += 1
            elif e.outcome == 'gated':
                n_gated += 1
        return n_acc, n_gated

    def history(self) -> tuple[HistoryEntry, ...]:
        """Read-only copies of the entries, oldest first."""
        return tuple(HistoryEntry(t=e.t, kind=e.kind, outcome=e.outcome, d2=e.d2,
                                  x=None if e.x is None else
                                  np.array(e.x, dtype=float).reshape(3),
                                  P=None if e.P is None else
                                  np.array(e.P, dtype=float).reshape(3, 3),
                                  provisional=e.provisional)
                     for e in self._entries)
