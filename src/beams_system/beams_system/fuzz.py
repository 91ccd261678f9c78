"""Input fuzzer (issue 15): malformed messages for every topic a node of the system subscribes to.

One generator builds the messages for two drivers: ``beams-fuzz`` / :class:`Fuzzer` (a node
publishing them on a running system, seeded numpy draws) and the property tests (hypothesis draws,
``tests/helpers.DataChooser``). Both give a :class:`Chooser`; the builders only ask it for numbers,
strings, bytes and picks, so hypothesis can shrink a failing message field by field.

A *defective* message carries at least one defect from its topic's catalogue (``DEFECTS``), each a
violation that every node subscribing to that topic is specified to refuse (layout, NaN/Inf, a
value out of its domain, frame, stamp, ids, covariance): it must be dropped by each of them, with
a counted reason, and must change no state. On top of its defects a message gets random *legit*
variations that change no value (field order, padding, extra fields, big-endian words, rows) so
that the decoder's paths are exercised too. A non-defective draw (``defective=False``, property
tests only) is anything at all: every field any value; it must only never crash a node nor put a
NaN into its state.

The live fuzzer sends defective messages only: a well-formed lie (a plausible odometry jump, a
valid beacon claiming an id) is not a malformed message, and its effect on the pose is not what
the fuzz test measures.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from interfaces_py import frames, layouts, topics
from interfaces_py.checks import MAX_COORDINATE_M
from interfaces_py.conversions import fill_pose, seconds_to_stamp
from interfaces_py.layouts import FLOAT32, FLOAT64, UINT8, UINT16, Layout

# Floats that break naive numerics: NaN/Inf, the extremes, where squares overflow, subnormals.
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 1.7976931348623157e308, -1.7976931348623157e308,
                  1e308, -1e308, 1e300, -1e300, 1.5e154, -1.5e154, 2.0 ** 53, 2.0 ** 63,
                  2.2250738585072014e-308, 1e-310, -1e-310, 5e-324, -5e-324, 0.0, -0.0)
_INT32 = (-2 ** 31, 2 ** 31 - 1)
_MAX_STAMP_S = 2 ** 31 - 1


class Chooser(Protocol):
    """Where the builders get their randomness (numpy for the live fuzzer, hypothesis in tests)."""

    def integer(self, lo: int, hi: int) -> int: ...          # inclusive bounds
    def number(self) -> float: ...                          # any float: NaN, ±Inf, subnormals
    def finite(self) -> float: ...                          # any finite float
    def uniform(self, lo: float, hi: float) -> float: ...
    def pick(self, options: Sequence): ...
    def chance(self) -> bool: ...
    def text(self) -> str: ...                              # any string
    def binary(self, max_size: int) -> bytes: ...


class RandomChooser:
    """Chooser on a seeded numpy Generator (the live fuzzer)."""

    _TEXTS = ('', ' ', 'map ', '/map', 'MAP', 'odom', 'base_link', 'beams_turret', 'map\n',
              'wörld', '\u2603', 'a' * 300, '../map', 'map/odom', '*', '\t')

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def integer(self, lo: int, hi: int) -> int:
        return int(self.rng.integers(lo, hi, endpoint=True))

    def number(self) -> float:
        u = self.rng.random()
        if u < 0.3:
            return float(self.pick(SPECIAL_FLOATS))
        if u < 0.6:
            return float(self.rng.uniform(-10.0, 10.0))
        return float(self.rng.choice([-1.0, 1.0]) * 10.0 ** self.rng.uniform(-323.0, 308.2))

    def finite(self) -> float:
        v = self.number()
        return v if math.isfinite(v) else float(self.rng.uniform(-1e3, 1e3))

    def uniform(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def pick(self, options: Sequence):
        return options[int(self.rng.integers(len(options)))]

    def chance(self) -> bool:
        return bool(self.rng.random() < 0.5)

    def text(self) -> str:
        if self.chance():
            return self.pick(self._TEXTS)
        n = int(self.rng.integers(0, 40))
        return ''.join(chr(int(c)) for c in self.rng.integers(32, 0x2FF, n))

    def binary(self, max_size: int) -> bytes:
        return self.rng.bytes(int(self.rng.integers(0, max_size + 1)))


@dataclass
class FuzzTargets:
    """What the builders need to know about the system under test: its clock, the beacon ids and
    receiver layout the localization knows (an 'unknown' id is only a defect against what is
    known), the newest stamp a pose input has seen ('old_stamp'), its rewind window."""

    now: Callable[[], float]
    beacon_ids: frozenset[int] = frozenset()
    receivers: dict[int, tuple[float, float, float]] | None = None
    history_s: float = 2.0
    table: tuple[float, float, float, float] = (0.0, 3.0, 0.0, 2.0)
    last_stamp: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Topic:
    """One input topic: message kind, the frames its subscribers accept, its defect catalogue."""

    name: str
    kind: str                   # odometry | pose | bearings | dpoa | beacons | edges
    frame: str                  # the frame of a correct message
    accepted_frames: tuple[str, ...]
    defects: tuple[str, ...]


_POSE = ('nonfinite_pose', 'out_of_range_pose', 'bad_quaternion')
_CLOUD = ('missing_field', 'wrong_datatype', 'wrong_count', 'offset_outside_point',
          'truncated', 'oversized', 'row_step_short', 'zero_point_step', 'wrong_frame',
          'future_stamp', 'empty_batch', 'nonfinite_record')

TOPICS = {t.name: t for t in (
    # localization: every pose check, the twist it republishes, both frames
    Topic(topics.ODOM, 'odometry', frames.ODOM, (frames.ODOM,),
          _POSE + ('nonfinite_twist', 'wrong_frame', 'wrong_child_frame', 'future_stamp',
                   'stale_stamp', 'old_stamp')),
    # turret sensor (simulate), receivers, the orchestrator's monitor
    Topic(topics.GROUND_TRUTH, 'odometry', frames.MAP, ('', frames.MAP),
          _POSE + ('wrong_frame', 'future_stamp', 'old_stamp')),
    Topic(topics.INITIAL_POSE, 'pose', frames.MAP, (frames.MAP,),
          _POSE + ('wrong_frame', 'future_stamp', 'stale_stamp', 'covariance_nonfinite',
                   'covariance_out_of_range', 'covariance_not_symmetric',
                   'covariance_not_positive_definite')),
    # robot_sim's kidnapping hook: it moves the true robot, so only map poses that convert
    Topic('ground_truth/teleport', 'pose', frames.MAP, (frames.MAP,),
          _POSE + ('wrong_frame', 'covariance_nonfinite')),
    Topic(topics.BEARINGS, 'bearings', frames.TURRET, (frames.TURRET,),
          _CLOUD + ('stale_stamp', 'integral_not_integer', 'invalid_variance',
                    'bearing_out_of_range', 'time_beyond_history', 'unknown_beacon',
                    'invalid_status')),
    Topic(topics.DPOA, 'dpoa', frames.MAP, (frames.MAP,),
          _CLOUD + ('stale_stamp', 'unknown_receiver', 'variance_below_reference',
                    'negative_reference_variance', 'mixed_references',
                    'time_beyond_history')),
    # localization, turret sensor, beacon nodes (their own id), monitor: an old stamp is normal
    Topic(topics.BEACONS, 'beacons', frames.MAP, (frames.MAP,),
          _CLOUD + ('invalid_code', 'invalid_power', 'invalid_bit_period', 'invalid_phase',
                    'position_out_of_range', 'id_too_large', 'invalid_drift')),
    Topic(topics.EDGES, 'edges', frames.TURRET, (frames.TURRET,),
          _CLOUD + ('stale_stamp', 'integral_not_integer', 'ticks_not_increasing',
                    'invalid_level', 'tick_beyond_2_53')),
)}
LAYOUT_OF = {'bearings': layouts.BEARINGS, 'dpoa': layouts.DPOA, 'beacons': layouts.BEACONS,
             'edges': layouts.EDGES}
# defects that need knowledge of the system (else they may be no defect at all)
_NEEDS = {'unknown_beacon': lambda tg: bool(tg.beacon_ids),
          'unknown_receiver': lambda tg: tg.receivers is not None}


def available_defects(topic: Topic, targets: FuzzTargets) -> tuple[str, ...]:
    return tuple(d for d in topic.defects if _NEEDS.get(d, lambda tg: True)(targets))


# ------------------------------------------------------------------------------ building blocks
def _stamp(t: float):
    return seconds_to_stamp(min(max(t, -float(2 ** 31)), float(_MAX_STAMP_S)))


def _huge(ch: Chooser) -> float:
    """A finite magnitude beyond MAX_COORDINATE_M / MAX_VARIANCE, either sign."""
    v = ch.pick((1e300, 1.7976931348623157e308, 1.5e154, 1e7, MAX_COORDINATE_M * 1.5))
    return -v if ch.chance() else v


def _nonfinite(ch: Chooser) -> float:
    return ch.pick((math.nan, math.inf, -math.inf))


def _other_text(ch: Chooser, accepted: Sequence[str]) -> str:
    s = ch.text()
    # a NUL ends a ROS string on the wire: what arrives is the part before it
    s = s.split('\x00')[0]
    return s if s not in accepted else s + '_x'


def _future(ch: Chooser, now: float) -> float:
    # well beyond every node's 0.5 s tolerance, also when the message is delivered late
    return now + ch.pick((2.0, 5.0, 60.0, 3600.0, 1e6, float(_MAX_STAMP_S)))


def _stale(ch: Chooser, now: float) -> float:
    """Older than every node's age limit (5 s) and not 0 (0 means "now" for /initialpose)."""
    return ch.pick((now - 5.5, now - 60.0, 1e-9, -1.0, -float(2 ** 31), now - 86400.0))


def _bad_quaternion(ch: Chooser) -> tuple[float, float, float, float]:
    how = ch.pick(('zero', 'scaled', 'any'))
    if how == 'zero':
        return (0.0, 0.0, 0.0, 0.0)
    if how == 'scaled':
        yaw = ch.uniform(-math.pi, math.pi)
        k = ch.pick((1e-300, 5e-324, 0.5, 0.99, 1.01, 2.0, 1e150, 1e300))
        return (0.0, 0.0, k * math.sin(yaw / 2), k * math.cos(yaw / 2))
    q = [ch.finite() for _ in range(4)]
    if abs(math.hypot(*q) - 1.0) <= 1e-3:
        q = [2.0 * v for v in q]
    return tuple(q)


# ------------------------------------------------------------------------------ pose messages
def _pose_fields(pose) -> dict[str, tuple[object, str]]:
    p, o = pose.position, pose.orientation
    return {'x': (p, 'x'), 'y': (p, 'y'), 'qx': (o, 'x'), 'qy': (o, 'y'), 'qz': (o, 'z'),
            'qw': (o, 'w')}


def _apply_pose_defect(ch: Chooser, topic: Topic, tg: FuzzTargets, msg, defect: str) -> None:
    pose = msg.pose.pose
    now = tg.now()
    if defect == 'nonfinite_pose':
        obj, attr = _pose_fields(pose)[ch.pick(('x', 'y', 'qx', 'qy', 'qz', 'qw'))]
        setattr(obj, attr, _nonfinite(ch))
    elif defect == 'out_of_range_pose':
        setattr(pose.position, ch.pick(('x', 'y')), _huge(ch))
    elif defect == 'bad_quaternion':
        o = pose.orientation
        o.x, o.y, o.z, o.w = _bad_quaternion(ch)
    elif defect == 'nonfinite_twist':
        tw = msg.twist.twist
        obj, attr = ch.pick(((tw.linear, 'x'), (tw.linear, 'y'), (tw.angular, 'z')))
        setattr(obj, attr, _nonfinite(ch))
    elif defect == 'wrong_frame':
        msg.header.frame_id = _other_text(ch, topic.accepted_frames)
    elif defect == 'wrong_child_frame':
        msg.child_frame_id = _other_text(ch, ('', frames.BASE_LINK))
    elif defect == 'future_stamp':
        msg.header.stamp = _stamp(_future(ch, now))
    elif defect == 'stale_stamp':
        msg.header.stamp = _stamp(_stale(ch, now))
    elif defect == 'old_stamp':
        last = tg.last_stamp.get(topic.name, now - 0.05)
        msg.header.stamp = _stamp(last - ch.uniform(0.2, 4.5))
    elif defect.startswith('covariance_'):
        msg.pose.covariance = _bad_covariance(ch, defect)
    else:  # pragma: no cover - a catalogue entry without an implementation
        raise KeyError(defect)


def _cov6(c3: np.ndarray) -> list[float]:
    c = np.zeros((6, 6))
    c[np.ix_((0, 1, 5), (0, 1, 5))] = c3
    for i in (2, 3, 4):
        c[i, i] = 1e6
    return [float(v) for v in c.reshape(-1)]


def _good_covariance(ch: Chooser) -> np.ndarray:
    a = np.array([[ch.uniform(-1.0, 1.0) for _ in range(3)] for _ in range(3)])
    return a @ a.T * ch.pick((1e-6, 1e-3, 1.0)) + np.eye(3) * 1e-4


def _bad_covariance(ch: Chooser, defect: str) -> list[float]:
    c = _good_covariance(ch)
    i, j = ch.integer(0, 2), ch.integer(0, 2)
    if defect == 'covariance_nonfinite':
        c[i, j] = _nonfinite(ch)
    elif defect == 'covariance_out_of_range':
        c[i, i] = abs(_huge(ch))
    elif defect == 'covariance_not_symmetric':
        j = (i + 1 + ch.integer(0, 1)) % 3
        c[i, j] += float(np.max(np.abs(c))) * ch.uniform(1e-6, 1.0) * ch.pick((1.0, -1.0))
    else:  # not positive definite: negative definite, indefinite, singular, degenerate
        how = ch.pick(('negative', 'indefinite', 'zero', 'rank1', 'ill'))
        if how == 'negative':
            c = -c
        elif how == 'indefinite':
            c[i, i] = -abs(c[i, i]) - 1e-3
        elif how == 'zero':
            c = np.zeros((3, 3))
        elif how == 'rank1':
            v = np.array([ch.uniform(-1.0, 1.0) for _ in range(3)]) + 1e-3
            c = np.outer(v, v)
        else:
            c = np.diag([1.0, 1.0, ch.pick((5e-324, 1e-300, 1e-20))])
    return _cov6(c)


def _pose_message(ch: Chooser, topic: Topic, tg: FuzzTargets):
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry

    msg = Odometry() if topic.kind == 'odometry' else PoseWithCovarianceStamped()
    msg.header.stamp = _stamp(tg.now() - ch.uniform(0.0, 0.05))
    msg.header.frame_id = topic.frame
    x0, x1, y0, y1 = tg.table
    fill_pose(msg.pose.pose, ch.uniform(x0, x1), ch.uniform(y0, y1),
              ch.uniform(-math.pi, math.pi))
    msg.pose.covariance = _cov6(_good_covariance(ch))
    if topic.kind == 'odometry':
        msg.child_frame_id = frames.BASE_LINK
        msg.twist.twist.linear.x = ch.uniform(-0.5, 0.5)
        msg.twist.twist.angular.z = ch.uniform(-1.0, 1.0)
    return msg


def _scramble_pose(ch: Chooser, msg) -> None:
    """Anything at all in a pose message (non-defective draws of the property tests)."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    for obj, attr in ((p, 'x'), (p, 'y'), (p, 'z'), (o, 'x'), (o, 'y'), (o, 'z'), (o, 'w')):
        if ch.chance():
            setattr(obj, attr, ch.number())
    if ch.chance():
        msg.pose.covariance = [ch.number() for _ in range(36)]
    if ch.chance():
        msg.header.frame_id = ch.text().split('\x00')[0]
    if ch.chance():
        msg.header.stamp.sec = ch.integer(*_INT32)
        msg.header.stamp.nanosec = ch.integer(0, 2 ** 32 - 1)
    if hasattr(msg, 'twist'):
        tw = msg.twist.twist
        for obj, attr in ((tw.linear, 'x'), (tw.linear, 'y'), (tw.angular, 'z')):
            if ch.chance():
                setattr(obj, attr, ch.number())
        if ch.chance():
            msg.child_frame_id = ch.text().split('\x00')[0]


# ------------------------------------------------------------------------------ record batches
def _records(ch: Chooser, kind: str, tg: FuzzTargets) -> np.ndarray:
    """A plausible, valid batch of ``kind`` (the template the defects are applied to)."""
    layout = LAYOUT_OF[kind]
    x0, x1, y0, y1 = tg.table
    if kind == 'bearings':
        ids = sorted(tg.beacon_ids) or [1, 2, 3, 4]
        n = ch.integer(1, 6)
        rec = layout.empty(n)
        for k in range(n):
            b = ch.uniform(0.0, 2 * math.pi - 1e-6)
            r = float(ch.integer(0, 2 ** 40))
            rec[k] = (math.cos(b), math.sin(b), 0.0, ch.pick(ids), b, ch.uniform(0.01, 0.1),
                      r, r + ch.integer(0, 2000), ch.uniform(1e-8, 1e-5), layouts.STATUS_OK,
                      ch.uniform(0.0, 0.1))
        return rec
    if kind == 'dpoa':
        layout_rx = tg.receivers or {i: (ch.uniform(x0, x1), ch.uniform(y0, y1), 3.0)
                                     for i in range(1, 6)}
        ids = sorted(layout_rx)
        ref = ch.pick(ids)
        others = [i for i in ids if i != ref]
        n = ch.integer(1, len(others))
        rec = layout.empty(n)
        rv = ch.uniform(1e-7, 1e-5)
        for k in range(n):
            rid = others[k]
            rd = ch.uniform(-2.0, 2.0)
            rec[k] = (*layout_rx[rid], rid, ref, *layout_rx[ref], rd / 11.94, rd,
                      ch.uniform(40.0, 90.0), rv + ch.uniform(1e-7, 1e-5), rv, 0.0)
        return rec
    if kind == 'beacons':
        n = ch.integer(1, 5)
        rec = layout.empty(n)
        for k in range(n):
            length = ch.integer(3, 16)
            tb = 30.8e-6
            rec[k] = (ch.uniform(x0, x1), ch.uniform(y0, y1), 0.35, ch.integer(0, 2 ** 31 - 1),
                      ch.integer(1, 2 ** length - 1), length, tb, 0.04,
                      ch.uniform(0.0, length * tb * 0.999), 0.0)
        return rec
    n = ch.integer(1, 40)                              # edges
    rec = layout.empty(n)
    tick = float(ch.integer(0, 2 ** 40))
    for k in range(n):
        tick += ch.integer(0, 400)
        rec[k] = (tick, k % 2, 1 if ch.integer(0, 20) == 0 else 0)
    return rec


def _each(rec: np.ndarray, name_of, value_of) -> None:
    """Set, in every record k, field name_of(k) (a name or a callable) to value_of(k)."""
    for k in range(len(rec)):
        name = name_of(k) if callable(name_of) else name_of
        rec[name][k] = value_of(k)


def _apply_record_defect(ch: Chooser, kind: str, tg: FuzzTargets, rec: np.ndarray,
                         defect: str) -> np.ndarray:
    """Apply a content defect; record-level ones to EVERY record (so none of them is usable)."""
    layout = LAYOUT_OF[kind]
    floats = [f.name for f in layout.fields if f.datatype in (FLOAT32, FLOAT64)]
    if defect == 'nonfinite_record':
        _each(rec, lambda k: ch.pick(floats), lambda k: _nonfinite(ch))
    elif defect == 'integral_not_integer':
        name = 'rising' if kind == 'bearings' else 'tick'
        _each(rec, name, lambda k: ch.pick((0.5, -1.0, 1e-300, 12.25, -1e300))
              if ch.chance() else float(rec[name][k]) + 0.5)
    elif defect == 'invalid_variance':
        _each(rec, 'variance', lambda k: ch.pick((0.0, -0.0, -5e-324, -1e-9, -1.0, -1e308,
                                                  5e-324, 1e-300, 1e-13, 1e7, 1e308)))
    elif defect == 'bearing_out_of_range':
        _each(rec, 'bearing', lambda k: ch.pick((-1e-9, -1.0, 2 * math.pi + 1e-6, 7.0, 1e300,
                                                 -1e308)))
    elif defect == 'time_beyond_history':
        sign = ch.pick((1.0, -1.0))
        _each(rec, 'time', lambda k: sign * ch.pick((tg.history_s + 0.01, 100.0, 1e300,
                                                     1.7e308)))
    elif defect == 'unknown_beacon':
        def unknown(k):
            bid = ch.pick((-1, -2 ** 31, 2 ** 31 - 1, 0, 5, 42, ch.integer(*_INT32)))
            while bid in tg.beacon_ids:
                bid = bid + 1000 if bid < 2 ** 31 - 1000 else -bid
            return bid
        _each(rec, 'beacon_id', unknown)
    elif defect == 'invalid_status':
        _each(rec, 'status', lambda k: ch.integer(4, 255))    # 0..3 are the layout's
    elif defect == 'unknown_receiver':
        known = tg.receivers or {}
        how = ch.pick(('id', 'moved', 'ref_moved', 'self_reference'))
        shift = lambda k: ch.pick((0.02, -0.05, 1.0, 1e5))  # noqa: E731 - > 1 cm tolerance
        if how == 'ref_moved':
            axis = ch.pick(('ref_x', 'ref_y', 'ref_z'))
            rec[axis] += shift(0)
        elif how == 'moved':
            for k in range(len(rec)):
                axis = ch.pick(('x', 'y', 'z'))
                rec[axis][k] = float(rec[axis][k]) + shift(k)
        elif how == 'id':
            def other(k):
                rid = ch.integer(0, 2 ** 32 - 1)
                while rid in known:
                    rid = (rid + 1000) % 2 ** 32
                return rid
            _each(rec, 'receiver_id', other)
        elif how == 'self_reference':
            rec['receiver_id'] = rec['reference_id']
    elif defect == 'variance_below_reference':
        k = ch.integer(0, len(rec) - 1)
        rec['variance'][k] = rec['reference_variance'][k] * ch.uniform(0.0, 0.999)
    elif defect == 'negative_reference_variance':
        rec['reference_variance'] = -ch.pick((5e-324, 1e-9, 1.0, 1e308))
    elif defect == 'mixed_references':
        if len(rec) < 2:
            rec = np.concatenate([rec, rec])
        ids = set(int(i) for i in rec['reference_id'])
        other = ch.integer(0, 2 ** 32 - 1)
        while other in ids:
            other = (other + 1) % 2 ** 32
        rec['reference_id'][ch.integer(1, len(rec) - 1)] = other
    elif defect == 'invalid_code':
        def code(k):
            length = ch.pick((0, 33, 64, 2 ** 32 - 1, ch.integer(1, 31)))
            if 1 <= length <= 31:     # bits that do not fit the length
                rec['code_bits'][k] = ch.integer(2 ** length, 2 ** 32 - 1)
            return length
        _each(rec, 'code_length', code)
    elif defect == 'invalid_power':
        _each(rec, 'power', lambda k: ch.pick((0.0, -0.0, -1.0, 5e-324, 1e300, 1.7e308)))
    elif defect == 'invalid_bit_period':
        _each(rec, 'bit_period', lambda k: ch.pick((0.0, -1.0, 5e-324, 1e-300, 10.0, 1e308)))
    elif defect == 'invalid_phase':
        _each(rec, 'phase', lambda k: ch.pick((-1e-9, -1.0, 1.0, 1e300)) if ch.chance() else
              float(rec['code_length'][k]) * float(rec['bit_period'][k]))
    elif defect == 'position_out_of_range':
        _each(rec, lambda k: ch.pick(('x', 'y', 'z')), lambda k: _huge(ch))
    elif defect == 'id_too_large':
        _each(rec, 'beacon_id', lambda k: ch.integer(2 ** 31, 2 ** 32 - 1))
    elif defect == 'invalid_drift':
        _each(rec, 'drift_ppm', lambda k: _huge(ch))
    elif defect == 'ticks_not_increasing':
        if len(rec) < 2:
            rec = np.concatenate([rec, rec])
        rec['tick'][0] = float(rec['tick'][-1]) + ch.integer(1, 10 ** 6)
    elif defect == 'invalid_level':
        _each(rec, lambda k: ch.pick(('level', 'kind')), lambda k: ch.integer(2, 255))
    elif defect == 'tick_beyond_2_53':
        rec['tick'] = 2.0 ** 53 + np.arange(len(rec)) * 2.0
    else:  # pragma: no cover
        raise KeyError(defect)
    return rec


def _scramble_records(ch: Chooser, rec: np.ndarray) -> None:
    """Anything at all in some fields of some records (non-defective draws)."""
    with np.errstate(over='ignore'):     # a float64 beyond float32 becomes ±Inf, as on a wire
        for k in range(len(rec)):
            for f in rec.dtype.names:
                if not ch.chance():
                    continue
                if rec.dtype[f].kind == 'f':
                    rec[f][k] = ch.number()
                else:
                    info = np.iinfo(rec.dtype[f])
                    rec[f][k] = ch.integer(int(info.min), int(info.max))


# Extra fields a driver of its own may add (datatype, size); never a name of the layout.
_EXTRA_FIELDS = ((FLOAT32, 4), (UINT16, 2), (UINT8, 1), (FLOAT64, 8))
_NUMPY = {1: 'i1', 2: 'u1', 3: 'i2', 4: 'u2', 5: 'i4', 6: 'u4', 7: 'f4', 8: 'f8'}


def _cloud(ch: Chooser, layout: Layout, rec: np.ndarray, stamp, frame_id: str):
    """PointCloud2 of ``rec`` with random legit variations that keep every value: field order,
    extra fields, padding, big-endian words, several rows."""
    from sensor_msgs.msg import PointCloud2, PointField

    fields = [(f.name, f.datatype) for f in layout.fields]
    for _ in range(ch.integer(0, 2)):
        dt, _size = ch.pick(_EXTRA_FIELDS)
        name = ch.text().split('\x00')[0]
        if name in layout.names or any(name == n for n, _ in fields):
            name = f'_extra{len(fields)}'
        fields.append((name, dt))
    order = list(range(len(fields)))
    for k in range(len(order) - 1, 0, -1):       # a drawn permutation
        j = ch.integer(0, k)
        order[k], order[j] = order[j], order[k]
    fields = [fields[k] for k in order]
    big = ch.chance()
    endian = '>' if big else '<'
    offsets, off = [], 0
    for _, dt in fields:
        offsets.append(off)
        off += np.dtype(_NUMPY[dt]).itemsize
    point_step = off + ch.pick((0, 0, 1, 3, 8))
    n = len(rec)
    height = ch.pick((1, 1, 2, 3)) if n and n % 2 == 0 else 1
    if n % height:
        height = 1
    width = n // height if n else 0
    dtype = np.dtype({'names': [f for f, _ in fields],
                      'formats': [endian + _NUMPY[dt] for _, dt in fields],
                      'offsets': offsets, 'itemsize': point_step})
    points = np.zeros(n, dtype=dtype)
    for name in layout.names:
        points[name] = rec[name]
    row_pad = ch.pick((0, 0, 4))
    row_step = point_step * width + row_pad
    raw = points.tobytes()
    data = b''.join(raw[r * width * point_step:(r + 1) * width * point_step] + bytes(row_pad)
                    for r in range(height))
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = height, width
    msg.fields = [PointField(name=name, offset=o, datatype=dt, count=1)
                  for (name, dt), o in zip(fields, offsets)]
    msg.is_bigendian = big
    msg.point_step, msg.row_step = point_step, row_step
    msg.data = data
    msg.is_dense = ch.chance()
    return msg


def _apply_structure_defect(ch: Chooser, layout: Layout, msg, defect: str) -> None:
    from sensor_msgs.msg import PointField

    required = [i for i, f in enumerate(msg.fields) if f.name in layout.names]
    data = bytes(msg.data)
    if defect == 'missing_field':
        k = ch.pick(required)
        msg.fields = [f for i, f in enumerate(msg.fields) if i != k]
    elif defect in ('wrong_datatype', 'wrong_count', 'offset_outside_point'):
        k = ch.pick(required)
        f = msg.fields[k]
        if defect == 'wrong_datatype':
            dt = ch.pick(tuple(d for d in (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 255)
                               if d != f.datatype))
            new = PointField(name=f.name, offset=f.offset, datatype=dt, count=f.count)
        elif defect == 'wrong_count':
            new = PointField(name=f.name, offset=f.offset, datatype=f.datatype,
                             count=ch.pick((0, 2, 3, 2 ** 32 - 1)))
        else:
            new = PointField(name=f.name, offset=msg.point_step + ch.integer(0, 2 ** 16),
                             datatype=f.datatype, count=f.count)
        fields = list(msg.fields)
        fields[k] = new
        msg.fields = fields
    elif defect == 'truncated':
        msg.data = data[:max(len(data) - ch.integer(1, 64), 0)] if data else b''
        if not data:     # nothing to cut: claim a point that is not there
            msg.width, msg.height = 1, 1
            msg.row_step = msg.point_step
    elif defect == 'oversized':
        msg.data = data + bytes(ch.integer(1, 64))
    elif defect == 'row_step_short':
        msg.width = max(msg.width, 1)
        msg.height = max(msg.height, 1)
        msg.row_step = max(msg.point_step * msg.width - ch.integer(1, max(msg.point_step, 1)),
                           0)
    elif defect == 'zero_point_step':
        msg.width = max(msg.width, 1)
        msg.height = max(msg.height, 1)
        msg.point_step = 0
    else:  # pragma: no cover
        raise KeyError(defect)


def _batch_message(ch: Chooser, topic: Topic, tg: FuzzTargets, defects: list[str]):
    layout = LAYOUT_OF[topic.kind]
    rec = _records(ch, topic.kind, tg)
    now = tg.now()
    t = now - ch.uniform(0.0, 0.05)
    frame_id = topic.frame
    structural = []
    for d in defects:
        if d == 'empty_batch':
            rec = rec[:0]
        elif d == 'wrong_frame':
            frame_id = _other_text(ch, topic.accepted_frames)
        elif d == 'future_stamp':
            t = _future(ch, now)
        elif d == 'stale_stamp':
            t = _stale(ch, now)
        elif d in ('missing_field', 'wrong_datatype', 'wrong_count', 'offset_outside_point',
                   'truncated', 'oversized', 'row_step_short', 'zero_point_step'):
            structural.append(d)
        elif len(rec):
            rec = _apply_record_defect(ch, topic.kind, tg, rec, d)
    if not defects:
        _scramble_records(ch, rec)
        if ch.chance():
            frame_id = ch.text().split('\x00')[0]
    msg = _cloud(ch, layout, rec, _stamp(t), frame_id)
    for d in structural:
        _apply_structure_defect(ch, layout, msg, d)
    if not defects and ch.chance():
        msg.header.stamp.sec = ch.integer(*_INT32)
        msg.header.stamp.nanosec = ch.integer(0, 2 ** 32 - 1)
    return msg


def make_message(ch: Chooser, topic: Topic, targets: FuzzTargets, defective: bool = True):
    """(message, defects applied) for ``topic``: 1 to 3 defects from its catalogue, or none
    (``defective=False``: anything at all, see the module doc)."""
    defects: list[str] = []
    if defective:
        catalogue = available_defects(topic, targets)
        for _ in range(1 + (ch.integer(0, 3) == 0) + (ch.integer(0, 7) == 0)):
            d = ch.pick(catalogue)
            # cutting and padding the data could cancel out: one length defect per message
            if d not in defects and not {d, *defects} >= {'truncated', 'oversized'}:
                defects.append(d)
    if topic.kind in ('odometry', 'pose'):
        msg = _pose_message(ch, topic, targets)
        if defective:
            for d in defects:
                _apply_pose_defect(ch, topic, targets, msg, d)
        else:
            _scramble_pose(ch, msg)
        return msg, defects
    return _batch_message(ch, topic, targets, defects), defects


# ------------------------------------------------------------------------------ the live fuzzer
def _qos_of(topic: Topic):
    from interfaces_py import qos

    if topic.name == topics.BEACONS:
        return qos.LATCHED        # the subscribers are transient-local: so must the writer be
    if topic.name in (topics.ODOM, topics.BEARINGS, topics.DPOA, topics.EDGES):
        return qos.SENSOR_PUB
    return qos.RELIABLE


def _msg_type(topic: Topic):
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    return {'odometry': Odometry, 'pose': PoseWithCovarianceStamped}.get(topic.kind, PointCloud2)


class Fuzzer:
    """Publishes defective messages on ``topic_names`` from ``node``, round robin at ``rate_hz``
    messages per second in all, seeded. ``sent`` / ``defects`` count per topic."""

    def __init__(self, node, targets: FuzzTargets, seed: int, rate_hz: float = 45.0,
                 topic_names: Sequence[str] | None = None, namespace: str = '') -> None:
        self.node = node
        self.targets = targets
        self.seed = seed
        self.chooser = RandomChooser(np.random.default_rng(seed))
        names = list(topic_names) if topic_names is not None else \
            [t for t in TOPICS if t != topics.EDGES]
        self.topics = [TOPICS[n] for n in names]
        ns = namespace.rstrip('/')
        self.pubs = {t.name: node.create_publisher(
            _msg_type(t), t.name if t.name.startswith('/') or not ns else f'{ns}/{t.name}',
            _qos_of(t)) for t in self.topics}
        self.sent: Counter[str] = Counter()
        self.defects: Counter[str] = Counter()
        self.running = False
        self._next = 0
        self._timer = node.create_timer(1.0 / rate_hz, self._tick)

    def matched(self) -> bool:
        """Every fuzzed topic has a subscriber (the system is listening)."""
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())

    def _tick(self) -> None:
        if not self.running:
            return
        topic = self.topics[self._next % len(self.topics)]
        self._next += 1
        msg, defects = make_message(self.chooser, topic, self.targets)
        self.pubs[topic.name].publish(msg)
        self.sent[topic.name] += 1
        self.defects.update(f'{topic.name}:{d}' for d in defects)

    def stop(self) -> None:
        self.running = False
        self.node.destroy_timer(self._timer)


def targets_from_scenario(path: str | None, now: Callable[[], float]) -> FuzzTargets:
    """FuzzTargets from a scenario file (beacon ids, receivers, table), or bare ones."""
    if not path:
        return FuzzTargets(now=now)
    from interfaces_py.scenario import load_scenario

    sc = load_scenario(path)
    return FuzzTargets(now=now, beacon_ids=frozenset(b.id for b in sc.beacons),
                       receivers={r.id: (r.x, r.y, r.z) for r in sc.receivers},
                       table=tuple(sc.table))


def main(argv: list[str] | None = None) -> int:
    """``beams-fuzz``: fuzz the inputs of a running system (see the module doc)."""
    ap = argparse.ArgumentParser(prog='beams-fuzz', description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=20.0, help='seconds of fuzzing')
    ap.add_argument('--rate', type=float, default=45.0, help='messages per second, all topics')
    ap.add_argument('--seed', type=int, default=None, help='default: a fresh one (printed)')
    ap.add_argument('--scenario', default=None, help='scenario YAML of the system (beacon ids '
                    'and receivers, for the unknown-id defects)')
    ap.add_argument('--namespace', default='', help='robot namespace of the per-robot topics')
    ap.add_argument('--topics', nargs='*', default=None, choices=sorted(TOPICS),
                    help='default: every input topic but beams/edges')
    args = ap.parse_args(argv)
    import os

    import rclpy
    from rclpy.node import Node

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    seed = args.seed if args.seed is not None else int.from_bytes(os.urandom(4), 'little')
    rclpy.init()
    node = Node('beams_fuzz')
    clock = node.get_clock()
    targets = targets_from_scenario(args.scenario, lambda: clock.now().nanoseconds * 1e-9)
    fuzzer = Fuzzer(node, targets, seed, args.rate, args.topics, args.namespace)
    print(f'beams-fuzz: seed {seed}, {args.rate:g} msg/s on {len(fuzzer.topics)} topics for '
          f'{args.duration:g} s', flush=True)
    try:
        deadline = time.monotonic() + 10.0
        while not fuzzer.matched() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        fuzzer.running = True
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    finally:
        fuzzer.stop()
        print(f'sent {sum(fuzzer.sent.values())}: ' + ', '.join(
            f'{k} {v}' for k, v in sorted(fuzzer.sent.items())), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
