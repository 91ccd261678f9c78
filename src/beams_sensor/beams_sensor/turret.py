"""BeAMS turret physics: what the PIC's capture module latches while the turret turns.

Pure module (numpy only, no rclpy). It models, following the paper (Sections III-IV, VI, VII-E):

* the common timer (625 kHz) driving the stepper motor at 62 400 virtual steps per turn, so the
  turret angle is proportional to the timer count (eq. 1) and the optical switch gives the zero
  reference once per turn;
* the infrared power collected from a beacon, maximal at the beacon bearing and symmetric around
  it (eq. 2-3), proportional to the emitted radiant intensity over d²; the receiver output R_0 is 1
  while that power exceeds the threshold P_th (eq. 4), which defines the angular window;
* each beacon's unsynchronised, drifting OOK emission E_i; the receiver output is E_i AND R_0
  (Section VI-A), optionally with the "AND hypothesis" of Section VII-E (bursts shorter than 56 % of
  T_0 do not trigger the receiver);
* Gaussian edge jitter, the first edge after a silence being noisier because of the receiver's AGC
  (Section VII-E);
* the robot's own translation and rotation during the revolution, with the turret mounted at an
  offset on base_link.

Units: seconds, metres, radians; timer counts are continuous ("count") until latched, when they
become integer "ticks" (the integer part of the count, as a capture module latches it).
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence, Union

import numpy as np

from beams_beacons.codes import beams_code, cyclic_runs
from interfaces_py.pose_history import PoseHistory

TIMER_HZ = 625_000.0            # common timer clock [Hz] (Section IV-B)
TICKS_PER_TURN = 62_400         # 200 steps x 2 half-steps x 156 timer periods per half-step
BIT_PERIOD_S = 30.8e-6          # T_b = T_0 = 14 periods of the 455 kHz carrier
AND_MIN_BURST_FRACTION = 0.56   # "AND hypothesis": shortest burst that triggers, in T_0 (VII-E)
SEPARATION_BITS = 4             # edge-group timeout (Section IV-D): 4 bits = 0.44 deg

PoseFunction = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


# --------------------------------------------------------------------------------------------
# Timer / turret kinematics
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TurretTiming:
    """The common timer and the turret it drives.

    ``t0_s`` is the sensor time [s] at timer count 0; ``zero_tick`` the latched timer value of one
    optical-switch zero reference (the others follow every ``ticks_per_turn`` ticks exactly, since
    the same timer steps the motor). The switch is modelled as tripping half-way through that tick,
    so the latched reference carries no systematic sub-tick offset.
    """

    timer_hz: float = TIMER_HZ
    ticks_per_turn: int = TICKS_PER_TURN
    t0_s: float = 0.0
    zero_tick: int = 0

    def __post_init__(self) -> None:
        if not self.timer_hz > 0:
            raise ValueError(f'timer_hz must be > 0 Hz, got {self.timer_hz}')
        if int(self.ticks_per_turn) != self.ticks_per_turn or self.ticks_per_turn < 16:
            raise ValueError(f'ticks_per_turn must be an integer >= 16, got {self.ticks_per_turn}')
        if int(self.zero_tick) != self.zero_tick or self.zero_tick < 0:
            raise ValueError(f'zero_tick must be a non-negative integer, got {self.zero_tick}')

    @property
    def turn_period_s(self) -> float:
        """Duration of one revolution [s] (62 400 / 625 000 = 99.84 ms)."""
        return self.ticks_per_turn / self.timer_hz

    @property
    def omega(self) -> float:
        """Turret angular speed ω [rad/s] (10.016 turn/s)."""
        return 2.0 * math.pi * self.timer_hz / self.ticks_per_turn

    @property
    def zero_count(self) -> float:
        """Continuous timer count at which the turret is at angle 0 (mid-tick of zero_tick)."""
        return self.zero_tick + 0.5

    def count_at(self, t):
        """Continuous timer count at sensor time ``t`` [s]."""
        return (np.asarray(t, dtype=float) - self.t0_s) * self.timer_hz

    def time_at(self, c):
        """Sensor time [s] of continuous timer count ``c``."""
        return self.t0_s + np.asarray(c, dtype=float) / self.timer_hz

    def turret_angle(self, c):
        """Unwrapped turret angle [rad] relative to base_link at continuous count ``c`` (eq. 1)."""
        return 2.0 * math.pi * (np.asarray(c, dtype=float) - self.zero_count) / self.ticks_per_turn

    def zero_references(self, c0: float, c1: float) -> np.ndarray:
        """Latched ticks of the zero references whose switch instant lies in counts [c0, c1)."""
        T = self.ticks_per_turn
        # tolerance: interval limits often come back from a time round trip (count -> s -> count)
        k0 = math.ceil((c0 - self.zero_count) / T - 1e-9)
        k1 = math.ceil((c1 - self.zero_count) / T - 1e-9)
        return np.array([self.zero_tick + T * k for k in range(k0, k1)], dtype=np.int64)

    def revolution_start_count(self, k: int) -> float:
        """Continuous count at which revolution ``k`` (between zero references k and k+1) starts."""
        return self.zero_count + k * self.ticks_per_turn


# --------------------------------------------------------------------------------------------
# Receiver: power curve, threshold, AND hypothesis, jitter
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ReceiverModel:
    """Optics + TSOP7000 receiver.

    Power curve (eq. 2-3): P_IR(δ) = I / d² · exp(−δ² / (2 σ²)), δ the angle between the turret
    direction and the beacon, I the beacon radiant intensity [W/sr], d the distance [m]. The shape
    only needs to be unimodal and symmetric (Section IV-C); a Gaussian is the blur spot of the lens.
    The window is where P_IR ≥ P_th (eq. 4), half-width h = σ·sqrt(2 ln(I / (d² P_th))).
    Defaults: σ = 1°, P_th = 5.9e-4 W/m², so a 40 mW/sr beacon gives a 20-bit (2.25°) window at 6 m
    (Section V-A: "a minimum of 20 bits at the maximum range") and 5.8° at 1 m.
    """

    fov_sigma_rad: float = math.radians(1.0)
    threshold_w_m2: float = 5.9e-4
    and_hypothesis: bool = True
    min_burst_s: float = AND_MIN_BURST_FRACTION * BIT_PERIOD_S
    first_edge_sigma_s: float = 25e-6    # AGC: first rising edge after a silence is noisy
    edge_sigma_s: float = 1.5e-6         # other edges (AGC settled): sharp
    first_edge_delay_s: float = 0.0      # mean extra delay of that first edge (AGC bias)
    agc_silence_s: float = SEPARATION_BITS * BIT_PERIOD_S
    max_half_window_rad: float = math.radians(20.0)
    noise_burst_rate_hz: float = 0.0     # spurious IR bursts (other sources), Poisson rate
    noise_burst_max_s: float = 100e-6

    def __post_init__(self) -> None:
        for name in ('fov_sigma_rad', 'threshold_w_m2', 'max_half_window_rad'):
            if not getattr(self, name) > 0:
                raise ValueError(f'receiver {name} must be > 0, got {getattr(self, name)}')
        for name in ('min_burst_s', 'first_edge_sigma_s', 'edge_sigma_s', 'agc_silence_s',
                     'noise_burst_rate_hz', 'noise_burst_max_s'):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f'receiver {name} must be finite and >= 0, got {v}')
        if not math.isfinite(self.first_edge_delay_s):
            raise ValueError(f'receiver first_edge_delay_s must be finite, got '
                             f'{self.first_edge_delay_s}')

    @classmethod
    def ideal(cls, **kw) -> 'ReceiverModel':
        """The receiver of the paper's theory and Table II simulation: pure AND, no jitter."""
        kw.setdefault('and_hypothesis', False)
        kw.setdefault('first_edge_sigma_s', 0.0)
        kw.setdefault('edge_sigma_s', 0.0)
        return cls(**kw)

    def relative_power(self, delta):
        """Normalised angular response g(δ) ∈ (0, 1], g(0) = 1, symmetric (eq. 2-3)."""
        d = np.asarray(delta, dtype=float)
        return np.exp(-0.5 * (d / self.fov_sigma_rad) ** 2)

    def received_power(self, intensity_w_sr, distance_m, delta):
        """P_IR [W/m²] collected for a beacon of intensity I at distance d, turret offset δ."""
        return (np.asarray(intensity_w_sr, dtype=float) / np.asarray(distance_m, dtype=float) ** 2
                * self.relative_power(delta))

    def half_window(self, intensity_w_sr, distance_m):
        """Half angular window h [rad] where P_IR(±h) = P_th (eq. 4); NaN when out of range."""
        ratio = (np.asarray(intensity_w_sr, dtype=float)
                 / (np.asarray(distance_m, dtype=float) ** 2 * self.threshold_w_m2))
        # log of max(ratio, 1): the same h where the beacon is in range, no 0/negative log to
        # silence elsewhere (NaN there)
        h = self.fov_sigma_rad * np.sqrt(2.0 * np.log(np.maximum(ratio, 1.0)))
        h = np.where(ratio > 1.0, np.minimum(h, self.max_half_window_rad), np.nan)
        return h if h.ndim else float(h)

    def intensity_for_window(self, window_rad: float, distance_m: float) -> float:
        """Radiant intensity [W/sr] giving the angular window ``window_rad`` at ``distance_m``."""
        h = 0.5 * window_rad
        if not 0 < h < self.max_half_window_rad:
            raise ValueError(f'window {window_rad} rad outside (0, {2 * self.max_half_window_rad})')
        return distance_m ** 2 * self.threshold_w_m2 * math.exp(0.5 * (h / self.fov_sigma_rad) ** 2)

    def max_range(self, intensity_w_sr: float, min_window_rad: float) -> float:
        """Largest distance [m] at which the window is still ``min_window_rad`` wide."""
        h = 0.5 * min_window_rad
        return math.sqrt(intensity_w_sr / (self.threshold_w_m2
                                           * math.exp(0.5 * (h / self.fov_sigma_rad) ** 2)))


# --------------------------------------------------------------------------------------------
# Beacons and their OOK emission
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BeaconEmitter:
    """One beacon: position in map [m], code, bit period [s], radiant intensity [W/sr], and its
    free-running clock: at time ``ref_time_s`` it is ``phase_s`` seconds into its code period and
    its clock runs (1 + drift_ppm·1e-6) times too fast."""

    beacon_id: int
    x: float
    y: float
    z: float = 0.0
    code: str = field(default_factory=lambda: beams_code(1, 5))
    bit_period_s: float = BIT_PERIOD_S
    power_w_sr: float = 0.04
    phase_s: float = 0.0
    drift_ppm: float = 0.0
    ref_time_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.code or set(self.code) - {'0', '1'}:
            raise ValueError(f'beacon {self.beacon_id}: code must be a non-empty 0/1 string, '
                             f'got {self.code!r}')
        if not self.bit_period_s > 0:
            raise ValueError(f'beacon {self.beacon_id}: bit_period_s must be > 0, got '
                             f'{self.bit_period_s}')
        if not self.power_w_sr > 0:
            raise ValueError(f'beacon {self.beacon_id}: power_w_sr must be > 0, got '
                             f'{self.power_w_sr}')
        for name in ('x', 'y', 'z', 'phase_s', 'drift_ppm', 'ref_time_s'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f'beacon {self.beacon_id}: {name} must be finite')

    @property
    def code_period_s(self) -> float:
        return len(self.code) * self.bit_period_s

    def bit_position(self, dt_from_ref):
        """Emission position [bits, unwrapped] ``dt_from_ref`` seconds after ``ref_time_s``."""
        dt = np.asarray(dt_from_ref, dtype=float)
        return (self.phase_s + dt * (1.0 + 1e-6 * self.drift_ppm)) / self.bit_period_s

    def emitting(self, dt_from_ref) -> np.ndarray:
        """Whether the carrier is on (symbol 1) ``dt_from_ref`` seconds after ``ref_time_s``."""
        k = np.floor(self.bit_position(dt_from_ref)).astype(np.int64) % len(self.code)
        return np.frombuffer(self.code.encode(), dtype=np.uint8)[k] == ord('1')


@dataclass(frozen=True)
class CodeRuns:
    """ON runs of a code in one period, in bits: [on_start, on_end) (on_end may exceed length)."""

    length: int
    on_start: np.ndarray
    on_end: np.ndarray
    constant: bool  # carrier always on (no OFF symbol), e.g. the test code C_k

    @property
    def off_bits(self) -> int:
        return int(self.length - np.sum(self.on_end - self.on_start)) if not self.constant else 0


@functools.lru_cache(maxsize=256)
def code_runs(code: str) -> CodeRuns:
    """ON intervals of ``code`` emitted in a loop (cached)."""
    if '1' not in code:
        raise ValueError(f'code {code!r} never emits: it has no 1')
    if '0' not in code:
        return CodeRuns(len(code), np.zeros(1), np.full(1, float(len(code))), True)
    runs = sorted((r for r in cyclic_runs(code) if r.level == 1), key=lambda r: r.start)
    s = np.array([r.start for r in runs], dtype=float)
    return CodeRuns(len(code), s, s + np.array([r.length for r in runs], dtype=float), False)


# --------------------------------------------------------------------------------------------
# Robot trajectory during a revolution
# --------------------------------------------------------------------------------------------

class Trajectory(PoseHistory):
    """A sampled planar trajectory (t [s], x, y [m, map], yaw [rad]) usable as a pose function.

    The one pose history (:mod:`interfaces_py.pose_history`) with its linear policy: linear
    between samples (yaw along the short arc), the end segments continued in a straight line
    outside them, constant for a single sample. Called with an array of times it returns
    (x, y, yaw) arrays; ``state(t)`` adds the velocity.
    """

    def __init__(self, t: Sequence[float], x: Sequence[float], y: Sequence[float],
                 yaw: Sequence[float]) -> None:
        t = np.asarray(t, dtype=float).reshape(-1)
        arrays = [np.asarray(a, dtype=float).reshape(-1) for a in (x, y, yaw)]
        if t.size == 0 or any(a.size != t.size for a in arrays):
            raise ValueError('trajectory: t, x, y and yaw must be non-empty and of equal length')
        if not all(np.all(np.isfinite(a)) for a in (t, *arrays)):
            raise ValueError('trajectory: samples must be finite')
        if np.any(np.diff(t) <= 0):
            raise ValueError('trajectory: times must be strictly increasing')
        super().__init__(None, angle=2)
        for row in zip(t.tolist(), *(a.tolist() for a in arrays)):
            self.add(row[0], row[1:])

    @classmethod
    def static(cls, x: float, y: float, yaw: float) -> 'Trajectory':
        return cls([0.0], [x], [y], [yaw])

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = self.evaluate(t)
        return out[..., 0], out[..., 1], out[..., 2]


# --------------------------------------------------------------------------------------------
# The receiver output: code AND window, AND hypothesis, jitter, capture
# --------------------------------------------------------------------------------------------

def _compact(keep: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Move the kept entries of each row to the left (order preserved), NaN elsewhere."""
    if keep.size == 0:
        return arrays
    if keep.shape[0] == 1:               # one row (the stream path): no padding to do
        k = keep[0]
        return tuple(a[:, k] for a in arrays)
    order = np.argsort(~keep, axis=1, kind='stable')
    n = keep.sum(axis=1)
    width = int(n.max()) if n.size else 0
    order = order[:, :width]
    pad = np.arange(width)[None, :] >= n[:, None]
    out = []
    for a in arrays:
        b = np.take_along_axis(a, order, axis=1)
        b[pad] = np.nan
        out.append(b)
    return tuple(out)


def gate_code(c_rise, c_fall, u_rise, u_fall, runs: CodeRuns) -> tuple[np.ndarray, np.ndarray]:
    """Bursts of E AND R_0 (Section VI-A) for a batch of M windows of one beacon.

    ``c_rise``/``c_fall`` are the window limits in continuous timer counts (where P_IR crosses
    P_th), ``u_rise``/``u_fall`` the beacon's emission position [bits] at those instants. Returns
    (start, end) counts of each burst, shape (M, K), NaN-padded, bursts in time order.
    """
    c_r = np.atleast_1d(np.asarray(c_rise, dtype=float))
    c_f = np.atleast_1d(np.asarray(c_fall, dtype=float))
    u_r = np.atleast_1d(np.asarray(u_rise, dtype=float))
    u_f = np.atleast_1d(np.asarray(u_fall, dtype=float))
    M = c_r.size
    if M == 0:
        return np.zeros((0, 0)), np.zeros((0, 0))
    if runs.constant:
        return c_r[:, None].copy(), c_f[:, None].copy()
    L = runs.length
    base = np.floor(u_r / L) * L          # reduce: precision does not depend on the absolute phase
    ur, uf = u_r - base, u_f - base
    n_rep = int(np.ceil(np.max(uf) / L)) + 2
    reps = (np.arange(n_rep, dtype=float) - 1.0) * L                  # start one period early
    S = (reps[:, None] + runs.on_start[None, :]).reshape(-1)
    E = (reps[:, None] + runs.on_end[None, :]).reshape(-1)
    # The ON runs cut by the window [ur, uf] are a contiguous block of the (sorted) runs: those
    # ending after ur (a suffix, E increases) and starting before uf (a prefix, S increases).
    first = np.searchsorted(E, ur, side='right')
    n = np.searchsorted(S, uf, side='left') - first
    n = np.where(uf > ur, np.maximum(n, 0), 0)
    width = int(n.max())
    # Worked as (K, M): each operation runs along the M windows (a long inner loop); the result
    # is returned as its (M, K) transpose (a view).
    col = np.arange(width)[:, None]
    idx = np.minimum(first[None, :] + col, S.size - 1)
    pad = col >= n[None, :]
    s = np.maximum(S[idx], ur[None, :])
    e = np.minimum(E[idx], uf[None, :])
    scale = (c_f - c_r) / (uf - ur)        # u and c are both linear in time over the window
    s = c_r[None, :] + (s - ur[None, :]) * scale[None, :]
    e = c_r[None, :] + (e - ur[None, :]) * scale[None, :]
    s[pad] = np.nan
    e[pad] = np.nan
    return s.T, e.T


def merge_bursts(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Union of carrier intervals seen at once (several beacons in one window): OR of signals."""
    s, e = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    ok = np.isfinite(s) & np.isfinite(e)
    s, e = s[ok], e[ok]
    if s.size == 0:
        return s, e
    order = np.argsort(s, kind='stable')
    s, e = s[order], e[order]
    run_max = np.maximum.accumulate(e)
    new = np.ones(s.size, dtype=bool)
    new[1:] = s[1:] > run_max[:-1]
    gid = np.cumsum(new) - 1
    out_s = s[new]
    out_e = np.full(out_s.size, -np.inf)
    np.maximum.at(out_e, gid, e)
    return out_s, out_e


@dataclass
class ReceiverEdges:
    """Receiver output of a batch of rows: bursts as (rise, fall) continuous counts, NaN-padded,
    and the nominal (noise-free, post-AND) counts they come from."""

    rise: np.ndarray
    fall: np.ndarray
    nominal_rise: np.ndarray
    nominal_fall: np.ndarray

    @property
    def n_bursts(self) -> np.ndarray:
        return np.sum(np.isfinite(self.rise), axis=1)

    def ticks(self) -> tuple[np.ndarray, np.ndarray]:
        """Latched ticks (integer part of the count), pads = −1."""
        r = np.where(np.isfinite(self.rise), np.floor(self.rise), -1).astype(np.int64)
        f = np.where(np.isfinite(self.fall), np.floor(self.fall), -1).astype(np.int64)
        return r, f


def receiver_response(start: np.ndarray, end: np.ndarray, *, receiver: ReceiverModel,
                      timer_hz: float, rng: np.random.Generator | None = None) -> ReceiverEdges:
    """Turn optical bursts (rows of time-ordered, disjoint intervals in counts) into receiver edges.

    1. AND hypothesis (Section VII-E): a burst shorter than ``min_burst_s`` does not trigger.
    2. Jitter: Gaussian on every edge; the first rising edge after a silence of at least
       ``agc_silence_s`` uses the AGC's larger sigma (and optional mean delay).
    3. Bursts that jitter turned inside out are lost; the edge stream is kept sorted.
    """
    s = np.atleast_2d(np.asarray(start, dtype=float)).copy(order='K')   # keep the layout
    e = np.atleast_2d(np.asarray(end, dtype=float)).copy(order='K')
    if receiver.and_hypothesis and s.size:
        keep = np.isfinite(s) & ((e - s) >= receiver.min_burst_s * timer_hz)
        s, e = _compact(keep, s, e)
    ns, ne = s.copy(), e.copy()
    if s.size == 0:
        return ReceiverEdges(s, e, ns, ne)
    prev_end = np.concatenate([np.full((s.shape[0], 1), -np.inf), e[:, :-1]], axis=1)
    first = (s - prev_end) >= receiver.agc_silence_s * timer_hz
    jitter = (receiver.first_edge_sigma_s > 0 or receiver.edge_sigma_s > 0) and rng is not None
    if receiver.first_edge_delay_s:
        s = s + np.where(first, receiver.first_edge_delay_s * timer_hz, 0.0)
    if jitter:
        sig_r = np.where(first, receiver.first_edge_sigma_s, receiver.edge_sigma_s) * timer_hz
        s = s + sig_r * rng.standard_normal(s.shape)
        e = e + receiver.edge_sigma_s * timer_hz * rng.standard_normal(e.shape)
    if jitter or receiver.first_edge_delay_s:
        keep = np.isfinite(s) & (e > s)
        s, e, ns, ne = _compact(keep, s, e, ns, ne)
        # Keep the output a valid alternating signal even if jitter reordered neighbouring edges.
        inter = np.empty((s.shape[0], 2 * s.shape[1]))
        inter[:, 0::2], inter[:, 1::2] = s, e
        inter = np.sort(inter, axis=1)     # NaN pads sort last; valid edges come in pairs
        s, e = inter[:, 0::2].copy(), inter[:, 1::2].copy()
    return ReceiverEdges(s, e, ns, ne)


# --------------------------------------------------------------------------------------------
# Batch path: one static beacon, many turns (Table II simulator)
# --------------------------------------------------------------------------------------------

def static_window_counts(window_rad: float, bearing_rad: float, turns: np.ndarray,
                         timing: TurretTiming) -> tuple[np.ndarray, np.ndarray]:
    """Window limits [counts] of a static beacon at ``bearing_rad`` seen with ``window_rad``
    during the given turns (robot still: the window is centred on the bearing, eq. 3-5)."""
    T = timing.ticks_per_turn
    mid = timing.zero_count + np.asarray(turns, dtype=float) * T + bearing_rad * T / (2 * math.pi)
    half = 0.5 * window_rad * T / (2 * math.pi)
    return mid - half, mid + half


def simulate_static_turns(beacon: BeaconEmitter, window_rad: float, bearing_rad: float,
                          turns: np.ndarray, *, timing: TurretTiming, receiver: ReceiverModel,
                          rng: np.random.Generator | None = None,
                          phase_offsets_s: np.ndarray | None = None) -> ReceiverEdges:
    """Vectorised batch path: one row of receiver edges per turn for a still robot and one beacon
    whose window is ``window_rad`` wide (same gating and receiver code as :func:`simulate_counts`).

    The beacon emits continuously, so the emission phase seen by consecutive turns advances by the
    turn period modulo the code period (plus the clock drift). ``phase_offsets_s`` (one per turn)
    adds an independent phase to each turn instead, the stationarity assumption of Section VI-C.
    """
    c_r, c_f = static_window_counts(window_rad, bearing_rad, turns, timing)
    dt0 = timing.t0_s - beacon.ref_time_s
    u_r = beacon.bit_position(dt0 + c_r / timing.timer_hz)
    u_f = beacon.bit_position(dt0 + c_f / timing.timer_hz)
    if phase_offsets_s is not None:
        du = np.asarray(phase_offsets_s, dtype=float) / beacon.bit_period_s
        u_r, u_f = u_r + du, u_f + du
    s, e = gate_code(c_r, c_f, u_r, u_f, code_runs(beacon.code))
    return receiver_response(s, e, receiver=receiver, timer_hz=timing.timer_hz, rng=rng)


# --------------------------------------------------------------------------------------------
# Per-interval path: several beacons, moving robot
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WindowTruth:
    """Ground truth of one angular window (for evaluation, never seen by the decoder)."""

    beacon_id: int
    rise_count: float
    fall_count: float
    bearing: float      # rad, [0, 2π): true beacon direction in the turret frame at time_s
    distance_m: float
    time_s: float       # sensor time of the window centre


@dataclass
class Capture:
    """What the capture module latched in an interval: edges and zero references."""

    ticks: np.ndarray        # int64, absolute timer ticks, sorted
    levels: np.ndarray       # uint8, receiver output after the edge
    zero_ticks: np.ndarray   # int64, optical-switch zero references
    windows: list[WindowTruth]
    count_range: tuple[float, float]

    def edges(self) -> list[tuple[int, int]]:
        return list(zip(self.ticks.tolist(), self.levels.tolist()))


def _as_pose_function(pose: Union[Trajectory, PoseFunction, tuple]) -> PoseFunction:
    if isinstance(pose, tuple) and len(pose) == 3:
        return Trajectory.static(*pose)
    if callable(pose):
        return pose
    raise TypeError('pose must be a Trajectory, a callable t -> (x, y, yaw) or an (x, y, yaw) '
                    'tuple')


def _geometry(pose: PoseFunction, timing: TurretTiming, mount: tuple[float, float, float],
              bx: np.ndarray, by: np.ndarray, bz: np.ndarray, power: np.ndarray,
              receiver: ReceiverModel, c: np.ndarray, b: np.ndarray):
    """Relative angle δ (turret direction − beacon direction, wrapped), half window h, true
    relative bearing, distance and time, for beacon indices ``b`` at counts ``c``."""
    t = timing.time_at(c)
    x, y, yaw = pose(t)
    cy, sy = np.cos(yaw), np.sin(yaw)
    mx, my, mz = mount
    tx, ty = x + cy * mx - sy * my, y + sy * mx + cy * my
    dx, dy, dz = bx[b] - tx, by[b] - ty, bz[b] - mz
    beta = np.arctan2(dy, dx)
    dist = np.sqrt(dx * dx + dy * dy + dz * dz)
    psi = yaw + timing.turret_angle(c)
    delta = (psi - beta + np.pi) % (2 * np.pi) - np.pi
    h = receiver.half_window(power[b], dist)
    return delta, np.asarray(h, dtype=float), (beta - yaw) % (2 * np.pi), dist, t


def find_windows(beacons: Sequence[BeaconEmitter], pose, c_lo: float, c_hi: float, *,
                 timing: TurretTiming, receiver: ReceiverModel,
                 mount: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[WindowTruth]:
    """Every angular window (P_IR ≥ P_th, eq. 4) that intersects counts [c_lo, c_hi].

    The threshold crossings are bracketed on a grid of 1/64 turn, then refined by Newton's method
    on δ(c) ± h(c) = 0, which accounts for the robot's rotation and translation and the change of
    distance during the window. For a :class:`TwistPoseHistory` the grid is searched where a crossing
    can be (:func:`_screened_crossings`: the same brackets, a few grid counts evaluated instead
    of all of them); elsewhere, or when its bounds cannot rule the rest out, every grid count is
    evaluated (:func:`_grid_crossings`).
    """
    pose = _as_pose_function(pose)
    if not beacons:
        return []
    T = timing.ticks_per_turn
    w_max = 2.0 * receiver.max_half_window_rad / (2 * math.pi) * T * 1.5
    step = T / 64.0
    grid = _arange(c_lo - w_max - step, c_hi + step, step)
    found = None
    if hasattr(pose, 'motion_bound') and hasattr(pose, 'state'):
        found = _screened_crossings(pose, timing, mount, beacons, receiver, grid, step, c_lo)
    if found is None:
        found = _grid_crossings(pose, timing, mount, beacons, receiver, np.array(grid), step)
    b_idx, c = found
    if not b_idx:
        return []
    if hasattr(pose, 'state'):
        out = _refine_windows(pose, timing, mount, beacons, receiver, b_idx, c, c_lo, c_hi)
    else:
        bx, by, bz, pw = (np.array([getattr(b, k) for b in beacons], dtype=float)
                          for k in ('x', 'y', 'z', 'power_w_sr'))
        out = _refine_windows_fd(pose, timing, mount, beacons, bx, by, bz, pw, receiver,
                                 np.asarray(b_idx), np.asarray(c), c_lo, c_hi)
    out.sort(key=lambda w: w.rise_count)
    return out


def _arange(start: float, stop: float, step: float) -> list[float]:
    """np.arange(start, stop, step).tolist() on floats, value for value: numpy's length and its
    fill (start, start + step, then start + i·(second − first)); a chunk's grid is a few dozen
    counts, numpy's two calls cost more than the list."""
    n = max(math.ceil((stop - start) / step), 0)
    if n < 2:
        return [start][:n]
    second = start + step
    d = second - start
    return [start, second] + [start + i * d for i in range(2, n)]


def _grid_crossings(pose, timing: TurretTiming, mount, beacons, receiver: ReceiverModel,
                    grid: np.ndarray, step: float) -> tuple[list, list]:
    """The rising crossings f = δ + h: from < 0 to ≥ 0 between consecutive grid counts (δ
    increasing by less than π: not the wrap), every grid count evaluated: (beacon indices, the
    crossing interpolated linearly between the two counts), beacon by beacon, in count order."""
    bx = np.array([b.x for b in beacons], dtype=float)
    by = np.array([b.y for b in beacons], dtype=float)
    bz = np.array([b.z for b in beacons], dtype=float)
    pw = np.array([b.power_w_sr for b in beacons], dtype=float)
    B = len(beacons)
    # (1, N) counts against (B, 1) beacons: the pose is evaluated once per grid count
    delta, h, _, _, _ = _geometry(pose, timing, mount, bx, by, bz, pw, receiver, grid[None, :],
                                  np.arange(B)[:, None])
    f = delta + h
    d_delta = np.diff(delta, axis=1)
    cross = (f[:, :-1] < 0) & (f[:, 1:] >= 0) & (d_delta > 0) & (d_delta < np.pi)
    b_idx, k_idx = np.nonzero(cross)
    if b_idx.size == 0:
        return [], []
    f0, f1 = f[b_idx, k_idx], f[b_idx, k_idx + 1]
    c = grid[k_idx] + step * (-f0) / (f1 - f0)
    return b_idx.tolist(), c.tolist()


def _screened_crossings(pose, timing: TurretTiming, mount, beacons, receiver: ReceiverModel,
                        grid: list, step: float,
                        c_lo: float = -math.inf) -> tuple[list, list] | None:
    """:func:`_grid_crossings` evaluating only the grid counts next to a crossing; None when
    the bounds below cannot exclude crossings elsewhere (the caller then evaluates the grid).
    Left out, with ``c_lo``: the crossings of windows that close before c_lo (the grid starts
    a widest window before it; :func:`_refine_windows` drops them), found from the same bounds:
    the fall comes at most 2·h/(Δ − W·δt − asin(U·δt / r)) grid steps after the rise.

    Why it finds the same crossings: between consecutive grid counts the turret angle advances
    by Δ = 2π·step / (true ticks per turn) ≈ 0.1 rad, while the robot's heading changes by at
    most W·δt and a beacon's direction by at most asin(U·δt / r) (W, U: bounds of the yaw rate
    and of the turret's speed over the grid's span, ``pose.motion_bound``; r ≥ the beacon's
    least distance there), and the half window h by at most η (its range over the distances
    the turret can reach). When Δ − W·δt − asin(U·δt / r) − η > 0, f = wrap(δ) + h increases
    at every grid step but at the wraps of δ (which the crossing test excludes), so f
    crosses zero once per turn, at the step where the unwrapped δ + h passes a multiple of 2π;
    the bounds on its increments bracket that step, and it is found by evaluating the grid
    counts there (the same formulas as :func:`_geometry`, on floats)."""
    if type(timing).turret_angle not in LINEAR_ANGLE_LAWS:
        return None                      # an angle law the float formulas below do not know
    f_hz, t0 = timing.timer_hz, timing.t0_s
    zc = timing.zero_count
    Tt = float(getattr(timing, 'true_ticks_per_turn', timing.ticks_per_turn))
    two_pi, pi = 2.0 * math.pi, math.pi
    mx, my, mz = mount
    sigma, p_th = receiver.fov_sigma_rad, receiver.threshold_w_m2
    h_max = receiver.max_half_window_rad
    state = pose.state
    n = len(grid)
    if n < 2:
        return [], []
    t_first, t_last = t0 + grid[0] / f_hz, t0 + grid[-1] / f_hz
    v_max, w_max = pose.motion_bound(t_first, t_last)
    slack = 1.0 + 1e-9
    dt_step = step / f_hz * slack
    u_max = (v_max + math.hypot(mx, my) * w_max) * slack        # the turret's speed bound
    reach = u_max * (t_last - t_first) * slack + 1e-12           # how far the turret gets [m]
    step_move = u_max * dt_step + 1e-15
    dpsi = two_pi * step / Tt

    poses: dict[int, tuple] = {}

    def pose_at(k: int):
        p = poses.get(k)
        if p is None:
            x, y, yaw = state(t0 + grid[k] / f_hz)[:3]
            cy, sy = math.cos(yaw), math.sin(yaw)
            p = poses[k] = (x + cy * mx - sy * my, y + sy * mx + cy * my, yaw)
        return p

    def half_window(power: float, dist: float) -> float:
        ratio = power / (dist * dist * p_th)
        if ratio > 1.0:
            return min(sigma * math.sqrt(2.0 * math.log(ratio)), h_max)
        return math.nan

    def evaluate(k: int, b: BeaconEmitter) -> tuple[float, float]:
        """(δ, h) at grid count k, as _geometry computes them."""
        tx, ty, yaw = pose_at(k)
        dx, dy, dz = b.x - tx, b.y - ty, b.z - mz
        beta = math.atan2(dy, dx)
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        psi = yaw + 2.0 * math.pi * (grid[k] - zc) / Tt
        return (psi - beta + pi) % two_pi - pi, half_window(b.power_w_sr, dist)

    b_out: list[int] = []
    c_out: list[float] = []
    tx, ty, yaw0 = pose_at(0)
    psi0 = yaw0 + 2.0 * math.pi * (grid[0] - zc) / Tt
    turn_rate = w_max * dt_step + 1e-9             # the heading's share of one step's bound
    for i, b in enumerate(beacons):
        r_a = math.hypot(b.x - tx, b.y - ty)
        d_a = math.sqrt(r_a * r_a + (b.z - mz) ** 2)
        r_min = r_a - reach
        if not (r_min > 0.0 and step_move < r_min and d_a - reach > 0.0):
            return None
        # δ alone (one atan2) tells when the turret next points at the beacon: a crossing at
        # [k, k+1] needs the unwrapped δ at k+1 in its window zone (≥ 2πj − h_max), which it
        # reaches no sooner than at δ's fastest rate; beyond the grid: no crossing here.
        eps_d = turn_rate + math.asin(step_move / r_min)
        if eps_d < 0.5 * dpsi:
            d0 = (psi0 - math.atan2(b.y - ty, b.x - tx) + pi) % two_pi - pi
            zone = (0.0 if d0 < 0.0 else two_pi) - h_max - d0
            if zone / (dpsi + eps_d) - 1.0 > n - 2 + 1e-6:
                continue
        h_near = half_window(b.power_w_sr, d_a - reach)
        h_far = half_window(b.power_w_sr, d_a + reach)
        if math.isnan(h_near):
            continue                      # out of range wherever the turret can be: no window
        eta = h_near - (0.0 if math.isnan(h_far) else h_far)
        eps = w_max * dt_step + math.asin(step_move / r_min) + eta + 1e-9
        inc_lo, inc_hi = dpsi - eps, dpsi + eps       # bounds of one step of δ + h
        if not (inc_lo > 0.0 and inc_hi < pi and (n - 1) * eps < 1.0):
            return None
        # the most counts a window of this beacon lasts: δ goes from −h to +h (h ≤ h_near) at
        # ≥ Δ − (W·δt + asin(U·δt / r)) per grid step
        widest = 2.0 * h_near * step / (dpsi - (eps - eta)) * (1.0 + 1e-6) + 1.0
        delta0, h0 = evaluate(0, b)
        s0 = delta0 + (0.0 if math.isnan(h0) else h0)

        def s(k: int) -> tuple[float, float, float]:
            """(unwrapped δ + h, δ, h) at grid count k (h = NaN out of range, 0 in the sum)."""
            d, h = (delta0, h0) if k == 0 else evaluate(k, b)
            d_unwrapped = d + two_pi * round((delta0 + k * dpsi - d) / two_pi)
            return d_unwrapped + (0.0 if math.isnan(h) else h), d, h

        level = 0.0 if s0 < 0.0 else two_pi
        cache: dict[int, tuple] = {}
        while True:
            rise = level - s0
            k_lo = math.floor(rise / inc_hi) - 2             # the step [k, k+1] crossing level
            k_hi = math.ceil(rise / inc_lo) + 1
            if k_lo > n - 2:
                break
            lo, hi = max(k_lo, 0), min(k_hi, n - 2)
            k = min(max(int(rise / dpsi), lo), hi)
            while True:
                a = cache.get(k) or cache.setdefault(k, s(k))
                if a[0] >= level:
                    if k == lo:
                        if lo == k_lo:
                            return None           # the bounds did not hold
                        break                     # crossed before the grid
                    k -= 1
                    continue
                z = cache.get(k + 1) or cache.setdefault(k + 1, s(k + 1))
                if z[0] < level:
                    if k == hi:
                        if hi == k_hi:
                            return None
                        break                     # crosses after the grid
                    k += 1
                    continue
                # the step crossing the level: the grid test on the values there
                f0, f1 = a[1] + a[2], z[1] + z[2]
                d_delta = z[1] - a[1]
                if f0 < 0 and f1 >= 0 and 0 < d_delta < pi and grid[k + 1] + widest >= c_lo:
                    b_out.append(i)
                    c_out.append(grid[k] + step * (-f0) / (f1 - f0))
                break
            level += two_pi
    # the grid path lists its crossings beacon by beacon, in count order (as here)
    return b_out, c_out


# The turret_angle implementations that are the law the float formulas of _screened_crossings
# assume, θ(c) = 2π (c − zero_count) / true ticks per turn: TurretTiming's, and those a subclass
# registers (motor.SlippingTurretTiming). Any other law takes the whole grid.
LINEAR_ANGLE_LAWS: set = {TurretTiming.turret_angle}


def _refine_windows(pose, timing: TurretTiming, mount, beacons, receiver: ReceiverModel,
                    b_idx: list, c_start: list, c_lo: float, c_hi: float) -> list[WindowTruth]:
    """Newton refinement of the bracketed crossings, one at a time on floats, with the analytic
    derivative of δ(c) ± h(c) (``pose.state`` gives the robot's velocity): the root of the
    same equation as :func:`_refine_windows_fd`, in fewer evaluations and without numpy's
    per-call cost on arrays of one or two crossings."""
    f_hz, t0 = timing.timer_hz, timing.t0_s
    zc = timing.zero_count
    Tt = float(getattr(timing, 'true_ticks_per_turn', timing.ticks_per_turn))
    T = timing.ticks_per_turn
    two_pi = 2.0 * math.pi
    psi_rate = two_pi / Tt
    mx, my, mz = mount
    sigma, p_th = receiver.fov_sigma_rad, receiver.threshold_w_m2
    h_max = receiver.max_half_window_rad
    state = pose.state

    def geometry(c: float, b: BeaconEmitter, rates: bool):
        t = t0 + c / f_hz
        x, y, yaw, xd, yd, wd = state(t)
        cy, sy = math.cos(yaw), math.sin(yaw)
        ox, oy = cy * mx - sy * my, sy * mx + cy * my
        dx, dy, dz = b.x - (x + ox), b.y - (y + oy), b.z - mz
        beta = math.atan2(dy, dx)
        r2 = dx * dx + dy * dy
        dist = math.sqrt(r2 + dz * dz)
        psi = yaw + two_pi * (c - zc) / Tt
        delta = (psi - beta + math.pi) % two_pi - math.pi
        ratio = b.power_w_sr / (dist * dist * p_th)
        if ratio > 1.0:
            h = min(sigma * math.sqrt(2.0 * math.log(ratio)), h_max)
        else:
            h = math.nan
        if not rates:
            return delta, h, beta, yaw, dist, t
        txd, tyd = xd - wd * oy, yd + wd * ox              # the turret's velocity in map
        d_delta = (wd - (dy * txd - dx * tyd) / r2) / f_hz + psi_rate
        d_h = 0.0
        if h < h_max:                                      # dh/dd = −2σ²/(d h)
            d_h = 2.0 * sigma * sigma / (dist * h) * (dx * txd + dy * tyd) / dist / f_hz
        return delta, h, d_delta, d_h

    def newton(c: float, b: BeaconEmitter, sign: float) -> float:
        # Quadratic convergence from the bracket; stop once the crossing moved by less than
        # 1e-7 count, far below the 1-tick quantisation of the capture.
        for _ in range(6):
            delta, h, d_delta, d_h = geometry(c, b, True)
            step_c = (delta + sign * h) / (d_delta + sign * d_h)
            c = c - step_c
            if not abs(step_c) >= 1e-7:
                break
        return c

    out = []
    for i, c in zip(b_idx, c_start):
        b = beacons[i]
        c_r = newton(c, b, +1.0)
        if not (math.isfinite(c_r) and c_r <= c_hi):
            continue                    # (opens after the span: the fall is not needed)
        h_r = geometry(c_r, b, False)[1]
        c_f = newton(c_r + 2.0 * h_r / two_pi * T, b, -1.0)
        if not (math.isfinite(c_f) and c_f > c_r and c_f >= c_lo and c_r <= c_hi):
            continue
        _, _, beta, yaw, dist, t_m = geometry(0.5 * (c_r + c_f), b, False)
        out.append(WindowTruth(b.beacon_id, c_r, c_f, (beta - yaw) % two_pi, dist, t_m))
    return out


def _refine_windows_fd(pose, timing, mount, beacons, bx, by, bz, pw, receiver, b_idx, c,
                       c_lo, c_hi) -> list[WindowTruth]:
    """Newton refinement of all crossings at once with a finite-difference derivative (any pose
    callable t -> (x, y, yaw) arrays)."""
    T = timing.ticks_per_turn

    def newton(c: np.ndarray, sign: float) -> np.ndarray:
        for _ in range(6):
            d0, h0, *_ = _geometry(pose, timing, mount, bx, by, bz, pw, receiver, c, b_idx)
            d1, h1, *_ = _geometry(pose, timing, mount, bx, by, bz, pw, receiver, c + 1.0, b_idx)
            g0, g1 = d0 + sign * h0, d1 + sign * h1
            step_c = g0 / (g1 - g0)
            c = c - step_c
            with np.errstate(invalid='ignore'):
                if not np.any(np.abs(step_c) >= 1e-7):
                    break
        return c

    c_r = newton(c, +1.0)
    _, h_r, *_ = _geometry(pose, timing, mount, bx, by, bz, pw, receiver, c_r, b_idx)
    c_f = newton(c_r + 2.0 * h_r / (2 * math.pi) * T, -1.0)
    ok = np.isfinite(c_r) & np.isfinite(c_f) & (c_f > c_r) & (c_f >= c_lo) & (c_r <= c_hi)
    b_idx, c_r, c_f = b_idx[ok], c_r[ok], c_f[ok]
    c_m = 0.5 * (c_r + c_f)
    _, _, bearing, dist, t_m = _geometry(pose, timing, mount, bx, by, bz, pw, receiver, c_m, b_idx)
    return [WindowTruth(beacons[i].beacon_id, float(r), float(fa), float(br), float(d), float(tm))
            for i, r, fa, br, d, tm in zip(b_idx, c_r, c_f, bearing, dist, t_m)]


def simulate_interval(beacons: Sequence[BeaconEmitter], pose, t_start: float, t_end: float, *,
                      timing: TurretTiming, receiver: ReceiverModel,
                      mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
                      rng: np.random.Generator | None = None) -> Capture:
    """Capture stream of sensor times [t_start, t_end) (see :func:`simulate_counts`)."""
    if not t_end > t_start:
        raise ValueError(f't_end ({t_end}) must be after t_start ({t_start})')
    return simulate_counts(beacons, pose, float(timing.count_at(t_start)),
                           float(timing.count_at(t_end)), timing=timing, receiver=receiver,
                           mount=mount, rng=rng)


def simulate_revolution(beacons: Sequence[BeaconEmitter], pose, k: int, *, timing: TurretTiming,
                        receiver: ReceiverModel,
                        mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
                        rng: np.random.Generator | None = None) -> Capture:
    """Simulate revolution ``k``: from zero reference k (included) to zero reference k+1."""
    c0 = timing.revolution_start_count(k)
    return simulate_counts(beacons, pose, c0, c0 + timing.ticks_per_turn, timing=timing,
                           receiver=receiver, mount=mount, rng=rng)


def capture_margin(receiver: ReceiverModel, timer_hz: float) -> float:
    """How far [counts] beyond an interval the bursts still shape the capture inside it: the AGC's
    silence rule and the longest noise burst, plus a guard."""
    return max(receiver.agc_silence_s * timer_hz, receiver.noise_burst_max_s * timer_hz) + 64.0


def simulate_counts(beacons: Sequence[BeaconEmitter], pose, c0: float, c1: float, *,
                    timing: TurretTiming, receiver: ReceiverModel,
                    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    rng: np.random.Generator | None = None,
                    windows: list[WindowTruth] | None = None) -> Capture:
    """Simulate the capture stream of continuous timer counts [c0, c1).

    ``pose`` gives the robot pose in map as a function of sensor time (a :class:`Trajectory`,
    a ``TwistPoseHistory``, any callable t -> (x, y, yaw), or a fixed (x, y, yaw)); ``mount`` is
    the turret offset on base_link [m]. Consecutive intervals form one continuous stream: the
    emission and the windows are deterministic functions of time, and each nominal edge belongs
    to exactly one interval (windows straddling the limits are simulated whole, only their edges
    inside the interval are returned). ``windows``: the result of :func:`find_windows` over
    [c0 − capture_margin, c1 + capture_margin] when the caller has it already.
    """
    if not c1 > c0:
        raise ValueError(f'c1 ({c1}) must be after c0 ({c0})')
    mount = tuple(float(v) for v in mount)
    f_hz = timing.timer_hz
    margin = capture_margin(receiver, f_hz)
    if windows is None:
        windows = find_windows(beacons, pose, c0 - margin, c1 + margin, timing=timing,
                               receiver=receiver, mount=mount)
    # One row of bursts (a handful per window): the gating, the OR, the receiver and the latch
    # on floats, with the arithmetic of gate_code, merge_bursts and receiver_response (the
    # batch forms, tested equal in tests/unit/test_fast_paths.py) and the same random draws.
    starts: list[float] = []
    ends: list[float] = []
    if windows:
        by_id = {b.beacon_id: b for b in beacons}
        for bid in sorted({w.beacon_id for w in windows}):
            _gate_code_row(by_id[bid], [w for w in windows if w.beacon_id == bid], timing,
                           starts, ends)
    noise = receiver.noise_burst_rate_hz > 0 and rng is not None
    if noise:
        lo, hi = c0 - margin, c1 + margin
        n = rng.poisson(receiver.noise_burst_rate_hz * (hi - lo) / f_hz)
        ns = rng.uniform(lo, hi, n)
        starts += ns.tolist()
        ends += (ns + rng.uniform(0.0, receiver.noise_burst_max_s * f_hz, n)).tolist()
    if not (windows or noise):  # no window, no spurious burst: nothing to latch, no noise drawn
        return Capture(np.zeros(0, np.int64), np.zeros(0, np.uint8),
                       timing.zero_references(c0, c1), [], (c0, c1))
    s, e = _merge_bursts_row(starts, ends)
    rise, fall, n_rise, n_fall = _receiver_response_row(s, e, receiver, f_hz, rng)
    # latched ticks (a negative count is no tick: dropped, as the batch form's pads; a count
    # ≥ 0 latches a tick ≥ 0)
    if not rise or (min(rise) >= 0.0 and min(fall) >= 0.0):
        jittered, nominal = rise + fall, n_rise + n_fall
        levels = [1] * len(rise) + [0] * len(fall)
    else:
        jittered, nominal, levels = [], [], []
        for edges, nominal_edges, level in ((rise, n_rise, 1), (fall, n_fall, 0)):
            for x, x_n in zip(edges, nominal_edges):
                if x >= 0.0:
                    jittered.append(x)
                    nominal.append(x_n)
                    levels.append(level)
    order = sorted(range(len(jittered)), key=jittered.__getitem__)     # stable
    nominal.sort()                         # ownership by the nominal (noise-free) instant
    own = [i for i, x_n in zip(order, nominal) if c0 <= x_n < c1]
    win = [w for w in windows if c0 <= w.rise_count < c1]
    return Capture(np.array([math.floor(jittered[i]) for i in own], dtype=np.int64),
                   np.array([levels[i] for i in own], dtype=np.uint8),
                   timing.zero_references(c0, c1), win, (c0, c1))


def _gate_code_row(b: BeaconEmitter, ws: list, timing: TurretTiming, starts: list,
                   ends: list) -> None:
    """:func:`gate_code` of beacon ``b``'s windows ``ws`` on floats: the bursts of E AND R_0
    appended to ``starts``/``ends`` [counts], window after window, in time order."""
    f_hz = timing.timer_hz
    dt0 = timing.t0_s - b.ref_time_s
    rate = 1.0 + 1e-6 * b.drift_ppm
    phase, bit = b.phase_s, b.bit_period_s
    c_r = [w.rise_count for w in ws]
    c_f = [w.fall_count for w in ws]
    runs = code_runs(b.code)
    if runs.constant:
        starts += c_r
        ends += c_f
        return
    u_r = [(phase + (dt0 + c / f_hz) * rate) / bit for c in c_r]     # bit_position
    u_f = [(phase + (dt0 + c / f_hz) * rate) / bit for c in c_f]
    L = runs.length
    bases = [math.floor(u / L) * L for u in u_r]
    ur = [u - base for u, base in zip(u_r, bases)]
    uf = [u - base for u, base in zip(u_f, bases)]
    S, E = _run_table(b.code, int(math.ceil(max(uf) / L)) + 2)
    last = len(S) - 1
    for cr, cf, r0, f0 in zip(c_r, c_f, ur, uf):
        if not f0 > r0:
            continue
        first = bisect.bisect_right(E, r0)
        n = bisect.bisect_left(S, f0) - first
        if n <= 0:
            continue
        scale = (cf - cr) / (f0 - r0)
        for q in range(first, first + n):
            # min(q, last), max(S[q], r0), min(E[q], f0) as comparisons (a few per burst)
            if q > last:
                q = last
            s, e = S[q], E[q]
            starts.append(cr + ((r0 if r0 > s else s) - r0) * scale)
            ends.append(cr + ((f0 if f0 < e else e) - r0) * scale)


@functools.lru_cache(maxsize=256)
def _run_table(code: str, n_rep: int) -> tuple[list, list]:
    """The ON runs of ``code`` over n_rep periods from one period before 0 [bits]: (starts,
    ends) as :func:`gate_code` lays them out."""
    runs = code_runs(code)
    L = runs.length
    S, E = [], []
    for j in range(n_rep):
        rep = (j - 1.0) * L
        S += [rep + v for v in runs.on_start.tolist()]
        E += [rep + v for v in runs.on_end.tolist()]
    return S, E


def _merge_bursts_row(start: list, end: list) -> tuple[list, list]:
    """:func:`merge_bursts` of one row of finite bursts, on floats."""
    if not start:
        return [], []
    order = sorted(range(len(start)), key=start.__getitem__)           # stable
    out_s, out_e = [], []
    run_max = -math.inf
    for i in order:
        s, e = start[i], end[i]
        if not out_s or s > run_max:
            out_s.append(s)
            out_e.append(e)
        elif e > out_e[-1]:
            out_e[-1] = e
        if e > run_max:
            run_max = e
    return out_s, out_e


def _receiver_response_row(s: list, e: list, receiver: ReceiverModel, timer_hz: float,
                           rng: np.random.Generator | None) -> tuple[list, list, list, list]:
    """:func:`receiver_response` of one row of time-ordered, disjoint bursts, on floats:
    (rise, fall, nominal rise, nominal fall) [counts], the same random draws."""
    if receiver.and_hypothesis and s:
        shortest = receiver.min_burst_s * timer_hz
        kept = [(a, b) for a, b in zip(s, e) if (b - a) >= shortest]
        s, e = [a for a, _ in kept], [b for _, b in kept]
    ns, ne = list(s), list(e)
    if not s:
        return s, e, ns, ne
    silence = receiver.agc_silence_s * timer_hz
    first = [(a - p) >= silence for a, p in zip(s, [-math.inf] + e[:-1])]
    jitter = (receiver.first_edge_sigma_s > 0 or receiver.edge_sigma_s > 0) and rng is not None
    delay = receiver.first_edge_delay_s
    if delay:
        s = [a + (delay * timer_hz if f else 0.0) for a, f in zip(s, first)]
    if jitter:
        n = len(s)
        z = rng.standard_normal(2 * n).tolist()       # = the rise draws, then the fall draws
        sig_first = receiver.first_edge_sigma_s * timer_hz
        sig = receiver.edge_sigma_s * timer_hz
        s = [a + (sig_first if f else sig) * g for a, f, g in zip(s, first, z)]
        sig_e = receiver.edge_sigma_s * timer_hz
        e = [b + sig_e * g for b, g in zip(e, z[n:])]
    if jitter or delay:
        keep = [i for i, (a, b) in enumerate(zip(s, e)) if math.isfinite(a) and b > a]
        if len(keep) < len(s):
            s, e = [s[i] for i in keep], [e[i] for i in keep]
            ns, ne = [ns[i] for i in keep], [ne[i] for i in keep]
        # Keep the output a valid alternating signal even if jitter reordered neighbouring edges.
        inter = sorted(s + e)
        s, e = inter[0::2], inter[1::2]
    return s, e, ns, ne
