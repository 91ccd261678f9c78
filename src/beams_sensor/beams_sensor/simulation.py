"""The simulated turret, revolution by revolution: what a real turret's PIC would capture (no ROS).

``TurretSimulator`` owns the simulated world of one turret: its motor timing (with slip), its
optics and receiver, the beacons it can see, the fault injection (occlusions, mirror images), and
the schedule of the simulation against the robot's ground-truth pose history. ``step(now,
poses)`` simulates the capture stream from where the last call stopped up to what the ground truth
covers (a few milliseconds behind the clock), in chunks that never cross a zero reference, and
returns them; ``capture_events`` turns a chunk's capture into the EDGES records a real driver
publishes (``interfaces_py.layouts.EDGES``), which ``bearings.BearingsDecoder`` decodes — the
same path for the simulator, a real turret and the offline pipeline.

Why chunks and not whole revolutions: a bearing is news for the localization as soon as its
window has closed. Simulating (hence decoding and publishing) a revolution only once it is over
delays every bearing by up to a revolution (100 ms) plus the wait for the ground truth; in the
turns the heading then drifts on odometry for that long, and the run's heading error was twice
its posterior Cramér–Rao bound (docs/bounds.md). The stream is continuous across chunks
(``turret.simulate_counts``: every nominal edge belongs to exactly one chunk).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from interfaces_py import layouts
from interfaces_py.pose_history import TwistPoseHistory

from .motor import SlippingTurretTiming
from .turret import (BeaconEmitter, Capture, ReceiverModel, TurretTiming, capture_margin,
                     find_windows, simulate_counts)


@dataclass(frozen=True)
class TurretFaults:
    """Simulated faults (docs/faults_physics.md): beacons hidden from the turret, and a share of
    the detections that are mirror images of a beacon in a shiny wall (line x1, y1, x2, y2)."""

    occluded_beacons: frozenset = frozenset()
    reflection_rate: float = 0.0
    reflection_wall: tuple[float, float, float, float] = (0.0, 2.3, 3.0, 2.3)
    reflection_gain: float = 0.5


@dataclass(frozen=True)
class CaptureChunk:
    """The capture of counts [c0, c1) of revolution k, which started at t0 [s] (its zero
    reference; the chunk that starts a revolution holds that reference)."""

    k: int
    t0: float
    capture: Capture

    @property
    def count_range(self) -> tuple[float, float]:
        return self.capture.count_range


class TurretSimulator:
    """A turret's physics and schedule (see the module doc)."""

    def __init__(self, timing: SlippingTurretTiming, receiver: ReceiverModel,
                 mount: tuple[float, float, float], rng: np.random.Generator,
                 fault_rng: np.random.Generator, *, faults: TurretFaults = TurretFaults(),
                 max_catch_up: int = 3, ground_truth_wait_s: float = 0.25,
                 ground_truth_timeout_s: float = 0.5) -> None:
        self.timing = timing
        self.receiver = receiver
        self.mount = tuple(float(v) for v in mount)
        self.rng, self.fault_rng = rng, fault_rng      # faults: a stream of their own
        self._faults = faults
        self.max_catch_up = int(max_catch_up)
        self.gt_wait_s, self.gt_timeout_s = float(ground_truth_wait_s), float(ground_truth_timeout_s)
        self.emitters: dict[int, BeaconEmitter] = {}
        self.next_count: float | None = None     # simulated up to this timer count
        self._visible: list[BeaconEmitter] = []
        self._visible_k: int | None = None
        self._visible_of: dict | None = None
        self.counts = {'revolutions_skipped': 0, 'revolution_without_ground_truth': 0,
                       'revolution_ground_truth_stale': 0, 'reflections_injected': 0,
                       'chunks_extrapolated': 0}
        self._reflection_credit = 0.0
        self._clock_of = None                    # the timing _clock was made for

    @property
    def faults(self) -> TurretFaults:
        return self._faults

    @faults.setter
    def faults(self, faults: TurretFaults) -> None:
        """New faults apply from the next chunk (the revolution's visible set is redrawn)."""
        self._faults = faults
        self._visible_k = None

    def visible_emitters(self) -> list[BeaconEmitter]:
        """What the turret can see this revolution: the beacons not occluded, plus mirror
        images of some of them in the reflection wall: same code and clock (a valid identity),
        position mirrored, intensity × reflection_gain, simulated with the same physics. For a
        share r of the detections to be reflections, r / (1 − r) images per visible beacon are
        due per revolution: the fraction accumulates and each whole image goes to a beacon drawn
        at random (glints come and go; the count stays exact). Images carry the id −(id + 1) so
        the capture's ground truth tells them apart."""
        f = self.faults
        out = [e for bid, e in sorted(self.emitters.items()) if bid not in f.occluded_beacons]
        if f.reflection_rate <= 0:
            self._reflection_credit = 0.0
        elif out:
            self._reflection_credit += f.reflection_rate / (1.0 - f.reflection_rate) * len(out)
            n = min(int(self._reflection_credit), len(out))
            self._reflection_credit -= n
            x1, y1, x2, y2 = f.reflection_wall
            L = math.hypot(x2 - x1, y2 - y1)
            nx, ny = -(y2 - y1) / L, (x2 - x1) / L          # unit normal of the mirror line
            for i in self.fault_rng.choice(len(out), size=n, replace=False):
                e = out[int(i)]
                s = 2.0 * ((e.x - x1) * nx + (e.y - y1) * ny)
                out.append(dataclasses.replace(
                    e, beacon_id=-(e.beacon_id + 1), x=e.x - s * nx, y=e.y - s * ny,
                    power_w_sr=e.power_w_sr * f.reflection_gain))
        return out

    # The shortest chunk worth simulating [turns]: below it the per-call cost dominates.
    MIN_CHUNK_TURNS = 1.0 / 64.0

    def step(self, now: float, poses: TwistPoseHistory) -> list[CaptureChunk]:
        """Simulate the capture stream from where the last call stopped up to the latest count
        the ground truth covers (``poses.last_time``), in chunks split at the zero references.
        When the ground truth lags the clock ``now`` [s] by more than ground_truth_wait_s, the
        stream advances to now − ground_truth_wait_s with the pose extrapolated from the last
        sample's twist. Counted and skipped (by revolution started in the skipped span): counts
        before any ground truth, counts whose ground truth is older than ground_truth_timeout_s,
        and all but the last max_catch_up revolutions when the process was late."""
        tm = self.timing
        Tt = tm.true_ticks_per_turn          # a true turn [ticks] (motor slip: not 62 400)
        if self._clock_of is not tm:
            self._clock, self._clock_of = _clock(tm), tm
        count_at, time_at = self._clock
        now_c = count_at(now)
        if self.next_count is None:          # the stream starts at the first zero reference
            self.next_count = tm.revolution_start_count(
                math.ceil((now_c - tm.zero_count) / Tt - 1e-9))
        last = poses.last_time
        if not poses:
            self._skip(now_c, 'revolution_without_ground_truth')
            return []
        gt_c = count_at(last)
        target = min(now_c, max(gt_c, count_at(now - self.gt_wait_s)))
        if time_at(target) - last > self.gt_timeout_s:
            self._skip(target, 'revolution_ground_truth_stale')
            return []
        if target - self.next_count > self.max_catch_up * Tt:
            self._skip(target - self.max_catch_up * Tt, 'revolutions_skipped')
        if target - self.next_count < self.MIN_CHUNK_TURNS * Tt:
            return []
        if target > gt_c + 1.0:      # the ground truth lagged: the pose is extrapolated
            self.counts['chunks_extrapolated'] += 1
        out = []
        margin = capture_margin(self.receiver, tm.timer_hz)
        while self.next_count < target:
            k = self._revolution_of(self.next_count)
            c0, c1 = self.next_count, min(target, tm.revolution_start_count(k + 1))
            # the visible set (mirror images drawn) once per revolution, or when the beacons change
            if k != self._visible_k or self._visible_of is not self.emitters:
                self._visible, self._visible_k = self.visible_emitters(), k
                self._visible_of = self.emitters
            windows = find_windows(self._visible, poses, c0 - margin, c1 + margin, timing=tm,
                                   receiver=self.receiver, mount=self.mount)
            if windows and c1 < tm.revolution_start_count(k + 1):
                # End a chunk between windows, never inside one (nor within the margin the
                # receiver's AGC and the decoder's group timeout look across): each window is
                # then captured and decoded whole, in one chunk, as in one revolution.
                for w in sorted(windows, key=lambda w: w.rise_count, reverse=True):
                    if w.rise_count - margin < c1 < w.fall_count + margin:
                        c1 = w.rise_count - margin
                if c1 <= c0:
                    break                    # a window is still open: the next call
            cap = simulate_counts(self._visible, poses, c0, c1, timing=tm,
                                  receiver=self.receiver, mount=self.mount, rng=self.rng,
                                  windows=windows)
            if cap.windows:
                self.counts['reflections_injected'] += sum(w.beacon_id < 0 for w in cap.windows)
            out.append(CaptureChunk(k, time_at(tm.revolution_start_count(k)), cap))
            self.next_count = c1
        return out

    def edges_message(self, chunk: CaptureChunk) -> tuple[np.ndarray, float, int]:
        """What a driver publishes for ``chunk``: its EDGES records ending with the end-of-batch
        marker (the decoder closes the chunk's last window at once), the message stamp (EDGES
        convention: the instant of its first zero reference, else of its first event) and the
        tick up to which the capture is complete."""
        end = int(math.floor(chunk.count_range[1]))
        rows = _capture_rows(chunk.capture, end_tick=end)
        zeros = [r[0] for r in rows if r[2] == layouts.EDGE_ZERO_REFERENCE]
        ref = zeros[0] if zeros else rows[0][0]
        events = np.array(rows, dtype=_EDGES_DTYPE)
        return events, _clock(self.timing)[1](float(ref)), end

    def _revolution_of(self, c: float) -> int:
        """The revolution counts c lies in (its zero reference at or before c)."""
        tm = self.timing
        return math.floor((c - tm.zero_count) / tm.true_ticks_per_turn + 1e-9)

    def _skip(self, c: float, reason: str) -> None:
        """Advance the stream without simulating it to the first zero reference at or after
        count c (the decoder then resumes on a reference); the revolutions started in the
        skipped span are counted under ``reason``."""
        if c <= self.next_count:
            return
        k0 = self._revolution_of(self.next_count)
        k = self._revolution_of(c)
        start = self.timing.revolution_start_count(k)
        if start < c - 1e-6:
            k, start = k + 1, self.timing.revolution_start_count(k + 1)
        self.counts[reason] += max(k - k0, 0)
        self.next_count = start


def _clock(tm):
    """(count_at, time_at) of timing ``tm`` on floats: TurretTiming's formulas (both timings
    here inherit them), the methods themselves for any other."""
    if type(tm).count_at is TurretTiming.count_at and type(tm).time_at is TurretTiming.time_at:
        t0, f = tm.t0_s, tm.timer_hz
        return (lambda t: (t - t0) * f), (lambda c: t0 + c / f)
    return (lambda t: float(tm.count_at(t))), (lambda c: float(tm.time_at(c)))


def capture_events(cap: Capture, end_tick: int | None = None) -> np.ndarray:
    """The EDGES records of a capture: its zero references (kind 1) and receiver edges (kind 0,
    level after the edge), in tick order — what a real turret driver publishes — followed, with
    ``end_tick``, by the end-of-batch marker (kind 2) at that tick."""
    rows = _capture_rows(cap, end_tick)
    return np.array(rows, dtype=_EDGES_DTYPE) if rows else layouts.EDGES.empty(0)


_EDGES_DTYPE = layouts.EDGES.dtype
assert _EDGES_DTYPE.names == ('tick', 'level', 'kind')


def _capture_rows(cap: Capture, end_tick: int | None = None) -> list[tuple[int, int, int]]:
    """:func:`capture_events` as (tick, level, kind) rows (a chunk holds a few dozen events)."""
    rows = [(t, 0, layouts.EDGE_ZERO_REFERENCE) for t in cap.zero_ticks.tolist()]
    rows += [(t, lv, layouts.EDGE_CAPTURE) for t, lv in zip(cap.ticks.tolist(),
                                                            cap.levels.tolist())]
    rows.sort(key=_tick_of)                # stable: a zero reference before an edge of its tick
    if end_tick is not None:
        rows.append((max(int(end_tick), rows[-1][0] if rows else int(end_tick)), 0,
                     layouts.EDGE_END_OF_BATCH))
    return rows


def _tick_of(row: tuple) -> int:
    return row[0]
