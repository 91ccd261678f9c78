"""BeAMS error model (Section VI and VII-E): bias of the window, variance of the bearing.

Pure module. Angles in radians unless a name says ``_deg``.

* p0 = N0 / (N0 + N1), the probability that the threshold is crossed during an OFF symbol
  (Section VI-B); φ0 = ω·T0 the OFF angle (eq. 8).
* Φ_w = Φ_f − Φ_r has mean φ_W − p0·φ0 (eq. 24): bias −p0·φ0.
* Φ_b = (Φ_r + Φ_f)/2 is unbiased (eq. 16) and its variance is at most p0·φ0²/6 (eq. 22).
* The "AND hypothesis" (VII-E) lengthens every OFF period by the shortest burst the receiver
  reacts to, which changes the effective p0 and φ0 to use in eq. 22 and 24.
* The natural noise (receiver jitter, AGC) adds to it (Section VII, independence assumption):
  σ²(Φ_b) = (σ²_r + σ²_f)/4 for independent edge jitters (eq. 17-18 with C = 0).
* The capture latch (integer timer ticks) moves var(Φ_b) of a noise-free receiver around the
  eq. 22 bound by up to ±3/(2·φ0[ticks]) depending on where the window limits fall inside a tick
  (:func:`latched_variance_ratio`; docs/beams.md, "Table II").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from beams_beacons.codes import cyclic_runs

from .turret import BIT_PERIOD_S, TICKS_PER_TURN, TIMER_HZ, ReceiverModel


@dataclass(frozen=True)
class CodeStatistics:
    """p0 [-] and φ0 [rad] of a code (Section VI-B), possibly AND-adjusted."""

    p0: float
    phi0: float

    @property
    def window_bias(self) -> float:
        """Bias of Φ_w [rad]: −p0·φ0 (eq. 24)."""
        return -self.p0 * self.phi0

    @property
    def max_bearing_variance(self) -> float:
        """Upper bound of var(Φ_b) [rad²]: p0·φ0²/6 (eq. 22)."""
        return self.p0 * self.phi0 ** 2 / 6.0


def omega(timer_hz: float = TIMER_HZ, ticks_per_turn: int = TICKS_PER_TURN) -> float:
    """Turret angular speed [rad/s]."""
    return 2 * math.pi * timer_hz / ticks_per_turn


def code_statistics(code: str, *, bit_period_s: float = BIT_PERIOD_S, timer_hz: float = TIMER_HZ,
                    ticks_per_turn: int = TICKS_PER_TURN,
                    extra_off_s: float = 0.0) -> CodeStatistics:
    """p0 and φ0 of ``code``.

    T0 is the duration of an OFF period (all equal by design; if they differ the longest is used,
    which keeps eq. 22 an upper bound). ``extra_off_s`` lengthens every OFF period (AND hypothesis:
    the minimum burst duration), so p0 = (n_off·(T0 + extra)) / code period and φ0 = ω(T0 + extra).
    A code without OFF symbol (C_k) has p0 = φ0 = 0 whatever ``extra_off_s``.
    """
    if not code or set(code) - {'0', '1'}:
        raise ValueError(f'code must be a non-empty 0/1 string, got {code!r}')
    if '0' not in code:
        return CodeStatistics(0.0, 0.0)
    if '1' not in code:
        raise ValueError(f'code {code!r} never emits')
    offs = [r.length for r in cyclic_runs(code) if r.level == 0]
    t0 = max(offs) * bit_period_s + extra_off_s
    period = len(code) * bit_period_s
    p0 = len(offs) * t0 / period if extra_off_s else code.count('0') / len(code)
    return CodeStatistics(min(p0, 1.0), omega(timer_hz, ticks_per_turn) * t0)


def effective_statistics(code: str, receiver: ReceiverModel, *, bit_period_s: float = BIT_PERIOD_S,
                         timer_hz: float = TIMER_HZ,
                         ticks_per_turn: int = TICKS_PER_TURN) -> CodeStatistics:
    """p0, φ0 the receiver really experiences (AND hypothesis applied when it is on)."""
    extra = receiver.min_burst_s if receiver.and_hypothesis else 0.0
    return code_statistics(code, bit_period_s=bit_period_s, timer_hz=timer_hz,
                           ticks_per_turn=ticks_per_turn, extra_off_s=extra)


def natural_bearing_variance(receiver: ReceiverModel, *, timer_hz: float = TIMER_HZ,
                             ticks_per_turn: int = TICKS_PER_TURN) -> float:
    """var(Φ_b) [rad²] due to edge jitter alone: first (AGC) rising edge and last falling edge,
    independent: (σ_r² + σ_f²)·ω²/4."""
    w = omega(timer_hz, ticks_per_turn)
    return ((receiver.first_edge_sigma_s * w) ** 2 + (receiver.edge_sigma_s * w) ** 2) / 4.0


def bearing_variance(code: str, receiver: ReceiverModel, *, bit_period_s: float = BIT_PERIOD_S,
                     timer_hz: float = TIMER_HZ, ticks_per_turn: int = TICKS_PER_TURN) -> float:
    """Model variance of one bearing [rad²]: eq. 22 bound (AND-adjusted) plus natural noise."""
    stats = effective_statistics(code, receiver, bit_period_s=bit_period_s, timer_hz=timer_hz,
                                 ticks_per_turn=ticks_per_turn)
    return stats.max_bearing_variance + natural_bearing_variance(
        receiver, timer_hz=timer_hz, ticks_per_turn=ticks_per_turn)


def latched_variance_ratio(code: str, frac_rise: float, frac_fall: float, *,
                           bit_period_s: float = BIT_PERIOD_S, timer_hz: float = TIMER_HZ) -> float:
    """var(Φ_b) of latched ticks over the eq. 22 bound, noise-free receiver, for a window at the
    bound (no simultaneous error on Φ_r and Φ_f) whose limits sit at sub-tick positions
    ``frac_rise``, ``frac_fall`` ∈ [0, 1] [tick] (fractional part of the continuous count).

    The capture latches floor(count). An edge at a window limit (beacon ON there, probability
    1 − p0) is latched early by exactly frac, the same every turn, while an edge delayed by an OFF
    period (eq. 10, 13) falls at a uniformly random sub-tick position: it is latched early by 1/2
    on average with a variance of 1/12 tick². With α = frac_rise − ½, β = frac_fall − ½ and φ0 in
    ticks, 2·(Φ_b error) is 0 (prob. 1 − 2p0), X + α + n_r or −X + β + n_f (prob. p0 each),
    X ~ U(0, φ0), which gives (in units of p0·φ0²/6)

        1 + 3(α − β)/(2φ0) + (3(α² + β²)/2 + 1/4 − 3·p0·(α + β)²/2)/φ0².

    The first-order term is the whole effect: ±7.8 % for C5 (φ0 = 19.25 ticks), ±3.9 % for C5b,
    ±2.6 % for C5c; averaged over uniform sub-tick positions it vanishes.
    """
    for name, v in (('frac_rise', frac_rise), ('frac_fall', frac_fall)):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f'{name} must be in [0, 1] tick, got {v}')
    stats = code_statistics(code, bit_period_s=bit_period_s, timer_hz=timer_hz)
    if stats.p0 == 0.0:
        raise ValueError(f'code {code!r} has no OFF symbol: its eq. 22 bound is 0, no ratio')
    f0 = stats.phi0 / omega(timer_hz) * timer_hz       # φ0 in ticks: T0·timer_hz
    a, b = frac_rise - 0.5, frac_fall - 0.5
    return (1.0 + 1.5 * (a - b) / f0
            + (1.5 * (a * a + b * b) + 0.25 - 1.5 * stats.p0 * (a + b) ** 2) / f0 ** 2)
