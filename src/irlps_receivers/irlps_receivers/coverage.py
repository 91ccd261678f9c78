"""SNR threshold and coverage mapping (Section VI, eq. 17-22).

Chain: wanted precision -> SNR_eff threshold (inverting eq. 16) -> threshold stage-III amplitude
K3_TH (eq. 17) -> threshold photocurrent I_0_TH (eq. 20) -> for every elementary subcell C_k of the
basic positioning region and every receiver, c_ik = [I_0ik >= I_0_TH] (eq. 21) -> coverage index
CI_k = sum_i c_ik (eq. 22). The whole grid is one vectorised evaluation (a 3 m cell at 1 cm is
90 000 subcells x 5 receivers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import dpoa
from .frontend import FrontEnd
from .hardware import HardwareParams
from .radiometry import lens_arrangement, photocurrent_rms

# The paper analyses the estimator for true DPOAs of 0..80 degrees (Section V-A).
PAPER_PHASE_RANGE_DEG = (0.0, 80.0)


def snr_threshold_for_precision(hw: HardwareParams, wanted_range_std_m: float, *,
                                snr_pll_db: float | None = None,
                                phase_range_deg: tuple[float, float] = PAPER_PHASE_RANGE_DEG,
                                n_phases: int = 161) -> float:
    """SNR_eff_TH [dB]: the lowest SNR_eff whose eq. (16) error stays below the wanted one-sigma
    range-difference precision over the phase range (the procedure of Fig. 7, solved in the
    small-noise limit: 1/SNR = target^2 - bias_max^2 - 1/SNR_PLL).

    Raises ValueError when the hardware errors alone (gain mismatch, offsets, PLL) already exceed
    the wanted precision.
    """
    if not wanted_range_std_m > 0:
        raise ValueError(f'wanted_range_std_m: must be > 0, got {wanted_range_std_m!r}')
    target = float(dpoa.range_to_phase(wanted_range_std_m, hw.modulation_frequency_hz))
    phases = np.radians(np.linspace(phase_range_deg[0], phase_range_deg[1], n_phases))
    bias = float(np.max(np.abs(dpoa.systematic_error(phases, dpoa.EstimatorErrors
                                                     .from_hardware(hw)))))
    # Fig. 8's SNR_PLL, narrowed to the loop when pll_input_bandwidth_hz is set.
    budget = target ** 2 - bias ** 2 - float(dpoa.pll_phase_std_rad(
        hw.pll_loop_snr_db(snr_pll_db))) ** 2
    if budget <= 0:
        raise ValueError(f'wanted_range_std_m: {wanted_range_std_m} m '
                         f'({math.degrees(target):.4g} deg) is out of reach: the gain '
                         f'mismatch/offsets ({math.degrees(bias):.4g} deg) and the PLL noise '
                         f'alone exceed it')
    return -10.0 * math.log10(budget)


@dataclass(frozen=True)
class Threshold:
    """The threshold levels of eq. (17)-(20) for one SNR_eff_TH."""

    snr_db: float
    k3_v: float               # K3_TH of eq. (17) [V, stage-III amplitude]
    noise_power_v2: float     # N at the threshold (eq. 10) [V^2]
    photocurrent_a: float     # I_0_TH of eq. (20) [A, rms]


def threshold(hw: HardwareParams, snr_db: float | None = None) -> Threshold:
    """Threshold amplitude and photocurrent for SNR_eff_TH ``snr_db`` (default: the hardware's)."""
    snr_db = hw.snr_threshold_db if snr_db is None else float(snr_db)
    fe = FrontEnd.from_hardware(hw)
    i_th = fe.photocurrent_for_snr(snr_db)      # the noise includes the shot noise at I_th
    noise = float(fe.noise_power(i_th))
    k3_th = (4.0 / math.pi) * math.sqrt(noise * 10.0 ** (snr_db / 10.0))          # eq. (17)
    i0_th = k3_th / (math.sqrt(2.0) * hw.transimpedance_gain_v_per_a * hw.stage2_gain
                     * hw.stage3_gain)                                              # eq. (20)
    return Threshold(snr_db, k3_th, noise, i0_th)


def choose_main(current: np.ndarray, above: np.ndarray,
                main_receiver: int | None = None) -> np.ndarray:
    """Main receiver index per row of (M, N) photocurrents: the best signal above threshold
    (the paper's dynamic "best-signal selection", Section II-A), or ``main_receiver`` (e.g. the
    centre RP5, the main receiver of the paper's Section VII) wherever it is above threshold —
    its PLL needs a signal to track, so elsewhere the best signal is used; -1 where none."""
    best = np.argmax(np.where(above, current, -1.0), axis=1)
    main = np.where(above.any(axis=1), best, -1)
    if main_receiver is not None:
        main = np.where(above[:, main_receiver], main_receiver, main)
    return main


def check_main_receiver(main_receiver: int | None, n: int) -> int | None:
    """``main_receiver`` as a receiver index in [0, n), or None (best signal)."""
    if main_receiver is None:
        return None
    if isinstance(main_receiver, bool) or not isinstance(main_receiver, (int, np.integer)) \
            or not 0 <= main_receiver < n:
        raise ValueError(f'main_receiver: expected a receiver index in [0, {n}) or None (best '
                         f'signal), got {main_receiver!r}')
    return int(main_receiver)


@dataclass(frozen=True)
class CoverageMap:
    """CI grid over the basic positioning region (row = y, column = x)."""

    origin_xy: tuple[float, float]   # lower-left corner of the grid [m, map]
    resolution_m: float
    ci: np.ndarray                   # (ny, nx) int8: CI_k, -1 where excluded (wall band)
    main: np.ndarray                 # (ny, nx) int8: main receiver (choose_main), -1 if none
    receivers: np.ndarray            # (N, 3)
    emitter_height_m: float
    threshold: Threshold

    @property
    def shape(self) -> tuple[int, int]:
        return self.ci.shape

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x (nx,) and y (ny,) of the subcell centres [m]."""
        ny, nx = self.ci.shape
        x0, y0 = self.origin_xy
        g = self.resolution_m
        return x0 + (np.arange(nx) + 0.5) * g, y0 + (np.arange(ny) + 0.5) * g

    def area_by_ci_m2(self) -> dict[int, float]:
        """Covered area [m^2] for every CI value 0..N (excluded subcells not counted)."""
        counts = np.bincount(self.ci[self.ci >= 0].ravel(), minlength=self.receivers.shape[0] + 1)
        return {k: float(c) * self.resolution_m ** 2 for k, c in enumerate(counts)}

    def area_at_least_m2(self, ci_min: int) -> float:
        return float(np.count_nonzero(self.ci >= ci_min)) * self.resolution_m ** 2

    def excluded_area_m2(self) -> float:
        return float(np.count_nonzero(self.ci < 0)) * self.resolution_m ** 2

    def main_area_m2(self) -> dict[int, float]:
        """Area [m^2] where each receiver (index) is the main (best-signal) receiver."""
        counts = np.bincount(self.main[self.main >= 0].ravel(),
                             minlength=self.receivers.shape[0])
        return {k: float(c) * self.resolution_m ** 2 for k, c in enumerate(counts)}


def coverage_map(hw: HardwareParams, receivers: np.ndarray, *, emitter_height_m: float,
                 grid_m: float, region: tuple[float, float, float, float] | None = None,
                 threshold_db: float | None = None, wall_margin_m: float = 0.0,
                 chunk: int = 200_000, main_receiver: int | None = None) -> CoverageMap:
    """The CI map of eq. (21)-(22) for receivers (N, 3) and an emitter at ``emitter_height_m``.

    ``region`` = (x_min, x_max, y_min, y_max) [m], default the receivers' bounding box (the BLC).
    Subcells whose centre lies within ``wall_margin_m`` of the region's border are excluded (the
    paper leaves a 70 cm band along walls uncovered because of multipath). ``main_receiver``:
    see :func:`choose_main` (None = best signal).
    """
    receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
    main_receiver = check_main_receiver(main_receiver, receivers.shape[0])
    if not grid_m > 0:
        raise ValueError(f'grid_m: must be > 0, got {grid_m!r}')
    if not wall_margin_m >= 0:
        raise ValueError(f'wall_margin_m: must be >= 0, got {wall_margin_m!r}')
    if region is None:
        region = (receivers[:, 0].min(), receivers[:, 0].max(),
                  receivers[:, 1].min(), receivers[:, 1].max())
    x_min, x_max, y_min, y_max = (float(v) for v in region)
    if not (x_max > x_min and y_max > y_min):
        raise ValueError(f'region: expected x_min < x_max and y_min < y_max, got {region}')
    if np.any(receivers[:, 2] <= emitter_height_m):
        raise ValueError(f'emitter_height_m: {emitter_height_m} m is not below every receiver '
                         f'(lowest at {receivers[:, 2].min()} m)')
    nx = max(1, int(round((x_max - x_min) / grid_m)))
    ny = max(1, int(round((y_max - y_min) / grid_m)))
    xs = x_min + (np.arange(nx) + 0.5) * grid_m
    ys = y_min + (np.arange(ny) + 0.5) * grid_m
    th = threshold(hw, threshold_db)
    optics = lens_arrangement(hw)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, emitter_height_m)])
    ci = np.empty(points.shape[0], dtype=np.int8)
    main = np.empty(points.shape[0], dtype=np.int8)
    for start in range(0, points.shape[0], chunk):
        current = photocurrent_rms(hw, points[start:start + chunk], receivers, optics=optics)
        covered = current >= th.photocurrent_a                                     # eq. (21)
        ci[start:start + chunk] = covered.sum(axis=1)                              # eq. (22)
        main[start:start + chunk] = choose_main(current, covered, main_receiver)
    ci = ci.reshape(ny, nx)
    main = main.reshape(ny, nx)
    if wall_margin_m > 0:
        band = ((gx - x_min < wall_margin_m) | (x_max - gx < wall_margin_m)
                | (gy - y_min < wall_margin_m) | (y_max - gy < wall_margin_m))
        ci = np.where(band, -1, ci).astype(np.int8)
        main = np.where(band, -1, main).astype(np.int8)
    return CoverageMap((x_min, y_min), float(grid_m), ci, main, receivers,
                       float(emitter_height_m), th)
