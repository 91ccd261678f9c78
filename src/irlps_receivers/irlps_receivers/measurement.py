"""One IR-LPS readout of an emitter, as the receivers node publishes it (no ROS).

``emitter_position`` places the robot's IRED in map from its base pose and mounting;
``SingleEmitterCell`` measures one emitter (one robot alone on the cell): the link state at the
emitter (eq. 1-12: SNR_eff, the receivers above threshold, the main receiver), the F4 lag of a
moving robot (Section V-B) and the noisy DPOA of eq. (14); ``SlottedCell`` measures several
robots taking turns in time slots (which slot is due, its F4 input over the slot, the shared F4,
the readout); ``dpoa_records`` writes the pairs as DPOA records (``interfaces_py.layouts.DPOA``).
The receivers node, the offline pipeline and the tests share these: the node only converts
messages to emitter positions and publishes what these return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from interfaces_py import layouts
from interfaces_py.planar import mount_point
from interfaces_py.pose_history import PoseHistory

from .cell import LinkState, ReceiverCell
from .frontend import F4Lag
from .slots import SharedF4, SlotPlan, SlotScheduler


def emitter_position(x: float, y: float, yaw: float, z: float, offset) -> np.ndarray:
    """The emitter (offset (x, y, z) on base_link) in map for base_link at (x, y, yaw), height
    z of base_link (0 on the floor)."""
    ox, oy, oz = (float(v) for v in offset)
    ex, ey, _, _ = mount_point(x, y, yaw, ox, oy)
    return np.array([ex, ey, z + oz])


def dpoa_records(cell: ReceiverCell, state: LinkState, estimate: np.ndarray,
                 receiver_ids: np.ndarray, time_s: float) -> np.ndarray:
    """The DPOA records of one readout: one per receiver above threshold paired with the main
    one; ``estimate`` (N,) the DPOAs [rad] of every receiver vs the main (eq. 14)."""
    pairs = np.flatnonzero(state.pair_mask[0]).tolist()
    if not pairs:
        return layouts.DPOA.empty(0)
    main = int(state.main_index[0])
    pos = cell.receivers.tolist()
    ids = receiver_ids.tolist()
    est = estimate.tolist()
    snr = state.snr_eff_db[0].tolist()
    var = state.range_difference_var_m2[0].tolist()
    ref_var = float(state.reference_var_m2[0])
    k = cell.hw.metres_per_radian
    ref_x, ref_y, ref_z = pos[main]
    # one row per pair, in the DPOA field order (x, y, z, receiver_id, reference_id, ref_x,
    # ref_y, ref_z, dpoa, range_difference, snr_eff_db, variance, reference_variance, time)
    return np.array([(*pos[i], ids[i], ids[main], ref_x, ref_y, ref_z, est[i], est[i] * k,
                      snr[i], var[i], ref_var, time_s) for i in pairs], dtype=_DPOA_DTYPE)


_DPOA_DTYPE = layouts.DPOA.dtype
assert _DPOA_DTYPE.names == ('x', 'y', 'z', 'receiver_id', 'reference_id', 'ref_x', 'ref_y',
                             'ref_z', 'dpoa', 'range_difference', 'snr_eff_db', 'variance',
                             'reference_variance', 'time')


class SingleEmitterCell:
    """The cell serving one robot: ``measure(t, emitter)`` gives that instant's DPOA records
    (None when fewer than two receivers see the emitter: CI < 2)."""

    def __init__(self, cell: ReceiverCell, receiver_ids, rng: np.random.Generator, *,
                 f4_lag: bool = True) -> None:
        self.cell = cell
        self.receiver_ids = np.asarray(receiver_ids, dtype=np.uint32)
        self.rng = rng
        self.lag = F4Lag(cell.hw.f4_cutoff_hz) if f4_lag else None
        self.last_state: LinkState | None = None

    def reset_lag(self) -> None:
        """The F4 restarts settled (after a blackout the filtered phasor decays to zero)."""
        if self.lag is not None:
            self.lag = F4Lag(self.cell.hw.f4_cutoff_hz)

    def measure(self, t: float, emitter: np.ndarray) -> np.ndarray | None:
        state = self.cell.evaluate(emitter)
        self.last_state = state
        truth = None
        if self.lag is not None:   # the F4 lag of a moving robot (Section V-B)
            truth = lagged_truth(self.lag.update(t, state.ranges_m[0]), state)
        if not state.pair_mask[0].any():
            return None
        est = self.cell.draw_dpoa(state, self.rng, truth)[0]
        return dpoa_records(self.cell, state, est, self.receiver_ids, 0.0)


def lagged_truth(lagged_ranges: np.ndarray, state: LinkState) -> np.ndarray | None:
    """The true DPOA ranges seen through the F4: each receiver's lagged range minus the main
    receiver's, shape (1, N) as ``ReceiverCell.draw_dpoa`` takes it; None without a main receiver
    (CI 0 at the emitter)."""
    main = state.main_index[0]
    if main < 0:
        return None
    return (lagged_ranges - lagged_ranges[main])[None, :]


def slot_samples(track: PoseHistory, t_start: float, t_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool] | None:
    """The emitter's input to the F4 over one slot [t_start, t_m]: (times, positions, p_m,
    fresh), p_m the position at the readout instant.
    Times run from the slot start (or the robot's first sample inside the slot: ``fresh`` =
    True, the F4 then starts settled on it) over the samples in between to the readout instant
    ``t_m``, positions interpolated at both ends. None when the track has no pose at ``t_m``."""
    p_m = track.at(t_m)
    if p_m is None:                          # no pose before the readout instant
        return None
    p_m = np.array(p_m)
    p_s = track.at(t_start)
    ts, ps = track.between(t_start, t_m)
    fresh = p_s is None
    if fresh:
        # The robot's first poses fall inside this slot: its input before them is unknown.
        if ts.size == 0:
            ts, ps = np.array([t_m]), p_m[None, :]
        t_start, p_s = float(ts[0]), ps[0]
        ts, ps = ts[1:], ps[1:]
    times = np.concatenate([[t_start], ts, [t_m]])
    positions = np.vstack([p_s, ps, p_m])
    if times[-1] <= times[-2]:               # readout on the first sample itself
        times, positions = times[:-1], positions[:-1]
    return times, positions, p_m, fresh


# Outcomes of a slot (``SlotReadout.outcome``): published, or why nothing was.
MEASURED, NO_PAIR, BLACKED_OUT = 'measured', 'no_pair', 'blacked_out'
# a slot whose robot had no usable pose (counted per robot as 'slots_missed.<reason>')
NO_POSE, POSE_LATE, NO_POSE_BEFORE_READOUT = 'no_pose', 'pose_late', 'no_pose_before_readout'
MISSED = (NO_POSE, POSE_LATE, NO_POSE_BEFORE_READOUT)


@dataclass(frozen=True)
class SlotReadout:
    """What one time slot gave: its index ``k``, robot, start (``stamp_ns``, integer ns: the
    batch's header.stamp), ``outcome`` (MEASURED, NO_PAIR, BLACKED_OUT or one of MISSED), the
    link state at the readout when evaluated and the DPOA records when MEASURED."""

    k: int
    robot: str
    stamp_ns: int
    outcome: str
    state: LinkState | None = None
    records: np.ndarray | None = None


class SlottedCell:
    """The cell serving several robots, one per time slot (:mod:`irlps_receivers.slots`).

    ``tracks`` holds each robot's emitter positions (the caller adds the poses it accepts);
    ``process(now)`` measures every slot whose readout instant has passed, strictly in order (the
    shared F4 carries state from slot to slot): a slot waits for its robot's first pose after
    the readout instant (to interpolate the pose there), at most ``pose_wait_s``, and is given
    up (MISSED) when that pose is late, stale (older than ``pose_timeout_s``) or absent. The
    DPOAs of a slot are read at its end minus the guard, after the F4 settled on the emitter,
    with the F4 lag of the robot's motion and the residual of the previous emitter
    (``apply_f4_lag``); ``time`` of each record = readout instant - slot start."""

    def __init__(self, cell: ReceiverCell, receiver_ids, rng: np.random.Generator,
                 plan: SlotPlan, *, pose_timeout_s: float, pose_wait_s: float,
                 history_s: float | None = None, f4_lag: bool = True) -> None:
        self.cell = cell
        self.receiver_ids = np.asarray(receiver_ids, dtype=np.uint32)
        self.rng = rng
        self.plan = plan
        self.pose_timeout_s = float(pose_timeout_s)
        self.pose_wait_s = float(pose_wait_s)
        self.f4_lag = f4_lag
        self.f4 = SharedF4(cell.hw.f4_cutoff_hz)
        # The backlog kept covers the pose wait: a slot waiting for its pose is not dropped.
        self.scheduler = SlotScheduler(plan, plan.n_slots + 1 + math.ceil(
            self.pose_wait_s / plan.slot_s))
        history = 2.0 + plan.cycle_s if history_s is None else history_s
        self.tracks = {ns: PoseHistory(history, angle=None) for ns in plan.robots}
        self.slots_measured = 0

    def process(self, now: float, *, blackout: bool = False) -> list[SlotReadout]:
        """The slots due at ``now`` [s], in order (see the class doc). ``blackout``: no
        receiver gets the emitter (fault injection): the F4 runs, nothing is drawn."""
        plan, sched = self.plan, self.scheduler
        out = []
        for k in sched.pending(now):
            robot = plan.robot_of(k)
            track = self.tracks[robot]
            t_m = plan.measure_time(k)
            latest = track.last_time
            if latest < t_m:
                stale = latest < t_m - self.pose_timeout_s
                if not stale and now - t_m < self.pose_wait_s:
                    break                        # its pose is on the way: wait
                self.f4.reset()                  # this emitter's input is unknown
                out.append(SlotReadout(k, robot, plan.start_ns(k),
                                       NO_POSE if stale else POSE_LATE))
                sched.done(k)
                continue
            readout = self._measure(k, robot, track, blackout)
            if readout is None:
                self.f4.reset()
                readout = SlotReadout(k, robot, plan.start_ns(k), NO_POSE_BEFORE_READOUT)
            out.append(readout)
            sched.done(k)
        return out

    def _measure(self, k: int, robot: str, track: PoseHistory,
                 blackout: bool) -> SlotReadout | None:
        t_start, _ = self.plan.bounds(k)
        t_m = self.plan.measure_time(k)
        samples = slot_samples(track, t_start, t_m)
        if samples is None:
            return None
        times, positions, p_m, fresh = samples
        if fresh:
            self.f4.reset()                      # the F4 starts settled on its first sample
        state = self.cell.evaluate(p_m)
        truth = None
        if self.f4_lag:
            ranges = np.linalg.norm(positions[:, None, :] - self.cell.receivers[None, :, :],
                                    axis=2)
            truth = lagged_truth(self.f4.measure(float(times[0]), times, ranges), state)
        self.slots_measured += 1
        stamp_ns = self.plan.start_ns(k)
        if blackout:
            return SlotReadout(k, robot, stamp_ns, BLACKED_OUT, state)
        if not state.pair_mask[0].any():         # CI < 2 at the robot: nothing to measure
            return SlotReadout(k, robot, stamp_ns, NO_PAIR, state)
        est = self.cell.draw_dpoa(state, self.rng, truth)[0]
        return SlotReadout(k, robot, stamp_ns, MEASURED, state,
                           dpoa_records(self.cell, state, est, self.receiver_ids,
                                        self.plan.settle_s))
