"""``beams-table2``: reproduce Table II and Fig. 14 (Section VII-C), Fig. 17 with --natural-noise.

The simulator the paper describes: one beacon, a sweep of angular windows, N turns each, for the
codes C_k, C5, C5b, C5c. Every turn goes through the same turret physics (code AND window, capture
latch) and the same decoder as the sensor node, through their vectorised batch entry points
(:func:`beams_sensor.turret.simulate_static_turns`, :func:`beams_sensor.decoder.decode_batch`);
only detections the decoder accepts (status ok) enter the statistics. For each code it prints
the theoretical and simulated bias of Φ_w (eq. 24) and maximum over the sweep of var(Φ_b) (eq. 22).

Phase models: ``random`` (default) draws an independent emission phase each turn — the
stationarity assumption under which eq. 10-24 are derived; ``continuous`` lets the beacon emit
continuously with a drifting clock while the turret turns, so consecutive turns see phases that
advance by T_rev mod T_code. Near a resonance (T_rev·(1+drift) close to a small-denominator
fraction of the code period) the continuous model samples only a few phases for thousands of
turns and the per-window variance wanders far from the stationary value.

Capture: ``continuous`` (the default of every entry point: CLI, :func:`simulate_code`,
:func:`run`, :func:`format_table`, :func:`to_json`) feeds the decoder the unlatched timer counts.
The theory (eq. 10-24) is in continuous angle, and the paper does not state its simulator's time
resolution: the four parameters it lists (VII-C) are the angular window, the code, the turret
period and the number of turns. ``latched`` feeds the same decoder the integer ticks the PIC's
capture module latches, as the sensor node does. With a noise-free receiver a window limit sits
at the same sub-tick position every turn, so the latch moves that window's var(Φ_b) by up to
±3/(2·φ0[ticks]) around eq. 22 (:func:`beams_sensor.variance.latched_variance_ratio`), and the
maximum over the sweep picks the windows where it adds the most.

Exact column: for a noise-free receiver, next to the Monte Carlo, every window of the sweep is
also evaluated without sampling noise (:func:`exact_window_statistics`): the emission phase is
integrated over one code period piece by piece — between two consecutive phases at which an
edge jumps (a bit boundary or an AND-hypothesis sliver reaching a window limit, and with latched
ticks an edge crossing a tick), Φ_r and Φ_f are linear in the phase, so a two-point
Gauss-Legendre rule per piece gives their mean and variance exactly. With continuous counts it
meets eq. 22 and eq. 24 to rounding; what the Monte Carlo maximum adds on top is sampling noise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from beams_beacons.codes import TABLE2_CODES
from interfaces_py.progress import add_progress_arguments, progress

from .decoder import decode_batch
from .turret import (BIT_PERIOD_S, BeaconEmitter, ReceiverModel, TurretTiming,
                     simulate_static_turns, static_window_counts)
from .variance import effective_statistics, latched_variance_ratio, natural_bearing_variance

# Paper's Table II (simulation and experiment columns), degrees and degrees².
PAPER_SIM = {'C_k': (0.0, 0.0), 'C5': (-1.78e-2, 3.36e-4), 'C5b': (-6.33e-2, 2.35e-3),
             'C5c': (-1.22e-1, 6.80e-3)}
PAPER_EXP = {'C_k': (0.0, 3.93e-3), 'C5': (-4.85e-2, 5.49e-3), 'C5b': (-9.53e-2, 1.00e-2),
             'C5c': (-1.56e-1, 1.82e-2)}
#: Natural variance of Φ_b measured with C_k (Table II, experiments), used by --natural-noise.
PAPER_NATURAL_VAR_DEG2 = 3.93e-3
#: Jitter of the edges after the first one (AGC settled) in the natural-noise mode [s].
SETTLED_EDGE_SIGMA_S = 1.5e-6
CAPTURE_MODES = ('latched', 'continuous')
#: One default for every entry point: the unlatched counts eq. 22 and 24 are derived for.
DEFAULT_CAPTURE = 'continuous'


@dataclass
class CodeResult:
    """Sweep results of one code (angles in radians)."""

    windows: np.ndarray        # true angular window φ_W of each sweep point
    mean_window: np.ndarray    # mean Φ_w
    var_bearing: np.ndarray    # var Φ_b
    rejected: int              # turns the decoder did not accept
    theory_bias: float
    theory_max_var: float
    p0: float = 0.0            # p0, φ0 the receiver experiences (AND-adjusted when it is on)
    phi0: float = 0.0
    bearings: np.ndarray | None = None       # true bearing of each window (drawn per window)
    exact_mean_window: np.ndarray | None = None   # noise-free phase integral (None: noisy rx)
    exact_var_bearing: np.ndarray | None = None

    @property
    def bias(self) -> float:
        return float(np.nanmean(self.mean_window - self.windows))

    @property
    def max_var(self) -> float:
        return float(np.nanmax(self.var_bearing))

    @property
    def exact_bias(self) -> float | None:
        if self.exact_mean_window is None:
            return None
        return float(np.nanmean(self.exact_mean_window - self.windows))

    @property
    def exact_max_var(self) -> float | None:
        if self.exact_var_bearing is None:
            return None
        return float(np.nanmax(self.exact_var_bearing))


def default_window_range(receiver: ReceiverModel | None = None, intensity_w_sr: float = 0.04
                         ) -> tuple[float, float]:
    """The paper's sweep: windows of a beacon from 6 m (≈20 bits) to 1 m (Section VII-B) [rad]."""
    rx = receiver or ReceiverModel()
    return 2 * rx.half_window(intensity_w_sr, 6.0), 2 * rx.half_window(intensity_w_sr, 1.0)


def natural_receiver(natural_var_rad2: float, *, timing: TurretTiming) -> ReceiverModel:
    """Receiver with the AND hypothesis and the natural noise of the Fig. 17 simulation: a noisy
    first edge (AGC) whose sigma reproduces ``natural_var_rad2`` for C_k, sharp later edges."""
    w = timing.omega
    first = 4.0 * natural_var_rad2 - (SETTLED_EDGE_SIGMA_S * w) ** 2
    if first <= 0:
        raise ValueError(f'natural variance {natural_var_rad2} rad² is below the settled-edge '
                         f'jitter floor')
    return ReceiverModel(and_hypothesis=True, first_edge_sigma_s=math.sqrt(first) / w,
                         edge_sigma_s=SETTLED_EDGE_SIGMA_S)


def simulate_code(code: str, windows: np.ndarray, n_turns: int, *, receiver: ReceiverModel,
                  timing: TurretTiming, rng: np.random.Generator, phase_model: str = 'random',
                  drift_ppm: float = 30.0, bit_period_s: float = BIT_PERIOD_S,
                  capture: str = DEFAULT_CAPTURE, exact: bool = True,
                  step: Callable[[int], None] | None = None) -> CodeResult:
    """Sweep the windows for one code; n_turns turns per window. ``capture`` = ``continuous``
    (unlatched counts: the theory's and, as far as the paper says, its simulator's) or
    ``latched`` (integer ticks, what the PIC gives). ``exact``: also evaluate each window without
    sampling noise (:func:`exact_window_statistics`) when the receiver is noise-free.
    ``step(1)`` is called after each window of each pass (progress bars)."""
    if phase_model not in ('random', 'continuous'):
        raise ValueError(f'phase_model must be random or continuous, got {phase_model!r}')
    _check_capture(capture)
    period = len(code) * bit_period_s
    M = len(windows)
    mean_w = np.full(M, np.nan)
    var_b = np.full(M, np.nan)
    bearings = np.full(M, np.nan)
    rejected = 0
    turns = np.arange(n_turns)
    for m, w in enumerate(windows):
        bearing = rng.uniform(0.0, 2 * math.pi)
        bearings[m] = bearing
        drift = rng.uniform(-drift_ppm, drift_ppm) if phase_model == 'continuous' else 0.0
        beacon = BeaconEmitter(0, math.cos(bearing), math.sin(bearing), 0.0, code,
                               bit_period_s=bit_period_s, phase_s=rng.uniform(0.0, period),
                               drift_ppm=drift)
        offsets = rng.uniform(0.0, period, n_turns) if phase_model == 'random' else None
        res, phi_b, phi_w = _simulate_and_decode(beacon, float(w), bearing, turns, offsets,
                                                 timing, receiver, capture, rng)
        ok = res.status == 0
        rejected += int(np.sum(~ok))
        if step is not None:
            step(1)
        if np.sum(ok) < 2:
            continue
        err = (phi_b[ok] - bearing + math.pi) % (2 * math.pi) - math.pi
        mean_w[m] = np.mean(phi_w[ok])
        var_b[m] = np.var(err, ddof=1)
    stats = effective_statistics(code, receiver, bit_period_s=bit_period_s,
                                 timer_hz=timing.timer_hz, ticks_per_turn=timing.ticks_per_turn)
    natural = natural_bearing_variance(receiver, timer_hz=timing.timer_hz,
                                       ticks_per_turn=timing.ticks_per_turn)
    ex_mean = ex_var = None
    if exact and _noise_free(receiver):
        ex_mean, ex_var = np.full(M, np.nan), np.full(M, np.nan)
        for m, w in enumerate(windows):
            ex_mean[m], ex_var[m] = exact_window_statistics(
                code, float(w), float(bearings[m]), receiver=receiver, timing=timing,
                bit_period_s=bit_period_s, capture=capture)
            if step is not None:
                step(1)
    return CodeResult(np.asarray(windows, dtype=float), mean_w, var_b, rejected,
                      stats.window_bias, stats.max_bearing_variance + natural, stats.p0,
                      stats.phi0, bearings, ex_mean, ex_var)


def _check_capture(capture: str) -> None:
    if capture not in CAPTURE_MODES:
        raise ValueError(f'capture must be latched or continuous, got {capture!r}')


def _noise_free(receiver: ReceiverModel) -> bool:
    """No random term in the receiver: its statistics are a deterministic phase integral."""
    return (receiver.first_edge_sigma_s == 0 and receiver.edge_sigma_s == 0
            and receiver.noise_burst_rate_hz == 0)


def _progression(offset: float, spacing: float, length: float) -> np.ndarray:
    """Every x ≡ offset (mod spacing) in [0, length]."""
    first = offset % spacing
    return first + spacing * np.arange(int(math.floor((length - first) / spacing)) + 1)


def exact_phase_nodes(code: str, window_rad: float, bearing_rad: float, *,
                      receiver: ReceiverModel, timing: TurretTiming,
                      bit_period_s: float = BIT_PERIOD_S, capture: str = DEFAULT_CAPTURE
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Emission-phase offsets [s] and weights (summing to 1) that integrate a noise-free
    receiver's Φ_r, Φ_f and their squares over a uniform phase (the stationarity of VI-C) exactly.

    Over one code period the phase p [bits] shifts the emission at both window limits, u = u0 + p.
    Φ_r (Φ_f) jumps only where u_r (u_f) crosses a bit boundary, where the AND hypothesis drops
    a sliver (a cut burst of exactly ``min_burst_s``) and, latched, where the edge crosses a
    tick; between those phases it is linear in p (continuous counts) or constant (latched). Two
    Gauss-Legendre nodes per piece are then exact for the mean and the variance."""
    _check_capture(capture)
    if not _noise_free(receiver):
        raise ValueError('exact phase integration needs a noise-free receiver (no edge jitter, '
                         'no spurious bursts)')
    length = float(len(code))
    c_r, c_f = static_window_counts(window_rad, bearing_rad, np.zeros(1), timing)
    beacon = BeaconEmitter(0, 1.0, 0.0, 0.0, code, bit_period_s=bit_period_s)
    dt0 = timing.t0_s - beacon.ref_time_s
    u_r = float(beacon.bit_position(dt0 + c_r[0] / timing.timer_hz))
    u_f = float(beacon.bit_position(dt0 + c_f[0] / timing.timer_hz))
    cuts = [np.array([0.0, length]), _progression(-u_r, 1.0, length),
            _progression(-u_f, 1.0, length)]
    if receiver.and_hypothesis:
        m = receiver.min_burst_s / bit_period_s
        cuts += [_progression(-u_r - m, 1.0, length), _progression(-u_f + m, 1.0, length)]
    if capture == 'latched':
        # An edge delayed to bit boundary k sits at count c + (k - u)·(ticks per bit); it
        # crosses a tick every 1/(ticks per bit) of phase, from an origin that moves with k
        # (19.25 ticks per bit is not a whole number).
        step = (u_f - u_r) / (c_f[0] - c_r[0])
        for k in range(len(code)):
            cuts += [_progression(-u_r + c_r[0] * step + k, step, length),
                     _progression(-u_f + c_f[0] * step + k, step, length)]
    edges = np.unique(np.concatenate(cuts))
    edges = edges[(edges >= 0.0) & (edges <= length)]
    a, b = edges[:-1], edges[1:]
    keep = b - a > 1e-12
    a, b = a[keep], b[keep]
    half, mid = 0.5 * (b - a), 0.5 * (a + b)
    g = half / math.sqrt(3.0)
    nodes = np.concatenate([mid - g, mid + g])
    weights = np.concatenate([half, half]) / length
    return nodes * bit_period_s, weights


def exact_window_statistics(code: str, window_rad: float, bearing_rad: float, *,
                            receiver: ReceiverModel, timing: TurretTiming,
                            bit_period_s: float = BIT_PERIOD_S,
                            capture: str = DEFAULT_CAPTURE) -> tuple[float, float]:
    """(mean Φ_w, var Φ_b) [rad, rad²] of one window of a noise-free receiver over a uniform
    emission phase, without sampling noise, through the same physics and decoder as the Monte
    Carlo (:func:`exact_phase_nodes`); only phases the decoder accepts (ok) count."""
    offsets, weights = exact_phase_nodes(code, window_rad, bearing_rad, receiver=receiver,
                                         timing=timing, bit_period_s=bit_period_s,
                                         capture=capture)
    beacon = BeaconEmitter(0, math.cos(bearing_rad), math.sin(bearing_rad), 0.0, code,
                           bit_period_s=bit_period_s)
    res, phi_b, phi_w = _simulate_and_decode(beacon, window_rad, bearing_rad,
                                             np.zeros(offsets.size), offsets, timing, receiver,
                                             capture)
    ok = res.status == 0
    w = weights[ok]
    if w.sum() <= 0:
        return math.nan, math.nan
    w = w / w.sum()
    err = (phi_b[ok] - bearing_rad + math.pi) % (2 * math.pi) - math.pi
    mean_err = float(np.sum(w * err))
    return float(np.sum(w * phi_w[ok])), float(np.sum(w * (err - mean_err) ** 2))


def _decoder_input(edges, capture: str) -> tuple[np.ndarray, np.ndarray]:
    """What the decoder is fed: latched ticks, or the counts before the latch (pads −1)."""
    if capture == 'latched':
        return edges.ticks()
    return (np.where(np.isfinite(edges.rise), edges.rise, -1.0),
            np.where(np.isfinite(edges.fall), edges.fall, -1.0))


def _simulate_and_decode(beacon: BeaconEmitter, window_rad: float, bearing_rad: float,
                         turns: np.ndarray, offsets, timing, receiver, capture: str, rng=None):
    """One beacon seen through a fixed window on each of ``turns``: the same turret physics and
    decoder as the sensor node. Returns decode_batch's (result, Φ_b, Φ_w)."""
    edges = simulate_static_turns(beacon, window_rad, bearing_rad, turns, timing=timing,
                                  receiver=receiver, rng=rng, phase_offsets_s=offsets)
    rise, fall = _decoder_input(edges, capture)
    return decode_batch(rise, fall, edges.n_bursts, {0: beacon.code}, timer_hz=timing.timer_hz,
                        ticks_per_turn=timing.ticks_per_turn, bit_period_s=beacon.bit_period_s)


def run(n_turns: int = 1000, n_windows: int = 100, *, natural_noise: bool = False,
        natural_var_deg2: float = PAPER_NATURAL_VAR_DEG2, phase_model: str = 'random',
        drift_ppm: float = 30.0, seed: int = 0, wmin_deg: float | None = None,
        wmax_deg: float | None = None, capture: str = DEFAULT_CAPTURE,
        exact: bool = True, step: Callable[[int], None] | None = None) -> dict[str, CodeResult]:
    """Run the whole sweep for the four codes of Table II (``exact``: with the noise-free phase
    integral of every window next to the Monte Carlo, ideal receiver only). ``step``: see
    :func:`simulate_code`; :func:`sweep_steps` is the total."""
    if n_turns < 2:
        raise ValueError(f'--turns must be >= 2, got {n_turns}')
    if n_windows < 1:
        raise ValueError(f'--windows must be >= 1, got {n_windows}')
    timing = TurretTiming()
    receiver = (natural_receiver(math.radians(math.radians(natural_var_deg2)), timing=timing)
                if natural_noise else ReceiverModel.ideal())
    lo, hi = default_window_range()
    lo = math.radians(wmin_deg) if wmin_deg is not None else lo
    hi = math.radians(wmax_deg) if wmax_deg is not None else hi
    if not 0 < lo <= hi:
        raise ValueError(f'window range must satisfy 0 < wmin <= wmax, got {lo} .. {hi} rad')
    windows = np.linspace(lo, hi, n_windows)
    rng = np.random.default_rng(seed)
    return {name: simulate_code(code, windows, n_turns, receiver=receiver, timing=timing, rng=rng,
                                phase_model=phase_model, drift_ppm=drift_ppm, capture=capture,
                                exact=exact, step=step)
            for name, code in TABLE2_CODES.items()}


def sweep_steps(n_windows: int, *, natural_noise: bool = False, exact: bool = True) -> int:
    """How many ``step(1)`` calls :func:`run` makes (a Monte Carlo pass per code, and the exact
    pass when the receiver is ideal)."""
    return len(TABLE2_CODES) * n_windows * (2 if exact and not natural_noise else 1)


def _deg(x: float | None, power: int = 1) -> float | None:
    if x is None:
        return None
    for _ in range(power):
        x = math.degrees(x)
    return x + 0.0      # no -0.0


def to_json(results: dict[str, CodeResult], capture: str = DEFAULT_CAPTURE) -> dict:
    """The issue's JSON shape (degrees, degrees²), each code also naming the capture mode;
    ``exact`` is the noise-free phase integral (null when the receiver has noise)."""
    return {name: {'window_bias_deg': {'theory': _deg(r.theory_bias), 'simulated': _deg(r.bias),
                                       'exact': _deg(r.exact_bias)},
                   'max_variance_deg2': {'theory': _deg(r.theory_max_var, 2),
                                         'simulated': _deg(r.max_var, 2),
                                         'exact': _deg(r.exact_max_var, 2)},
                   'capture': capture}
            for name, r in results.items()}


def _rel(sim: float | None, theory: float) -> str:
    if sim is None:
        return 'n/a'
    return f'{100 * (sim - theory) / theory:+.2f}%' if theory else ('0' if sim == 0 else 'n/a')


def _num(x: float | None, fmt: str) -> str:
    return format(x, fmt) if x is not None else 'n/a'


def format_table(results: dict[str, CodeResult], *, natural_noise: bool, n_turns: int,
                 elapsed_s: float, capture: str = DEFAULT_CAPTURE) -> str:
    mode = ('natural noise + AND hypothesis (Fig. 17)' if natural_noise
            else 'ideal receiver (Table II / Fig. 14)')
    mode += ', latched integer ticks' if capture == 'latched' else ', continuous counts'
    n_windows = len(next(iter(results.values())).windows)
    lines = [f'BeAMS Table II, {mode}, {n_turns} turns x {n_windows} windows per code, '
             f'{elapsed_s:.1f} s',
             f'{"code":5} {"p0":>6} {"phi0":>7} | {"bias theory":>12} {"simulated":>11} {"rel":>8}'
             f' {"exact":>11} {"rel":>8} {"paper sim":>10} {"paper exp":>10} | '
             f'{"maxvar theory":>13} {"simulated":>10} {"rel":>8} {"exact":>10} {"rel":>8}'
             f' {"paper sim":>10} {"paper exp":>10} | rejected']
    for name, r in results.items():
        bt, bs, be = _deg(r.theory_bias), _deg(r.bias), _deg(r.exact_bias)
        vt, vs, ve = _deg(r.theory_max_var, 2), _deg(r.max_var, 2), _deg(r.exact_max_var, 2)
        ps, pe = PAPER_SIM[name], PAPER_EXP[name]
        lines.append(f'{name:5} {r.p0:6.4f} {_deg(r.phi0):7.4f} | {bt:12.4e} {bs:11.4e} '
                     f'{_rel(bs, bt):>8} {_num(be, "11.4e"):>11} {_rel(be, bt):>8} '
                     f'{ps[0]:10.3e} {pe[0]:10.3e} | {vt:13.4e} {vs:10.4e} {_rel(vs, vt):>8} '
                     f'{_num(ve, "10.4e"):>10} {_rel(ve, vt):>8} {ps[1]:10.3e} {pe[1]:10.3e} | '
                     f'{r.rejected}')
    lines.append('phi0 and bias in deg, variance in deg²; theory = eq. 24 / eq. 22'
                 + (' with the AND-adjusted p0, phi0 shown, plus the natural variance'
                    if natural_noise else '')
                 + '; exact = the same windows integrated over the emission phase without '
                   'sampling noise' + (' (n/a: noisy receiver)' if natural_noise else ''))
    if capture == 'latched' and not natural_noise:
        # Noise-free edges at a fixed sub-tick position: the latch alone spans this range.
        codes = {n: TABLE2_CODES[n] for n in results if '0' in TABLE2_CODES.get(n, '')}
        span = ', '.join(f'{n} {100 * (latched_variance_ratio(c, 0, 1) - 1):+.1f}'
                         f'..{100 * (latched_variance_ratio(c, 1, 0) - 1):+.1f}%'
                         for n, c in codes.items())
        lines.append(f'timer latch alone moves a window\'s var by {span} (sub-tick position of '
                     f'its limits; docs/beams.md)')
    return '\n'.join(lines)


def plot(results: dict[str, CodeResult], path: str, *, natural_noise: bool) -> None:
    """Fig. 14 (or Fig. 17): mean Φ_w and var Φ_b against the angular window."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    d = np.degrees
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 8), sharex=True)
    for name, r in results.items():
        line, = ax1.plot(d(r.windows), d(r.mean_window), label=name)
        ax2.plot(d(r.windows), d(d(r.var_bearing)), color=line.get_color(), label=name)
        ax2.axhline(d(d(r.theory_max_var)), color=line.get_color(), ls='--', lw=0.8)
    ax1.set_ylabel('mean of Φ_w (deg)')
    ax1.legend()
    ax1.grid(alpha=0.3)
    ax2.set_xlabel('angular window φ_W (deg)')
    ax2.set_ylabel('variance of Φ_b (deg²)')
    ax2.grid(alpha=0.3)
    ax2.set_title('dashed: model maximum' + (' (natural + AND bound)' if natural_noise
                                             else ' p0·φ0²/6 (eq. 22)'), fontsize=9)
    fig.suptitle('BeAMS simulation: ' + ('Fig. 17 (natural noise + AND hypothesis)'
                                         if natural_noise else 'Fig. 14 (ideal receiver)'))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='beams-table2', description=__doc__.split('\n\n')[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object only')
    ap.add_argument('--turns', type=int, default=1000, help='turns per window (default 1000)')
    ap.add_argument('--windows', type=int, default=100, help='windows in the sweep (default 100)')
    ap.add_argument('--plot', metavar='FILE.png', help='draw the two panels of Fig. 14 (or 17)')
    ap.add_argument('--natural-noise', action='store_true',
                    help='Fig. 17 mode: AND hypothesis and natural edge noise')
    ap.add_argument('--natural-variance-deg2', type=float, default=PAPER_NATURAL_VAR_DEG2,
                    help='natural var(Φ_b) of C_k in deg² for --natural-noise (paper: 3.93e-3)')
    ap.add_argument('--phase-model', choices=('random', 'continuous'), default='random',
                    help='independent phase per turn (theory) or continuous drifting emission')
    ap.add_argument('--drift-ppm', type=float, default=30.0,
                    help='beacon clock drift drawn in ±this for --phase-model continuous')
    ap.add_argument('--capture', choices=CAPTURE_MODES, default=DEFAULT_CAPTURE,
                    help='decode the unlatched counts (default: the continuous angle of eq. 22 '
                         'and 24; the paper does not state its simulator\'s time resolution) or '
                         'the integer ticks the PIC latches (the sensor node\'s path; with a '
                         'noise-free receiver the latch moves a window\'s var(Φ_b) by up to '
                         '±8 %% for C5, see docs/beams.md)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--wmin-deg', type=float, default=None,
                    help='smallest window (default: beacon at 6 m, ~20 bits)')
    ap.add_argument('--wmax-deg', type=float, default=None,
                    help='largest window (default: beacon at 1 m)')
    add_progress_arguments(ap)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        with progress(sweep_steps(max(args.windows, 0), natural_noise=args.natural_noise),
                      'beams-table2', args.progress, 'window') as step:
            results = run(args.turns, args.windows, natural_noise=args.natural_noise,
                          natural_var_deg2=args.natural_variance_deg2,
                          phase_model=args.phase_model, drift_ppm=args.drift_ppm,
                          seed=args.seed, wmin_deg=args.wmin_deg, wmax_deg=args.wmax_deg,
                          capture=args.capture, step=step)
    except ValueError as exc:
        print(f'beams-table2: {exc}', file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - t0
    if args.plot:
        plot(results, args.plot, natural_noise=args.natural_noise)
    if args.json:
        print(json.dumps(to_json(results, args.capture)))
    else:
        print(format_table(results, natural_noise=args.natural_noise, n_turns=args.turns,
                           elapsed_s=elapsed, capture=args.capture))
        if args.plot:
            print(f'plot written to {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
