"""IR-LPS time slots: one basic locating cell serving several robots (pure logic, no ROS).

Why slots. Every robot carries the same kind of IMDD emitter on the same carrier f0 = 4 MHz
(Section II). Two emitters on at once add, at every receiver, as two phasors of one frequency;
the DPOA estimator of eq. (14) then measures the phase of their sum -- a position somewhere
between the robots, wrong for both. The paper locates one robot per cell; to serve several, the
emitters take turns (time-division multiple access): in slot k only robot ``order[k mod n]``
emits and the receivers measure it.

Timing. Slot k spans [epoch + k slot_s, epoch + (k + 1) slot_s) on the common clock; with epoch 0
every emitter derives the plan from a synchronised clock alone. A robot listed m times in
``order`` gets m slots per cycle: its DPOA rate is m / (len(order) slot_s).

F4 at a slot change. The I and Q dc outputs of every receiver pass the first-order F4 (Section
V-B, 32 Hz, tau = 1/(2 pi f_3dB) = 4.97 ms). At the start of a slot the F4 input jumps from the
previous robot's DPOAs to this robot's, and the output settles as exp(-t/tau); within the slot
it tracks the moving robot with the ramp lag of Section V-B. The cell reads the DPOAs at the end
of the slot (``measure_time``), a switch-over guard before the next emitter starts: a 100 ms slot
leaves e^-20 = 2e-9 of the jump, a 50 ms slot 5e-5 (0.1 mm for a 2 m jump in range difference).
The filter is modelled on the receivers' ranges (the same linear model as ``frontend.F4Lag``:
for the phase jumps between robots of one cell, at most ~0.25 rad at 4 MHz, filtering I and Q
and taking the angle differs from filtering the phase only at second order, inside the residual).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def settle_residual(settle_s: float, cutoff_hz: float) -> float:
    """Share of a step still present at the output of a first-order filter of 3 dB cutoff
    ``cutoff_hz`` [Hz] after ``settle_s`` [s]: exp(-settle_s / tau), tau = 1/(2 pi f_3dB)."""
    return math.exp(-settle_s * 2.0 * math.pi * cutoff_hz)


@dataclass(frozen=True)
class SlotPlan:
    """Which robot's emitter the cell measures when.

    ``slot_s`` [s] is the slot length, ``order`` the robots' namespaces, one per slot of a cycle
    (a namespace may repeat), ``guard_s`` [s] the switch-over guard: the DPOAs of slot k are read
    at ``measure_time(k)`` = end of the slot - guard_s. ``epoch_s`` [s] is the start of slot 0.
    """

    slot_s: float
    order: tuple[str, ...]
    guard_s: float = 0.001
    epoch_s: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.slot_s, (int, float)) and math.isfinite(self.slot_s)
                and self.slot_s > 0):
            raise ValueError(f'slot_s: must be a finite number > 0 [s], got {self.slot_s!r}')
        if not self.order or not all(isinstance(o, str) and o for o in self.order):
            raise ValueError(f'order: must be a non-empty list of robot namespaces, got '
                             f'{list(self.order)!r}')
        if not (math.isfinite(self.guard_s) and 0.0 <= self.guard_s < self.slot_s):
            raise ValueError(f'guard_s: must be in [0, slot_s = {self.slot_s}) [s], got '
                             f'{self.guard_s!r}')
        object.__setattr__(self, 'order', tuple(self.order))

    @property
    def n_slots(self) -> int:
        """Slots per cycle."""
        return len(self.order)

    @property
    def cycle_s(self) -> float:
        """Length of one cycle of the plan [s]."""
        return self.slot_s * len(self.order)

    @property
    def robots(self) -> tuple[str, ...]:
        """The distinct robots of the plan, in order of first appearance."""
        return tuple(dict.fromkeys(self.order))

    @property
    def settle_s(self) -> float:
        """Time the F4 has to settle after the emitter switch before the readout [s]."""
        return self.slot_s - self.guard_s

    def rate_hz(self, robot: str) -> float:
        """DPOA batches per second the plan gives ``robot`` [Hz] (0 if it has no slot)."""
        return self.order.count(robot) / self.cycle_s

    def index_at(self, t: float) -> int:
        """Index of the slot containing time ``t`` [s]."""
        return math.floor((t - self.epoch_s) / self.slot_s)

    def bounds(self, k: int) -> tuple[float, float]:
        """(start, end) of slot ``k`` [s]; the slot is [start, end)."""
        start = self.epoch_s + k * self.slot_s
        return start, start + self.slot_s

    def start_ns(self, k: int) -> int:
        """Start of slot ``k`` in integer nanoseconds (exact stamps: at 1.8e9 s a float64 second
        count only resolves 0.2 us)."""
        return round(self.epoch_s * 1e9) + k * round(self.slot_s * 1e9)

    def robot_of(self, k: int) -> str:
        """The robot whose emitter is on in slot ``k``."""
        return self.order[k % len(self.order)]

    def measure_time(self, k: int) -> float:
        """Instant the DPOAs of slot ``k`` are read [s]: slot end minus the guard."""
        return self.epoch_s + (k + 1) * self.slot_s - self.guard_s


class SlotScheduler:
    """Walks the slots in order: which slots' readout instants have passed and are not done yet.

    The slots are processed strictly in order (the F4 chain carries state from one slot to the
    next). When the caller fell behind by more than ``max_backlog`` slots, the oldest pending
    ones are dropped and counted in ``skipped``.
    """

    def __init__(self, plan: SlotPlan, max_backlog: int | None = None) -> None:
        self.plan = plan
        self.max_backlog = max(1, plan.n_slots if max_backlog is None else int(max_backlog))
        self.next_k: int | None = None
        self.skipped = 0

    def start(self, now: float) -> None:
        """Begin with the first slot starting at or after ``now`` [s] (a partial slot is not
        measured: its F4 may not have settled on a known emitter)."""
        k = self.plan.index_at(now)
        self.next_k = k if self.plan.bounds(k)[0] >= now else k + 1

    def pending(self, now: float) -> list[int]:
        """Slots whose readout instant is at or before ``now`` [s], oldest first."""
        if self.next_k is None:
            self.start(now)
        # The last slot with t_m <= now is index_at(now + guard) - 1; start one above and step
        # down so that rounding of the slot arithmetic cannot hide a slot due exactly now.
        last = self.plan.index_at(now + self.plan.guard_s)
        while last >= self.next_k and self.plan.measure_time(last) > now:
            last -= 1
        if last < self.next_k:
            return []
        first = self.next_k
        if last - first + 1 > self.max_backlog:
            self.skipped += last - self.max_backlog + 1 - first
            first = last - self.max_backlog + 1
            self.next_k = first
        return list(range(first, last + 1))

    def done(self, k: int) -> None:
        """Mark slot ``k`` (and every earlier slot) as processed."""
        if self.next_k is None or k + 1 > self.next_k:
            self.next_k = k + 1


def first_order_piecewise_linear(y0: np.ndarray, t: np.ndarray, x: np.ndarray,
                                 tau_s: float) -> np.ndarray:
    """Output at ``t[-1]`` of the first-order filter tau y' = x - y started at ``y0`` at
    ``t[0]``, for an input linear between the samples ``x`` (shape (m, ...)) at times ``t``.

    Per segment of slope r = (x_b - x_a)/dt, the exact solution is (Section V-B's first-order F4)
        y_b = e y_a + (1 - e) x_a + (1 - tau (1 - e) / dt) (x_b - x_a),  e = exp(-dt / tau)
    so a ramp ends up trailing by r tau, whatever the sampling.
    """
    y = np.asarray(y0, dtype=float).copy()
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    for a in range(len(t) - 1):
        dt = t[a + 1] - t[a]
        if dt <= 0:
            raise ValueError(f't: sample times must increase, got {t[a]} then {t[a + 1]}')
        e = math.exp(-dt / tau_s)
        y = e * y + (1.0 - e) * x[a] + (1.0 - tau_s * (1.0 - e) / dt) * (x[a + 1] - x[a])
    return y


class SharedF4:
    """The F4 of every receiver of the cell, shared by the robots that take turns on it.

    State: the input and output at the time of the last readout. A readout of slot [t_start,
    t_m] holds the previous input until t_start (the previous emitter was on until then), steps
    to this robot's input there and follows it, piecewise linear, to t_m.
    """

    def __init__(self, cutoff_hz: float) -> None:
        if not cutoff_hz > 0:
            raise ValueError(f'cutoff_hz: must be > 0, got {cutoff_hz!r}')
        self.tau_s = 1.0 / (2.0 * math.pi * float(cutoff_hz))
        self._state: tuple[float, np.ndarray, np.ndarray] | None = None   # t, x, y

    def reset(self) -> None:
        """Forget the state (an emitter's slot went unmeasured: its input is unknown)."""
        self._state = None

    def measure(self, t_start: float, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """F4 output at ``t[-1]`` for this slot's input ``x`` (shape (m, n_receivers), ranges
        [m]) sampled at ``t`` (``t[0]`` = ``t_start``, increasing). Without a previous state
        the filter starts settled on ``x[0]``."""
        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float)
        if t.size == 0 or x.shape[0] != t.size:
            raise ValueError(f'x: expected one row per time of t ({t.size}), got {x.shape}')
        if self._state is None or self._state[0] > t_start or self._state[1].shape != x[0].shape:
            y0 = x[0].copy()
        else:
            t_prev, x_prev, y_prev = self._state
            hold = math.exp(-(t_start - t_prev) / self.tau_s)   # previous input held
            y0 = x_prev + (y_prev - x_prev) * hold
        y = first_order_piecewise_linear(y0, t, x, self.tau_s)
        self._state = (float(t[-1]), x[-1].copy(), y.copy())
        return y
