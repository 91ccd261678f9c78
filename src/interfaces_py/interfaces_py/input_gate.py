"""The one input gate: the checks every node applies to an incoming sensor message (no ROS).

Every message a node subscribes to passes the same checks, in this order; the first that fails
names the reason it is dropped under (one vocabulary for every node, ``REASONS``):

1. **decode** — the record layout (``pointcloud.unpack``) or the pose conversion
   (``conversions.odometry_to_pose2d`` ...). A ``LayoutError`` is ``'malformed'`` (a missing or
   mistyped field, truncated or oversized data, a non-unit quaternion), except for a pose: NaN/Inf
   is ``'nonfinite'``, a position beyond ``checks.MAX_COORDINATE_M`` ``'out_of_range'``;
2. **frame** — ``header.frame_id`` (and an Odometry's ``child_frame_id``) not among the accepted
   ones: ``'wrong_frame'``;
3. **stamp window** against the node clock — ahead by more than ``max_future_s``:
   ``'future_stamp'``; older than ``max_age_s``: ``'stale_stamp'`` (either bound may be None:
   a latched beacon map is stamped when its beacon started, an old stamp is normal);
4. **empty batch** (record batches): ``'empty_batch'``;
5. **finite values**, per record: each record holding NaN/Inf in a float field is removed and
   counted ``'nonfinite_record'`` (one count per record); a batch left empty is dropped with it;
6. **duplicate** — the same stamp and bytes as one of the last ``duplicates`` accepted messages
   (re-sent by a driver, a bridge or a bag): ``'duplicate'``;
7. **order** — a stamp before (``order='increasing'``: not after) the last accepted one:
   ``'out_of_order'``.

What a check of the content needs beyond these (ids in a map, variances, covariances, the
continuity of a tick counter) belongs to the core that consumes the records; it reports its
drops with the same ``Drop`` type. ``DropLedger`` counts them per input, and renders the
``/diagnostics`` keys of every node in one scheme: ``<input>.dropped.<reason>`` and
``<input>.dropped_total``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from .diagnostics import DropCounter
from .errors import LayoutError
from .pointcloud import nonfinite_fields, unpack

# The reasons of the gate's own checks, in check order (content checks add their own).
MALFORMED = 'malformed'
NONFINITE = 'nonfinite'              # a pose message with NaN/Inf
OUT_OF_RANGE = 'out_of_range'        # a pose beyond checks.MAX_COORDINATE_M
WRONG_FRAME = 'wrong_frame'
FUTURE_STAMP = 'future_stamp'
STALE_STAMP = 'stale_stamp'
EMPTY_BATCH = 'empty_batch'
NONFINITE_RECORD = 'nonfinite_record'
DUPLICATE = 'duplicate'
OUT_OF_ORDER = 'out_of_order'
REASONS = (MALFORMED, NONFINITE, OUT_OF_RANGE, WRONG_FRAME, FUTURE_STAMP, STALE_STAMP,
           EMPTY_BATCH, NONFINITE_RECORD, DUPLICATE, OUT_OF_ORDER)


@dataclass(frozen=True)
class Drop:
    """``n`` messages (or records, for a per-record reason) dropped under ``reason``."""

    reason: str
    detail: str = ''
    n: int = 1


@dataclass(frozen=True)
class Accepted:
    """A message that passed the gate: its stamp [s], its decoded content (``records``: the
    batch without the non-finite records; ``value``: what a pose decoder returned) and the
    per-record drops on the way."""

    stamp: float
    records: np.ndarray | None = None
    value: object = None
    drops: tuple[Drop, ...] = ()
    ok: bool = field(default=True, init=False)


@dataclass(frozen=True)
class Rejected:
    """A message the gate dropped: ``drops`` names why (the first check that failed; with the
    per-record drops before it, when a batch lost every record)."""

    drops: tuple[Drop, ...]
    ok: bool = field(default=False, init=False)

    @property
    def reason(self) -> str:
        return self.drops[-1].reason


def pose_reason(exc: LayoutError) -> str:
    """Drop reason of a pose message its conversion refused (from the field the error names)."""
    if exc.field == 'pose.pose.orientation':
        return MALFORMED
    if exc.field is not None and exc.field.startswith('pose.pose.position'):
        return OUT_OF_RANGE
    return NONFINITE


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces/Time (duck-typed: sec, nanosec) in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


class InputGate:
    """The checks of one input of one node (see the module doc for the order and the reasons).

    ``frames``: accepted ``header.frame_id`` values; ``child_frames``: accepted
    ``child_frame_id`` values of an Odometry (None: not checked); ``max_future_s`` /
    ``max_age_s``: the stamp window [s] (None: unbounded on that side); ``zero_stamp_is_now``:
    a stamp of 0 (a tool that leaves it unset) skips the window; ``duplicates``: how many
    accepted messages are remembered for the duplicate check (0: none); ``order``: None,
    ``'non_decreasing'`` (an equal stamp passes) or ``'increasing'``.
    """

    def __init__(self, name: str, *, frames: Iterable[str], child_frames: Iterable[str] | None = None,
                 max_future_s: float | None = None, max_age_s: float | None = None,
                 zero_stamp_is_now: bool = False, duplicates: int = 0,
                 order: str | None = None) -> None:
        if order not in (None, 'non_decreasing', 'increasing'):
            raise ValueError(f'order: None, non_decreasing or increasing, got {order!r}')
        self.name = name
        self.frames = tuple(frames)
        self.child_frames = None if child_frames is None else tuple(child_frames)
        self.max_future_s = max_future_s
        self.max_age_s = max_age_s
        self.zero_stamp_is_now = zero_stamp_is_now
        self.order = order
        self._recent: deque | None = deque(maxlen=duplicates) if duplicates > 0 else None
        self.last_stamp: float | None = None

    # -- the individual checks (each None when it passes) ------------------------------------
    def frame_drop(self, frame_id: str, child_frame_id: str | None = None) -> Drop | None:
        if frame_id not in self.frames:
            return Drop(WRONG_FRAME, f'frame_id {frame_id!r}, expected '
                        f'{" or ".join(map(repr, self.frames))}')
        if self.child_frames is not None and child_frame_id is not None \
                and child_frame_id not in self.child_frames:
            return Drop(WRONG_FRAME, f'child_frame_id {child_frame_id!r}, expected '
                        f'{" or ".join(map(repr, (c for c in self.child_frames if c)))}')
        return None

    def stamp_drop(self, t: float, now: float) -> Drop | None:
        if self.zero_stamp_is_now and t == 0:
            return None
        if self.max_future_s is not None and t > now + self.max_future_s:
            return Drop(FUTURE_STAMP, f'stamp {t - now:.3f} s ahead of the clock')
        if self.max_age_s is not None and t < now - self.max_age_s:
            return Drop(STALE_STAMP, f'stamp {now - t:.3f} s old')
        return None

    def order_drop(self, t: float) -> Drop | None:
        last = self.last_stamp
        if self.order is None or last is None:
            return None
        if t < last or (self.order == 'increasing' and t == last):
            return Drop(OUT_OF_ORDER, f'stamp {last - t:.3f} s before the last accepted')
        return None

    # -- whole messages ----------------------------------------------------------------------
    def cloud(self, msg, now: float, layout, *,
              validate: Callable[[np.ndarray], None] | None = None) -> Accepted | Rejected:
        """A sensor_msgs/PointCloud2 of ``layout`` (duck-typed: header, data and the cloud
        fields). ``validate(records)`` may raise LayoutError for what the layout alone cannot
        say (e.g. ticks in increasing order): counted 'malformed' like a layout mismatch."""
        try:
            records = unpack(layout, msg)
            if validate is not None:
                validate(records)
        except LayoutError as exc:
            return Rejected((Drop(MALFORMED, str(exc)),))
        t = stamp_seconds(msg.header.stamp)
        first = self.frame_drop(msg.header.frame_id) or self.stamp_drop(t, now)
        if first is not None:
            return Rejected((first,))
        if len(records) == 0:
            return Rejected((Drop(EMPTY_BATCH),))
        drops: tuple[Drop, ...] = ()
        bad = nonfinite_fields(records)
        if bad:
            rows = np.zeros(len(records), dtype=bool)
            for name in bad:
                rows |= ~np.isfinite(records[name])
            drops = (Drop(NONFINITE_RECORD, f'NaN/Inf in {", ".join(bad)}', int(rows.sum())),)
            records = records[~rows]
            if len(records) == 0:
                return Rejected(drops)
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec, hash(bytes(msg.data)))
        late = self._duplicate_drop(key, t) or self.order_drop(t)
        if late is not None:
            return Rejected(drops + (late,))
        self._accept(key, t)
        return Accepted(t, records=records, drops=drops)

    def pose(self, msg, now: float, convert: Callable) -> Accepted | Rejected:
        """A pose message (Odometry, PoseWithCovarianceStamped, duck-typed) through ``convert``
        (e.g. ``conversions.odometry_to_pose2d``: LayoutError on NaN/Inf, a position out of
        range, a non-unit quaternion). The stamp checked is the header's."""
        try:
            value = convert(msg)
        except LayoutError as exc:
            return Rejected((Drop(pose_reason(exc), str(exc)),))
        t = stamp_seconds(msg.header.stamp)
        first = (self.frame_drop(msg.header.frame_id, getattr(msg, 'child_frame_id', None))
                 or self.stamp_drop(t, now) or self.order_drop(t))
        if first is not None:
            return Rejected((first,))
        self._accept(None, t)
        return Accepted(t, value=value)

    def _duplicate_drop(self, key, t: float) -> Drop | None:
        if self._recent is not None and key in self._recent:
            return Drop(DUPLICATE, f'stamp {t:.6f}')
        return None

    def _accept(self, key, t: float) -> None:
        if self._recent is not None and key is not None:
            self._recent.append(key)
        if self.last_stamp is None or t > self.last_stamp:
            self.last_stamp = t


class DropLedger(dict):
    """{input: DropCounter} of one node, and its ``/diagnostics`` keys in the one scheme:
    ``<input>.dropped.<reason>`` and ``<input>.dropped_total``."""

    def __init__(self, inputs: Iterable[str] = ()) -> None:
        super().__init__((name, DropCounter()) for name in inputs)

    def count(self, source: str, reason: str, n: int = 1) -> None:
        self.setdefault(source, DropCounter()).count(reason, n)

    def add(self, source: str, drops: Iterable[Drop]) -> None:
        for d in drops:
            self.count(source, d.reason, d.n)

    @property
    def total(self) -> int:
        return sum(c.total for c in self.values())

    def as_values(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for source, counter in self.items():
            out.update(counter.as_values(f'{source}.dropped'))
        return out
