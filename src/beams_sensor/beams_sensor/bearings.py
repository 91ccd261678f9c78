"""From the turret's capture stream to revolutions of bearings (no ROS).

The one path from edges to bearings, whoever produced the edges: a real turret's PIC driver on
``beams/edges``, the turret simulator of the sensor node, or the offline pipeline. It holds the
state a capture stream needs between messages:

- the **stream gate**: ticks that go back (a duplicated or late message), ticks that stop
  following the message stamps (a jump), and a stream that restarts after a silence (a driver
  restart resets its timer: decoding re-anchors);
- the **angle reference**: Φ is counted from the latest optical-switch zero reference with the
  ticks per turn *measured* between references (``motor.TurnRateEstimator``), so a slipping motor
  does not bias the bearings (BeAMS, Pierlot & Van Droogenbroeck, eq. 7 and 23: Φ_b, Φ_w from the
  window's edges); a reference that fits no whole number of turns re-anchors the decoder;
- the **decoder** (``decoder.EdgeStreamDecoder``: grouping, identification, statuses) and each
  beacon's **bearing variance** (``variance.bearing_variance``: eq. 22 bound + natural noise).

``feed`` turns one message's events into the detections it completes, as BEARINGS records (layout
``interfaces_py.layouts.BEARINGS``) batched by revolution: each batch stamped at its revolution's
zero reference, each record's ``time`` the instant of its window centre relative to that stamp. A
message may be a whole revolution or any part of one (the simulator sends what the ground truth
covers, every 20 ms): a detection goes out as soon as its window has closed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from interfaces_py import layouts

from .decoder import (STATUS_COLLISION, STATUS_INVALID, STATUS_OK, Detection,
                      EdgeStreamDecoder)
from .motor import TurnRateEstimator
from .turret import BIT_PERIOD_S, TICKS_PER_TURN, TIMER_HZ, ReceiverModel
from .variance import bearing_variance

_BEARINGS_DTYPE = layouts.BEARINGS.dtype
assert _BEARINGS_DTYPE.names == ('x', 'y', 'z', 'beacon_id', 'bearing', 'window', 'rising',
                                 'falling', 'variance', 'status', 'time')

STATUS_CODE = {'ok': layouts.STATUS_OK, 'collision': layouts.STATUS_COLLISION,
               'unknown': layouts.STATUS_UNKNOWN, 'invalid': layouts.STATUS_INVALID}


@dataclass(frozen=True)
class DecoderSettings:
    """The decoder's parameters (``decoder.EdgeStreamDecoder``), kept to rebuild it."""

    separation_bits: float = 4.0
    tolerance_bits: float = 0.4
    max_bad: int = 0
    min_votes: int = 1
    first_edge_slack_bits: float = 4.0
    min_checksums: int = 0


@dataclass(frozen=True)
class BearingBatch:
    """Detections of one revolution: BEARINGS records and the stamp [s] their ``time`` is from
    (the revolution's zero reference)."""

    records: np.ndarray
    stamp: float


class BearingsDecoder:
    """Capture events -> BEARINGS batches (see the module doc). Counters in ``counts``, dropped
    inputs by reason in ``drops`` (a ``{reason: n}`` dict), the ids decoded since the last
    ``take_seen()`` in ``seen``."""

    # Between consecutive messages the ticks must follow the stamps within this much [s]; after
    # RESTART_S without an accepted message the stream is taken as restarted.
    TICK_TOLERANCE_S = 0.25
    RESTART_S = 1.0

    def __init__(self, *, timer_hz: float = TIMER_HZ, ticks_per_turn: int = TICKS_PER_TURN,
                 bit_period_s: float = BIT_PERIOD_S, receiver: ReceiverModel = ReceiverModel(),
                 settings: DecoderSettings = DecoderSettings(), turn_rate_window: int = 8,
                 turn_rate_correction: bool = True) -> None:
        self.timer_hz, self.ticks_per_turn = float(timer_hz), int(ticks_per_turn)
        self.bit_period_s = float(bit_period_s)
        self.receiver = receiver
        self.settings = settings
        self.turn_rate_correction = turn_rate_correction
        self.turn_rate = TurnRateEstimator(self.ticks_per_turn, self.timer_hz,
                                           window=turn_rate_window)
        self.codes: dict[int, str] = {}
        self.variance: dict[int, float] = {}
        self.decoder = self._new_decoder()
        self.counts = {'edge_messages': 0, 'revolutions': 0, 'detections_ok': 0, 'collisions_rejected': 0,
                       'invalid_rejected': 0, 'unknown_groups': 0, 'edges_stream_restarts': 0,
                       'zero_reference_reanchors': 0}
        self.drops: dict[str, int] = {}
        self.seen: set[int] = set()
        self._zero_history: deque[int] = deque(maxlen=3)   # the latest references
        self.origin: int | None = None             # tick of the zero reference of angle 0
        self._anchor: tuple[float, float] | None = None   # (time, tick) for tick -> time
        self._last_tick: int | None = None
        self._last_rx: float | None = None         # clock of the last accepted message
        self._stream_anchor: tuple[float, int] | None = None

    # ---- configuration ----
    def _new_decoder(self) -> EdgeStreamDecoder:
        s = self.settings
        return EdgeStreamDecoder(self.codes, timer_hz=self.timer_hz,
                                 ticks_per_turn=self.ticks_per_turn,
                                 bit_period_s=self.bit_period_s,
                                 separation_bits=s.separation_bits,
                                 tolerance_bits=s.tolerance_bits, max_bad=s.max_bad,
                                 min_votes=s.min_votes,
                                 first_edge_slack_bits=s.first_edge_slack_bits,
                                 min_checksums=s.min_checksums)

    def bearing_variance(self, code: str) -> float:
        """The model variance [rad²] of a bearing of a beacon emitting ``code`` (ValueError if
        the model refuses the code)."""
        return bearing_variance(code, self.receiver, bit_period_s=self.bit_period_s,
                                timer_hz=self.timer_hz, ticks_per_turn=self.ticks_per_turn)

    def set_codes(self, codes: dict[int, str]) -> None:
        """The beacons to identify: {beacon id: code}."""
        variance = {bid: self.bearing_variance(code) for bid, code in codes.items()}
        self.codes, self.variance = dict(codes), variance
        self.decoder.set_codes(self.codes)

    @property
    def last_accepted_s(self) -> float | None:
        """The receiving clock [s] of the last message the stream gate accepted."""
        return self._last_rx

    @property
    def stream_state(self) -> tuple:
        """What the next message is judged against: (last tick, (stamp, tick) anchor of the last
        accepted message, angle origin tick); a refused message leaves it unchanged."""
        return (self._last_tick, self._stream_anchor, self.origin)

    # ---- the stream gate ----
    def _drop(self, reason: str, n: int = 1) -> None:
        self.drops[reason] = self.drops.get(reason, 0) + n

    def accept(self, ticks: np.ndarray, kinds: np.ndarray, stamp: float,
               now: float) -> str | None:
        """Check one message's ticks (int64, increasing) against the stream so far; None if it
        is accepted, else the reason it is dropped ('out_of_order', 'tick_jump': drops of the
        edges input, the node counts them as 'edges.dropped.<reason>').
        ``now``: the receiving clock [s]; a silence longer than RESTART_S is a restart."""
        zeros = ticks[kinds == layouts.EDGE_ZERO_REFERENCE]
        ref_tick = int(zeros[0] if zeros.size else ticks[0])    # the event header.stamp dates
        restarted = self._last_rx is None or now - self._last_rx > self.RESTART_S
        if not restarted:
            if self._last_tick is not None and ticks[0] < self._last_tick:
                return 'out_of_order'
            t_a, tick_a = self._stream_anchor
            lag = (ref_tick - tick_a) / self.timer_hz - (stamp - t_a)
            if abs(lag) > self.TICK_TOLERANCE_S:
                return 'tick_jump'
        elif self._last_tick is not None and ticks[0] < self._last_tick:
            self.counts['edges_stream_restarts'] += 1
            self.origin = None
            self._zero_history.clear()
            self._last_tick = None
            self.decoder = self._new_decoder()
        self._last_rx = now
        self._stream_anchor = (stamp, ref_tick)
        return None

    # ---- decoding ----
    def feed(self, events: np.ndarray, stamp: float, *,
             until_tick: int | None = None) -> list[BearingBatch]:
        """Decode one message's events (EDGES records, ticks in increasing order) stamped at
        ``stamp`` (the time of its first zero reference, else of its first event). Returns the
        detections completed by this message, one batch per revolution they belong to (usually
        one; none before the first zero reference or while a window is still open).
        ``until_tick``: the capture is known to be complete up to this tick (an end-of-batch
        event in the message says the same; without either, a live stream only knows its last
        event and a window closes at the next message)."""
        # a message is a few dozen events: Python lists (numpy's per-call cost would dominate)
        ticks = events['tick'].astype(np.int64).tolist()
        kinds = events['kind'].tolist()
        self.counts['edge_messages'] += 1
        marks = [t for t, k in zip(ticks, kinds) if k == layouts.EDGE_END_OF_BATCH]
        if marks:                    # the driver says the capture is complete up to there
            until_tick = max(max(marks), until_tick if until_tick is not None else 0)
        if not ticks and until_tick is None:
            return []
        if ticks:
            self._last_tick = ticks[-1]
            zeros = [t for t, k in zip(ticks, kinds) if k == layouts.EDGE_ZERO_REFERENCE]
            self._anchor = (float(stamp), float(zeros[0] if zeros else ticks[0]))
            for z in zeros:
                self._zero_reference(z)
        origin = self.origin
        captured = kinds.count(layouts.EDGE_CAPTURE)
        edges = []
        if origin is not None and captured:
            edges = [(t - origin, lv) for t, k, lv in zip(ticks, kinds, events['level'].tolist())
                     if k == layouts.EDGE_CAPTURE and t >= origin]
        lost = captured - len(edges)
        if lost:
            self._drop('before_zero_reference', lost)
        if origin is None or self._anchor is None:
            return []
        end = max(ticks[-1] if ticks else 0, int(until_tick) if until_tick is not None else 0)
        dets = self.decoder.feed(edges, now_tick=end - origin)
        return self._batches(dets)

    def flush(self) -> list[BearingBatch]:
        """The detection still open (end of a stream)."""
        dets = self.decoder.flush()
        if not dets or self._anchor is None:
            return []
        return self._batches(dets)

    def _batches(self, dets: list[Detection]) -> list[BearingBatch]:
        """``dets`` grouped by the revolution they were measured in (the latest zero reference
        before the window centre), each batch stamped at that reference's instant."""
        if not dets:
            return []
        refs = sorted(self._zero_history)
        t_a, tick_a = self._anchor
        groups: dict[int, list[Detection]] = {}
        for det in dets:
            mid = det.mid_tick + self.origin
            ref = max((z for z in refs if z <= mid), default=refs[0] if refs else self.origin)
            groups.setdefault(int(ref), []).append(det)
        out = []
        for ref, group in sorted(groups.items()):
            stamp = t_a + (ref - tick_a) / self.timer_hz
            out.append(BearingBatch(self.records(group, stamp), stamp))
        return out

    def _zero_reference(self, z: int) -> None:
        self.counts['revolutions'] += 1
        # Angles come from the latest reference and the measured ticks per turn; only a
        # reference that fits no whole number of measured turns (the stream jumped) re-anchors.
        self._zero_history.append(z)
        if self.origin is None:          # first reference, or the stream restarted
            self.turn_rate.reset()
        if self.origin is None or not self.turn_rate.fits(z):
            if self.origin is not None:
                self.counts['zero_reference_reanchors'] += 1
                self.decoder = self._new_decoder()
            self.origin = z
        self.turn_rate.add(z)

    def records(self, dets: list[Detection], stamp: float) -> np.ndarray:
        """BEARINGS records of ``dets`` (ticks from ``origin``), times relative to ``stamp``."""
        origin = self.origin if self.origin is not None else 0
        measured = self.turn_rate.started and self.origin is not None   # else: nominal angles
        corrected = self.turn_rate_correction
        worst = max(self.variance.values(), default=math.nan)
        anchor = self._anchor
        rows = []
        for det in dets:
            bid = det.beacon_id if det.beacon_id is not None else -1
            if measured:        # Φ_b, Φ_w from the measured ticks per turn (_angles)
                bearing = self.turn_rate.angle(det.mid_tick + self.origin, corrected)
                window = self.turn_rate.span(det.falling_tick - det.rising_tick, corrected)
            else:
                bearing, window = det.bearing, det.window
            if anchor is not None:
                t_a, tick_a = anchor
                time = t_a + (det.mid_tick + origin - tick_a) / self.timer_hz - stamp
            else:
                time = 0.0
            # (the BEARINGS field order: x, y, z, beacon_id, bearing, window, rising, falling,
            # variance, status, time)
            rows.append((math.cos(bearing), math.sin(bearing), 0.0, bid, bearing, window,
                         det.rising_tick + origin, det.falling_tick + origin,
                         self.variance.get(bid, worst) if det.status == STATUS_OK else worst,
                         STATUS_CODE[det.status], time))
            if det.status == STATUS_OK:
                self.counts['detections_ok'] += 1
                self.seen.add(bid)
            elif det.status == STATUS_COLLISION:     # overlapping beacons
                self.counts['collisions_rejected'] += 1
            elif det.status == STATUS_INVALID:       # one code, bad durations
                self.counts['invalid_rejected'] += 1
            else:
                self.counts['unknown_groups'] += 1
        return np.array(rows, dtype=_BEARINGS_DTYPE) if rows else layouts.BEARINGS.empty(0)

    def take_seen(self) -> list[int]:
        """The beacon ids decoded since the last call, sorted."""
        seen, self.seen = sorted(self.seen), set()
        return seen
