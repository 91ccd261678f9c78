"""Turret motor faults and their correction from the optical switch (pure module, numpy only).

The BeAMS turret angle is taken from the common timer: the same 625 kHz timer steps the motor,
so the angle of timer tick n is 2π·(n − z)/62 400 after the zero reference z given by the optical
switch once per turn (paper Section IV-B, eq. 1). That holds only while the motor follows its
steps. A slipping motor (a belt, a stepper losing steps, a DC motor off its set point) turns at
(1 + ε) times the nominal speed; the ticks still count time exactly, but a turn no longer lasts
62 400 ticks, and an angle computed with the nominal count is wrong by ε·θ (3.6° at θ = 360° for
ε = 1 %, eighty times the bearing noise).

* :class:`SlippingTurretTiming` is the simulator's side: a
  :class:`~beams_sensor.turret.TurretTiming` whose turret really turns ``1 + speed_error`` times
  as fast as the timer commands; the optical switch trips at the true angle 0 and is latched by
  the timer like any edge.
* :class:`TurnRateEstimator` is the sensor's side: it measures the ticks per turn from the
  latched zero references (average over the last ``window`` turns, so the ±1 tick latching error
  shrinks to ±1/window tick) and converts a tick to an angle with the measured count, from the
  latest zero reference (eq. 1 with the measured instead of the nominal steps per turn).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .turret import LINEAR_ANGLE_LAWS, TurretTiming


@dataclass(frozen=True)
class SlippingTurretTiming(TurretTiming):
    """Timer + turret truly turning at ``(1 + speed_error)`` × timer_hz / ticks_per_turn.

    ``speed_error`` [-] (e.g. 0.01: 1 % fast; −0.01: 1 % slow) must be in (−0.5, 0.5). With 0 it
    behaves exactly like :class:`TurretTiming`. Counts are timer counts (exact time); only the
    angle and the zero references follow the true turret.
    """

    speed_error: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.speed_error) and -0.5 < self.speed_error < 0.5):
            raise ValueError(f'speed_error must be in (-0.5, 0.5), got {self.speed_error}')

    @property
    def true_ticks_per_turn(self) -> float:
        """Timer ticks [-] that one true turn of the turret lasts."""
        return self.ticks_per_turn / (1.0 + self.speed_error)

    @property
    def turn_period_s(self) -> float:
        """True duration of one revolution [s]."""
        return self.true_ticks_per_turn / self.timer_hz

    @property
    def omega(self) -> float:
        """True angular speed [rad/s]."""
        return 2.0 * math.pi * self.timer_hz / self.true_ticks_per_turn

    def turret_angle(self, c):
        """True unwrapped turret angle [rad] at continuous count ``c``."""
        return 2.0 * math.pi * (np.asarray(c, dtype=float) - self.zero_count) \
            / self.true_ticks_per_turn

    def zero_references(self, c0: float, c1: float) -> np.ndarray:
        """Latched ticks of the switch instants (true angle 0) in counts [c0, c1)."""
        Tt = self.true_ticks_per_turn
        k0 = math.ceil((c0 - self.zero_count) / Tt - 1e-9)
        k1 = math.ceil((c1 - self.zero_count) / Tt - 1e-9)
        # (a chunk holds one reference or none: on floats, the same arithmetic)
        zc = self.zero_count
        return np.array([math.floor(zc + k * Tt) for k in range(k0, k1)], dtype=np.int64)

    def revolution_start_count(self, k: int) -> float:
        """Continuous count of the switch instant that starts revolution ``k``."""
        return self.zero_count + k * self.true_ticks_per_turn


LINEAR_ANGLE_LAWS.add(SlippingTurretTiming.turret_angle)   # θ at its true turn rate


class TurnRateEstimator:
    """Ticks per turn measured from the optical-switch zero references, and tick -> angle.

    ``nominal_ticks_per_turn`` (62 400) and ``timer_hz`` [Hz] describe the commanded motion;
    ``window`` is the number of turns averaged; ``max_speed_error`` [-] the largest believable
    deviation of a period from the estimate (a period that fits no whole number of turns within it
    means the speed jumped or a reference is spurious: the history restarts from that reference).
    Missed references (a period of about k turns) are bridged.
    """

    def __init__(self, nominal_ticks_per_turn: int, timer_hz: float, *, window: int = 8,
                 max_speed_error: float = 0.05) -> None:
        if not nominal_ticks_per_turn > 0:
            raise ValueError(f'nominal_ticks_per_turn must be > 0, got {nominal_ticks_per_turn}')
        if not timer_hz > 0:
            raise ValueError(f'timer_hz must be > 0 Hz, got {timer_hz}')
        if int(window) != window or window < 1:
            raise ValueError(f'window must be an integer >= 1 turn, got {window}')
        if not 0 < max_speed_error < 0.5:
            raise ValueError(f'max_speed_error must be in (0, 0.5), got {max_speed_error}')
        self.nominal = float(nominal_ticks_per_turn)
        self.timer_hz = float(timer_hz)
        self.window = int(window)
        self.max_speed_error = float(max_speed_error)
        self._refs: deque[tuple[int, int]] = deque(maxlen=self.window + 1)   # (tick, turn index)
        self.resets = 0
        self.missed = 0

    def reset(self) -> None:
        """Forget the references (the capture stream restarted: its ticks start again)."""
        self._refs.clear()

    def _turns_since_last(self, tick: int) -> tuple[int, bool]:
        """(whole turns since the newest reference, whether the period fits them)."""
        n_f = (tick - self._refs[-1][0]) / self.ticks_per_turn
        n = max(1, round(n_f))
        return n, abs(n_f / n - 1.0) <= self.max_speed_error

    @property
    def started(self) -> bool:
        """True once a zero reference arrived (angles can be computed)."""
        return bool(self._refs)

    def fits(self, tick: int) -> bool:
        """Whether reference ``tick`` continues the history (a whole number of measured turns
        after the newest one, within max_speed_error) — False means :meth:`add` will restart."""
        if not self._refs or int(tick) <= self._refs[-1][0]:
            return True
        return self._turns_since_last(int(tick))[1]

    def add(self, tick: int) -> None:
        """A latched zero reference [timer tick], in increasing order (repeats are ignored)."""
        tick = int(tick)
        if not self._refs:
            self._refs.append((tick, 0))
            return
        last, turn = self._refs[-1]
        if tick <= last:
            return
        n, ok = self._turns_since_last(tick)
        if not ok:
            self.resets += 1
            self._refs.clear()
            self._refs.append((tick, 0))
            return
        self.missed += n - 1
        self._refs.append((tick, turn + n))

    @property
    def measured(self) -> bool:
        """True once two zero references give a measured period."""
        return len(self._refs) >= 2

    @property
    def ticks_per_turn(self) -> float:
        """Measured ticks per turn (the nominal count until two references arrived)."""
        if len(self._refs) < 2:
            return self.nominal
        (t0, k0), (t1, k1) = self._refs[0], self._refs[-1]
        return (t1 - t0) / (k1 - k0)

    @property
    def turn_rate_hz(self) -> float:
        """Measured turret speed [turn/s] (NaN before two references)."""
        return self.timer_hz / self.ticks_per_turn if self.measured else math.nan

    @property
    def speed_error(self) -> float:
        """Measured relative speed error [-]: nominal / measured ticks per turn − 1."""
        return self.nominal / self.ticks_per_turn - 1.0 if self.measured else math.nan

    def last_reference(self, tick: float) -> float | None:
        """The zero reference [tick] that starts the turn holding ``tick`` (extrapolated with the
        measured period when ``tick`` is outside the kept history); None before any reference."""
        if not self._refs:
            return None
        ticks = [r[0] for r in self._refs]
        T = self.ticks_per_turn
        i = bisect.bisect_right(ticks, tick) - 1
        if i < 0:
            return ticks[0] - math.ceil((ticks[0] - tick) / T) * T
        z = ticks[i]
        if i == len(ticks) - 1 and tick - z >= T:
            z += math.floor((tick - z) / T) * T
        return float(z)

    def angle(self, tick: float, corrected: bool = True) -> float:
        """Turret angle [rad, in [0, 2π)] at ``tick`` [timer tick, may be fractional]: ticks since
        the latest zero reference over the measured (``corrected``) or the nominal ticks per turn
        (what a sensor that ignores the slip computes)."""
        z = self.last_reference(tick)
        if z is None:
            raise ValueError('no zero reference yet: the angle is unknown')
        T = self.ticks_per_turn if corrected else self.nominal
        return (2.0 * math.pi * (tick - z) / T) % (2.0 * math.pi)

    def span(self, ticks: float, corrected: bool = True) -> float:
        """Angle [rad] swept in ``ticks`` timer ticks (an angular window Φ_w, eq. 23)."""
        return 2.0 * math.pi * ticks / (self.ticks_per_turn if corrected else self.nominal)
