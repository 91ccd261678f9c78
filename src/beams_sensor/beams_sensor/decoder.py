"""BeAMS edge decoder: capture stream -> beacon detections (Section IV-C/D).

Pure module (numpy only). It works on a real turret's capture stream: ``(tick, level)`` pairs, the
ticks being absolute timer counts from an optical-switch zero reference (tick 0 = angle 0, so the
angle of tick n is 2π·(n mod ticks_per_turn)/ticks_per_turn and a window may straddle a turn).

Algorithm
1. Grouping (timeout strategy, Section IV-D): a group of edges ends when the receiver output has
   stayed low for more than ``separation_bits`` bit durations (4 bits = 77 ticks = 0.44°); the
   separation between beacons is much larger than any gap inside a code.
2. Φ_r is the first rising edge of the group, Φ_f its last falling edge; Φ_b = (Φ_r + Φ_f)/2
   (eq. 5, 7) and Φ_w = Φ_f − Φ_r (eq. 23).
3. Identification: every burst and gap duration is classified into a whole number of bits (with a
   tolerance for jitter). The first and last bursts are cut by the window, so only their maximum
   length is checked. Each complete (gap, burst, gap) and (burst, gap, burst) triple is looked up in
   the code family; a triple found in exactly one code votes for that code, a triple found in none
   (or a duration that fits no code) is a *bad duration*. As in the paper, the decoder simply counts
   codes and bad durations per group, and keeps the two apart ("adds (in counters) the number of
   different codes it sees, as well as bad durations", Pierlot & Van Droogenbroeck, BeAMS, IV-D):
   - ``ok``: votes for exactly one code, no more than ``max_bad`` bad durations, at least
     ``min_votes`` votes and ``min_checksums`` checksums (below);
   - ``collision``: votes for several codes (compound signal of several beacons, Fig. 11) or a
     burst longer than any run of the family (the merged carriers of overlapping beacons);
   - ``invalid``: one code only, but more than ``max_bad`` bad durations (a corrupted signal:
     noise, a missed edge, a partial overlap that left one code readable);
   - ``unknown``: nothing matches any code (noise, reflections, a too short window), or too few
     votes / checksums.
   Only ``ok`` is ever a valid bearing.
4. Checksum (optional, ``min_checksums`` >= 1): the paper's codes C_i = 1^i 0 1^(2Nc-i) 0 (eq. 6)
   carry a checksum, the second burst making the number of ones 2·Nc; a *checksum* is a
   (burst, gap, burst) triple of two complete bursts of the voted code (for eq. 6: two bursts
   summing to 2·Nc). The default (0) accepts a single (gap, burst, gap) match; ``min_checksums``
   = k asks for k checksums, i.e. the code seen repeatedly in the window (Section V-A: "we use a
   checksum and we want to see the code many times"). One checksum needs a window of 4·Nc + 3
   bits in the worst phase (23 for Nc = 5), each further one about Nc + 1 more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np

STATUS_OK, STATUS_COLLISION, STATUS_UNKNOWN, STATUS_INVALID = ('ok', 'collision', 'unknown',
                                                               'invalid')
#: Index = the integer status of :class:`GroupClassification` and of the BEARINGS layout.
STATUS_NAMES = (STATUS_OK, STATUS_COLLISION, STATUS_UNKNOWN, STATUS_INVALID)

_NONE, _AMBIGUOUS = -1, -2


@dataclass(frozen=True)
class Detection:
    """One edge group: a beacon seen through the angular window.

    ``rising_tick``/``falling_tick`` are the timer ticks of the first rising and last falling edge
    (from the zero reference); ``bearing`` [rad, [0, 2π)] the window centre Φ_b; ``window`` [rad]
    Φ_w; ``votes`` maps beacon id to the number of code triples that matched it.
    """

    beacon_id: int | None
    status: str
    rising_tick: int
    falling_tick: int
    bearing: float
    window: float
    n_edges: int = 0
    bad_durations: int = 0
    votes: Mapping[int, int] = field(default_factory=dict)

    @property
    def mid_tick(self) -> float:
        return 0.5 * (self.rising_tick + self.falling_tick)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK


def _runs(code: str) -> list[tuple[int, int]]:
    """Cyclic runs (level, length) of a code with both symbols, starting with a burst."""
    n = len(code)
    s = next(k for k in range(n) if code[k] == '1' and code[k - 1] == '0')
    rot = code[s:] + code[:s]
    out: list[tuple[int, int]] = []
    for ch in rot:
        lvl = int(ch)
        if out and out[-1][0] == lvl:
            out[-1] = (lvl, out[-1][1] + 1)
        else:
            out.append((lvl, 1))
    return out


class CodeBook:
    """Lookup tables of a code family for the vectorised classifier.

    ``codes`` maps beacon id -> code string. Durations are classified in whole bits 1..C−1
    (class 0 = fits no whole number of bits within ``tolerance_bits``, or too long).
    """

    def __init__(self, codes: Mapping[int, str], *, bit_ticks: float,
                 tolerance_bits: float = 0.4, first_edge_slack_bits: float = 4.0) -> None:
        if not isinstance(codes, Mapping):
            raise ValueError('codes must be a mapping {beacon_id: code string}')
        if not 0 < tolerance_bits < 0.5:
            raise ValueError(f'tolerance_bits must be in (0, 0.5), got {tolerance_bits}')
        if not bit_ticks > 0:
            raise ValueError(f'bit period must be > 0 ticks, got {bit_ticks}')
        self.ids: list[int] = []
        self.codes: list[str] = []
        for bid, code in codes.items():
            if not isinstance(code, str) or not code or set(code) - {'0', '1'} or '1' not in code:
                raise ValueError(f'codes[{bid!r}] must be a 0/1 string with at least one 1, '
                                 f'got {code!r}')
            self.ids.append(int(bid))
            self.codes.append(code)
        if not first_edge_slack_bits >= 0:
            raise ValueError(f'first_edge_slack_bits must be >= 0, got {first_edge_slack_bits}')
        self.bit_ticks = float(bit_ticks)
        self.tolerance_bits = float(tolerance_bits)
        # The first rising edge follows a silence, so the receiver's AGC makes it much noisier
        # (Section VII-E): the first, cut burst may look longer than any run by that much.
        self.first_edge_slack_bits = float(first_edge_slack_bits)
        runs = {k: _runs(c) for k, c in enumerate(self.codes) if '0' in c}
        constant = [k for k, c in enumerate(self.codes) if '0' not in c]
        self.constant_index = constant[0] if len(constant) == 1 else (_AMBIGUOUS if constant
                                                                      else _NONE)
        longest = max((ln for r in runs.values() for _, ln in r), default=1)
        if longest > 62:
            raise ValueError(f'codes hold a run of {longest} bits; at most 62 are supported')
        self.n_classes = C = longest + 2
        self.max_burst_bits = max((ln for r in runs.values() for lv, ln in r if lv == 1),
                                  default=0)
        self.valid_burst = np.zeros(C, dtype=bool)
        self.valid_gap = np.zeros(C, dtype=bool)
        table_gbg = {}   # (gap, burst, gap) -> set of code indices
        table_bgb = {}   # (burst, gap, burst)
        for k, r in runs.items():
            m = len(r)
            for j, (lvl, ln) in enumerate(r):
                (self.valid_burst if lvl else self.valid_gap)[ln] = True
                key = (r[j - 1][1], ln, r[(j + 1) % m][1])
                (table_gbg if lvl else table_bgb).setdefault(key, set()).add(k)
        self.table_gbg = self._dense(table_gbg)
        self.table_bgb = self._dense(table_bgb)
        # the same tables as Python lists (classify_group: one group at a time, on ints)
        self._lists = (self.table_gbg.tolist(), self.table_bgb.tolist(),
                       self.valid_gap.tolist(), self.valid_burst.tolist())

    def _dense(self, table: dict) -> np.ndarray:
        C = self.n_classes
        out = np.full(C ** 3, _NONE, dtype=np.int16)
        for (a, b, c), ks in table.items():
            out[(a * C + b) * C + c] = next(iter(ks)) if len(ks) == 1 else _AMBIGUOUS
        return out

    def classify(self, durations: np.ndarray) -> np.ndarray:
        """Whole number of bits of each duration [ticks]; 0 when it fits none (bad duration)."""
        n = np.rint(durations / self.bit_ticks)
        good = (n >= 1) & (n < self.n_classes) & \
            (np.abs(durations - n * self.bit_ticks) <= self.tolerance_bits * self.bit_ticks)
        return np.where(good, n, 0).astype(np.int64)


@dataclass
class GroupClassification:
    """Vectorised result for G groups."""

    status: np.ndarray        # int8: 0 ok, 1 collision, 2 unknown, 3 invalid
    code_index: np.ndarray    # int64 index into CodeBook.ids, −1 if none
    votes: np.ndarray         # (G, n_codes)
    bad: np.ndarray           # (G,)
    checksums: np.ndarray | None = None   # (G, n_codes): (burst, gap, burst) matches


def classify_groups(rise: np.ndarray, fall: np.ndarray, n_bursts: np.ndarray, book: CodeBook, *,
                    max_bad: int = 0, min_votes: int = 1, min_checksums: int = 0,
                    extra_bad: np.ndarray | None = None) -> GroupClassification:
    """Identify G edge groups at once. ``rise``/``fall`` are (G, K) ticks of each group's bursts
    (valid for k < n_bursts), in time order. Same logic for the stream decoder and the Table II
    batch path (module docstring: statuses, checksum)."""
    rise = np.asarray(rise, dtype=float)
    fall = np.asarray(fall, dtype=float)
    nb = np.asarray(n_bursts, dtype=np.int64)
    G = nb.size
    K = rise.shape[1] if rise.ndim == 2 else 0
    n_codes = len(book.ids)
    votes = np.zeros((G, n_codes), dtype=np.int64)
    checks = np.zeros((G, n_codes), dtype=np.int64)
    bad = (np.zeros(G, dtype=np.int64) if extra_bad is None
           else np.asarray(extra_bad, np.int64).copy())
    if G == 0:
        return GroupClassification(np.zeros(0, np.int8), np.zeros(0, np.int64), votes, bad,
                                   checks)
    # Column-major work: (K, G) arrays, so the per-group sums run over contiguous rows.
    rise, fall = np.ascontiguousarray(rise.T), np.ascontiguousarray(fall.T)
    col = np.arange(K)[:, None]
    nbr = nb[None, :]
    valid_b = col < nbr
    burst = fall - rise
    burst[~valid_b] = 0.0
    if K > 1:
        valid_g = col[:-1] < (nbr - 1)
        gap = rise[1:] - fall[:-1]
        gap[~valid_g] = 0.0
    else:
        gap = np.zeros((0, G))
        valid_g = np.zeros((0, G), dtype=bool)
    cb = _classes(burst, book)
    cg = _classes(gap, book)
    interior = valid_b & (col >= 1) & (col <= nbr - 2)
    two = nb >= 2
    # Durations that fit no code of the family.
    bad += (valid_g & ~book.valid_gap[cg]).sum(axis=0)
    bad += (interior & ~book.valid_burst[cb]).sum(axis=0)
    # Bursts longer than any run of the family: carriers of several beacons merged (OR).
    too_long = (book.max_burst_bits + book.tolerance_bits) * book.bit_ticks
    rows = np.arange(G)
    if K:
        last_burst = burst[np.maximum(nb - 1, 0), rows]
        long_cut = (two & (last_burst > too_long)).astype(np.int64) + \
            (two & (burst[0] > too_long + book.first_edge_slack_bits * book.bit_ticks))
    else:
        long_cut = np.zeros(G, dtype=np.int64)
    long_b = long_cut + (interior & (burst > too_long)).sum(axis=0)  # interior: already bad
    if book.constant_index >= 0:
        long_cut[:] = 0    # a constant-carrier code has no maximum burst
        long_b[:] = 0
    bad += long_cut
    C = book.n_classes
    if K >= 3:
        # (gap, burst, gap) around every complete burst k = 1..nb−2 (class 0: a bad duration,
        # already counted, never a vote).
        key = (cg[:-1] * C + cb[1:-1]) * C + cg[1:]
        m = interior[1:-1] & (cg[:-1] > 0) & (cb[1:-1] > 0) & (cg[1:] > 0)
        _vote(book.table_gbg[key], m, votes, bad)
        # (burst, gap, burst) around every gap k = 1..nb−3 between two complete bursts.
        if K >= 4:
            key2 = (cb[1:-2] * C + cg[1:-1]) * C + cb[2:-1]
            m2 = interior[1:-2] & interior[2:-1] & (cb[1:-2] > 0) & (cg[1:-1] > 0) & \
                (cb[2:-1] > 0)
            _vote(book.table_bgb[key2], m2, votes, bad, checks)
    if book.constant_index >= 0:
        # A single unbroken burst is the constant carrier (test code C_k).
        votes[:, book.constant_index] += (nb == 1)
    n_voted = np.count_nonzero(votes, axis=1) if n_codes > 1 else (votes[:, 0] > 0).astype(
        np.int64) if n_codes else np.zeros(G, dtype=np.int64)
    best = np.where(n_voted > 0, np.argmax(votes, axis=1), -1) if n_codes else \
        np.full(G, -1, dtype=np.int64)
    status = np.full(G, 2, dtype=np.int8)
    one = n_voted == 1
    checked = checks[rows, np.maximum(best, 0)] >= min_checksums if n_codes else \
        np.zeros(G, dtype=bool)
    status[one & (bad <= max_bad) & (votes.max(axis=1, initial=0) >= min_votes) & checked] = 0
    status[one & (bad > max_bad)] = 3                   # one code, bad durations: invalid
    status[(n_voted >= 2) | (long_b > 0)] = 1           # several codes or merged carriers
    return GroupClassification(status, best, votes, bad, checks)


def _classes(durations: np.ndarray, book: CodeBook) -> np.ndarray:
    """:meth:`CodeBook.classify` as int32 (the classes index the lookup tables)."""
    n = np.rint(durations / book.bit_ticks)
    good = (n >= 1) & (n < book.n_classes) & \
        (np.abs(durations - n * book.bit_ticks) <= book.tolerance_bits * book.bit_ticks)
    n[~good] = 0
    return n.astype(np.int32)


def _vote(found: np.ndarray, use: np.ndarray, votes: np.ndarray, bad: np.ndarray,
          checks: np.ndarray | None = None) -> None:
    """Count the looked-up triples (``found``, ``use``: (K', G)): a vote per group and code for
    a match in one code, a bad duration for a triple in no code (ambiguous: neither)."""
    bad += (use & (found == _NONE)).sum(axis=0)
    G, n_codes = votes.shape
    if n_codes == 1:
        hits = (use & (found == 0)).sum(axis=0)[:, None]
    else:
        flat = np.where(use & (found >= 0), found * G + np.arange(G)[None, :], -1)
        flat = flat[flat >= 0]
        hits = np.bincount(flat, minlength=G * n_codes).reshape(n_codes, G).T
    votes += hits
    if checks is not None:
        checks += hits


def classify_group(bursts: list[tuple[int, int]], book: CodeBook, *, max_bad: int = 0,
                   min_votes: int = 1, min_checksums: int = 0, extra_bad: int = 0
                   ) -> tuple[int, int, list[int], int, list[int]]:
    """:func:`classify_groups` of one group, on Python numbers: ``bursts`` the (rise, fall)
    ticks of its bursts in time order. Returns (status, code index, votes per code, bad
    durations, checksums per code), the values of that group's row there (the stream decoder
    closes a group or two at a time: numpy's per-call cost would dominate)."""
    table_gbg, table_bgb, valid_gap, valid_burst = book._lists
    bit = book.bit_ticks
    tol = book.tolerance_bits * bit
    C = book.n_classes
    nb = len(bursts)
    n_codes = len(book.ids)
    votes = [0] * n_codes
    checks = [0] * n_codes
    bad = int(extra_bad)

    burst = [float(f - r) for r, f in bursts]
    gap = [float(bursts[k + 1][0] - bursts[k][1]) for k in range(nb - 1)]
    # _classes / CodeBook.classify: whole bits (round half to even, as np.rint), 0 = none
    cb = [n if 1 <= n < C and abs(d - n * bit) <= tol else 0
          for d, n in zip(burst, [round(d / bit) for d in burst])]
    cg = [n if 1 <= n < C and abs(d - n * bit) <= tol else 0
          for d, n in zip(gap, [round(d / bit) for d in gap])]
    bad += sum(not valid_gap[c] for c in cg)
    bad += sum(not valid_burst[cb[k]] for k in range(1, nb - 1))
    too_long = (book.max_burst_bits + book.tolerance_bits) * bit
    long_cut = 0
    if nb >= 2:
        long_cut = int(burst[nb - 1] > too_long) + int(
            burst[0] > too_long + book.first_edge_slack_bits * bit)
    long_b = long_cut + sum(burst[k] > too_long for k in range(1, nb - 1))
    if book.constant_index >= 0:
        long_cut = long_b = 0
    bad += long_cut

    def vote(found: int, check: bool) -> None:
        nonlocal bad
        if found == _NONE:
            bad += 1
        elif found >= 0 and (n_codes > 1 or found == 0):
            votes[found] += 1
            if check:
                checks[found] += 1

    for k in range(1, nb - 1):            # (gap, burst, gap) around every complete burst
        if cg[k - 1] > 0 and cb[k] > 0 and cg[k] > 0:
            vote(table_gbg[(cg[k - 1] * C + cb[k]) * C + cg[k]], False)
    for k in range(1, nb - 2):            # (burst, gap, burst) between two complete bursts
        if cb[k] > 0 and cg[k] > 0 and cb[k + 1] > 0:
            vote(table_bgb[(cb[k] * C + cg[k]) * C + cb[k + 1]], True)
    if book.constant_index >= 0 and nb == 1:
        votes[book.constant_index] += 1
    n_voted = sum(v != 0 for v in votes)
    best = votes.index(max(votes)) if n_voted > 0 else -1
    status = 2
    one = n_voted == 1
    checked = n_codes > 0 and checks[max(best, 0)] >= min_checksums
    if one and bad <= max_bad and max(votes, default=0) >= min_votes and checked:
        status = 0
    if one and bad > max_bad:
        status = 3                                       # one code, bad durations: invalid
    if n_voted >= 2 or long_b > 0:
        status = 1                                       # several codes or merged carriers
    return status, best, votes, bad, checks


class EdgeStreamDecoder:
    """Incremental decoder for a continuous capture stream (the sensor node's path).

    Feed edges in tick order with :meth:`feed`; it returns the detections of the groups that the
    timeout has closed. :meth:`flush` closes the pending group at the end of a finite stream.
    """

    def __init__(self, codes: Mapping[int, str], *, timer_hz: float = 625_000,
                 ticks_per_turn: int = 62_400, bit_period_s: float = 30.8e-6,
                 separation_bits: float = 4, tolerance_bits: float = 0.4, max_bad: int = 0,
                 min_votes: int = 1, first_edge_slack_bits: float = 4.0,
                 min_checksums: int = 0) -> None:
        if not timer_hz > 0:
            raise ValueError(f'timer_hz must be > 0, got {timer_hz}')
        if int(ticks_per_turn) != ticks_per_turn or ticks_per_turn <= 0:
            raise ValueError(f'ticks_per_turn must be a positive integer, got {ticks_per_turn}')
        if not bit_period_s > 0:
            raise ValueError(f'bit_period_s must be > 0, got {bit_period_s}')
        if not separation_bits > 1:
            raise ValueError(f'separation_bits must be > 1 bit, got {separation_bits}')
        if int(max_bad) != max_bad or max_bad < 0:
            raise ValueError(f'max_bad must be a non-negative integer, got {max_bad}')
        if int(min_votes) != min_votes or min_votes < 1:
            raise ValueError(f'min_votes must be an integer >= 1, got {min_votes}')
        _check_min_checksums(min_checksums)
        self.timer_hz = float(timer_hz)
        self.ticks_per_turn = int(ticks_per_turn)
        self.bit_ticks = bit_period_s * timer_hz
        self.separation = separation_bits * self.bit_ticks
        self.tolerance_bits = tolerance_bits
        self.first_edge_slack_bits = first_edge_slack_bits
        self.max_bad = int(max_bad)
        self.min_votes = int(min_votes)
        self.min_checksums = int(min_checksums)
        self.set_codes(codes)
        self._last_tick: int | None = None
        self._level = 0
        self._started = False
        self._rise: int | None = None
        self._bursts: list[tuple[int, int]] = []
        self._extra_bad = 0
        self._closed: list[tuple[list[tuple[int, int]], int]] = []

    def set_codes(self, codes: Mapping[int, str]) -> None:
        """Replace the code family (e.g. a beacon appeared); pending groups use the new one."""
        self.book = CodeBook(codes, bit_ticks=self.bit_ticks, tolerance_bits=self.tolerance_bits,
                             first_edge_slack_bits=self.first_edge_slack_bits)

    @property
    def pending(self) -> bool:
        return bool(self._bursts) or self._rise is not None

    def _close(self) -> None:
        if self._bursts:
            self._closed.append((self._bursts, self._extra_bad))
        self._bursts, self._extra_bad = [], 0

    def _push(self, tick: int, level: int) -> None:
        if self._last_tick is not None and tick < self._last_tick:
            raise ValueError(f'edges must be in tick order: tick {tick} after {self._last_tick}')
        if level not in (0, 1):
            raise ValueError(f'edge level must be 0 or 1, got {level!r} at tick {tick}')
        if not self._started:
            self._started = True
            if level == 0:            # stream starts inside a burst: its group is incomplete
                self._last_tick, self._level = tick, 0
                return
        self._last_tick = tick
        if level == self._level:      # a missed capture: the signal is inconsistent
            if self._bursts or self._rise is not None:
                self._extra_bad += 1
            return
        self._level = level
        if level == 1:
            if self._bursts and tick - self._bursts[-1][1] > self.separation:
                self._close()
            self._rise = tick
        else:
            if self._rise is not None:
                self._bursts.append((self._rise, tick))
            self._rise = None

    def feed(self, edges: Iterable[tuple[int, int]], *,
             now_tick: int | None = None) -> list[Detection]:
        """Add edges (tick order); return detections of the groups closed so far. ``now_tick``
        (the current timer value) also closes a group whose timeout has expired without edges."""
        push = self._push
        for tick, level in edges:
            if type(tick) is int and type(level) is int:    # the common case: checked ints
                push(tick, level)
            else:
                push(_as_int(tick, 'tick'), _as_int(level, 'level'))
        if now_tick is not None and self._bursts and self._rise is None \
                and now_tick - self._bursts[-1][1] > self.separation:
            self._close()
        return self._emit()

    def flush(self) -> list[Detection]:
        """End of a finite stream: close the pending group (an unfinished burst is dropped)."""
        self._rise = None
        self._close()
        return self._emit()

    def _emit(self) -> list[Detection]:
        if not self._closed:
            return []
        groups, self._closed = self._closed, []
        book = self.book
        kw = dict(max_bad=self.max_bad, min_votes=self.min_votes,
                  min_checksums=self.min_checksums)
        if len(groups) > 8:
            # a whole stream at once (decode_edges): the vectorised form (the same rows)
            G, K = len(groups), max(len(g) for g, _ in groups)
            rise, fall = np.zeros((G, K)), np.zeros((G, K))
            for i, (g, _) in enumerate(groups):
                arr = np.asarray(g, dtype=float)
                rise[i, :len(g)], fall[i, :len(g)] = arr[:, 0], arr[:, 1]
            res = classify_groups(rise, fall, np.array([len(g) for g, _ in groups]), book,
                                  extra_bad=np.array([x for _, x in groups]), **kw)
            rows = zip(res.status.tolist(), res.code_index.tolist(), res.votes.tolist(),
                       res.bad.tolist())
        else:
            rows = (classify_group(g, book, extra_bad=extra, **kw)[:4] for g, extra in groups)
        out = []
        for (g, _), (status, best, votes, bad) in zip(groups, rows):
            r, f = g[0][0], g[-1][1]
            st = STATUS_NAMES[status]
            bid = book.ids[best] if st == STATUS_OK else None
            out.append(Detection(bid, st, r, f, self.bearing_of(r, f), self.window_of(r, f),
                                 2 * len(g), bad,
                                 {book.ids[k]: v for k, v in enumerate(votes) if v}))
        return out

    def bearing_of(self, rising_tick: float, falling_tick: float) -> float:
        """Φ_b = (Φ_r + Φ_f)/2 (eq. 7) in [0, 2π); works across a turn boundary."""
        mid = 0.5 * (rising_tick + falling_tick)
        return 2 * math.pi * (mid % self.ticks_per_turn) / self.ticks_per_turn

    def window_of(self, rising_tick: float, falling_tick: float) -> float:
        """Φ_w = Φ_f − Φ_r (eq. 23) [rad]."""
        return 2 * math.pi * (falling_tick - rising_tick) / self.ticks_per_turn


def _check_min_checksums(v) -> None:
    if isinstance(v, bool) or int(v) != v or v < 0:
        raise ValueError(f'min_checksums must be an integer >= 0, got {v}')


def _as_int(v, name: str) -> int:
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f'edge {name} must be an integer, got {v!r}')
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer():
        return int(v)
    raise ValueError(f'edge {name} must be an integer, got {v!r}')


def decode_edges(edges: Iterable[tuple[int, int]], codes: Mapping[int, str], *,
                 timer_hz: float = 625_000, ticks_per_turn: int = 62_400,
                 bit_period_s: float = 30.8e-6, separation_bits: float = 4,
                 tolerance_bits: float = 0.4, max_bad: int = 0,
                 min_votes: int = 1, min_checksums: int = 0) -> list[Detection]:
    """Decode a finite capture stream into detections (one per edge group), in time order.

    ``edges``: ``(tick, level)`` pairs in tick order, ticks counted from an optical-switch zero
    reference, level = receiver output after the edge (1 = carrier). ``codes``: {beacon_id: code}.
    A group cut by the start of the stream (first edge falling) or by its end (last edge rising)
    is incomplete and dropped. See the module docstring for the algorithm.
    """
    dec = EdgeStreamDecoder(codes, timer_hz=timer_hz, ticks_per_turn=ticks_per_turn,
                            bit_period_s=bit_period_s, separation_bits=separation_bits,
                            tolerance_bits=tolerance_bits, max_bad=max_bad, min_votes=min_votes,
                            min_checksums=min_checksums)
    if isinstance(edges, np.ndarray):
        edges = edges.tolist()
    return dec.feed(edges) + dec.flush()


def decode_batch(rise_ticks: np.ndarray, fall_ticks: np.ndarray, n_bursts: np.ndarray,
                 codes: Mapping[int, str], *, timer_hz: float = 625_000,
                 ticks_per_turn: int = 62_400, bit_period_s: float = 30.8e-6,
                 tolerance_bits: float = 0.4, max_bad: int = 0, min_votes: int = 1,
                 min_checksums: int = 0) -> tuple[GroupClassification, np.ndarray, np.ndarray]:
    """Vectorised decoding of G already-grouped windows (Table II batch path).

    Returns (classification, bearing [rad], window [rad]) with the same formulas as the stream
    decoder. Rows with no burst get status unknown and NaN angles.
    """
    book = CodeBook(codes, bit_ticks=bit_period_s * timer_hz, tolerance_bits=tolerance_bits)
    nb = np.asarray(n_bursts, dtype=np.int64)
    _check_min_checksums(min_checksums)
    res = classify_groups(rise_ticks, fall_ticks, nb, book, max_bad=max_bad, min_votes=min_votes,
                          min_checksums=min_checksums)
    G = nb.size
    has = nb > 0
    r = np.full(G, np.nan)
    f = np.full(G, np.nan)
    r[has] = np.asarray(rise_ticks, dtype=float)[has, 0]
    f[has] = np.take_along_axis(np.asarray(fall_ticks, dtype=float)[has],
                                (nb[has] - 1)[:, None], axis=1)[:, 0]
    res.status[~has] = 2
    mid = 0.5 * (r + f)
    bearing = 2 * math.pi * np.mod(mid, ticks_per_turn) / ticks_per_turn
    window = 2 * math.pi * (f - r) / ticks_per_turn
    return res, bearing, window

