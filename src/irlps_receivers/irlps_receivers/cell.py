"""A basic locating cell (BLC) of ceiling receivers: the model at given emitter positions.

This is the one function the receivers node and the localization use: for M emitter positions
(vectorised) it gives, per receiver, the photocurrent (eq. 1), SNR_eff (eq. 9-12), the
above-threshold mask (eq. 21), the main receiver (best signal, Section II-A, or a fixed one as in
Section VII), the coverage index
(eq. 22), and the one-sigma noise of each pair (i vs main).

Noise of a pair. The paper's noise is per channel: receiver i's additive noise (variance
sigma_i^2 = 1/SNR_eff,i [rad^2]) and the reference's PLL phase noise (sigma_ref^2 = 1/SNR_PLL),
the latter shared by every pair of an epoch. So the range differences of one batch have the
covariance

    R_ii = (sigma_i^2 + sigma_ref^2) k^2,   R_ij = sigma_ref^2 k^2  (i != j),   k = c / (2 pi f0)

``range_difference_var_m2`` is R_ii and ``reference_var_m2`` is the shared part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dpoa
from .coverage import check_main_receiver, choose_main
from .frontend import FrontEnd
from .hardware import HardwareParams
from .radiometry import Optics, lens_arrangement, photocurrent_and_distance, photocurrent_rms


def square_cell(center_xy=(0.0, 0.0), side_m: float = 3.0, ceiling_m: float = 3.0) -> np.ndarray:
    """The paper's BLC: four corners then the centre (RP5, the default main) of a square cell.

    Returns (5, 3) receiver positions [m]. Order: (-,-), (+,-), (+,+), (-,+), centre.
    """
    if not side_m > 0:
        raise ValueError(f'side_m: must be > 0, got {side_m!r}')
    cx, cy = float(center_xy[0]), float(center_xy[1])
    h = 0.5 * side_m
    return np.array([[cx - h, cy - h, ceiling_m], [cx + h, cy - h, ceiling_m],
                     [cx + h, cy + h, ceiling_m], [cx - h, cy + h, ceiling_m],
                     [cx, cy, ceiling_m]], dtype=float)


@dataclass(frozen=True)
class LinkState:
    """The model at M emitter positions for N receivers (arrays (M, N) unless noted)."""

    emitters: np.ndarray                # (M, 3) [m]
    ranges_m: np.ndarray                # D_i
    photocurrent_a: np.ndarray          # rms I_0i of eq. (1)
    snr_eff_db: np.ndarray              # eq. (9)-(12); -inf where nothing is received
    above_threshold: np.ndarray         # c_ik of eq. (21) (bool)
    coverage_index: np.ndarray          # (M,) CI_k of eq. (22)
    main_index: np.ndarray              # (M,) main receiver (coverage.choose_main), -1 if none
    snr_pll_db: np.ndarray              # (M,) PLL loop SNR on the main receiver (-inf if none)
    phase_std_rad: np.ndarray           # sigma_i = 1/sqrt(SNR_eff,i), the channel part
    reference_phase_var_rad2: np.ndarray  # (M,) sigma_ref^2 = 1/SNR_PLL
    pair_mask: np.ndarray               # pair (i vs main) exists: above threshold, i != main
    true_phase_rad: np.ndarray          # noiseless DPOA of each pair (NaN if no pair)
    range_difference_m: np.ndarray      # D_i - D_main (NaN if no pair)
    range_difference_var_m2: np.ndarray  # (sigma_i^2 + sigma_ref^2) k^2 (NaN if no pair)
    reference_var_m2: np.ndarray        # (M,) sigma_ref^2 k^2 (NaN if no main)

    def pair_covariance(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(receiver indices, covariance [m^2]) of the pairs of epoch ``m`` (see module doc)."""
        idx = np.flatnonzero(self.pair_mask[m])
        cov = np.full((idx.size, idx.size), self.reference_var_m2[m])
        cov[np.diag_indices(idx.size)] = self.range_difference_var_m2[m, idx]
        return idx, cov


class ReceiverCell:
    """N ceiling receivers (pointing down) and the hardware model, evaluated at emitter
    positions. ``main_receiver`` (a receiver index) fixes the main receiver wherever it is above
    threshold, as the paper's Section VII does with the centre RP5; None (default) = the best
    signal (Section II-A)."""

    def __init__(self, hw: HardwareParams, receivers: np.ndarray,
                 receiver_normals: np.ndarray | None = None,
                 main_receiver: int | None = None) -> None:
        receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
        if receivers.ndim != 2 or receivers.shape[1] != 3 or receivers.shape[0] < 1:
            raise ValueError(f'receivers: expected an (N, 3) array of positions, got shape '
                             f'{receivers.shape}')
        if not np.all(np.isfinite(receivers)):
            raise ValueError('receivers: positions must be finite')
        self.hw = hw
        self.receivers = receivers
        self.receiver_normals = receiver_normals
        self.main_receiver = check_main_receiver(main_receiver, receivers.shape[0])
        self.frontend = FrontEnd.from_hardware(hw)
        self.optics: Optics = lens_arrangement(hw)
        self.errors = dpoa.EstimatorErrors.from_hardware(hw)

    @property
    def n(self) -> int:
        return self.receivers.shape[0]

    def photocurrent(self, emitters: np.ndarray) -> np.ndarray:
        """(M, N) rms photocurrents [A] (eq. 1)."""
        return photocurrent_rms(self.hw, emitters, self.receivers, optics=self.optics,
                                receiver_normals=self.receiver_normals)

    def evaluate(self, emitters: np.ndarray, threshold_db: float | None = None) -> LinkState:
        """The model at emitter positions ``emitters`` ((M, 3) or (3,), metres, map frame).

        ``threshold_db`` defaults to the hardware set's ``snr_threshold_db``.
        """
        hw, fe = self.hw, self.frontend
        threshold = hw.snr_threshold_db if threshold_db is None else float(threshold_db)
        emitters = np.atleast_2d(np.asarray(emitters, dtype=float))
        # the photocurrent's distances are D_i (the same receivers − emitters, the same sum)
        current, ranges = photocurrent_and_distance(hw, emitters, self.receivers,
                                                    optics=self.optics,
                                                    receiver_normals=self.receiver_normals)
        snr_db = fe.snr_eff_db(current)
        above = snr_db >= threshold                                           # eq. (21)
        ci = above.sum(axis=1)                                                # eq. (22)
        main = choose_main(current, above, self.main_receiver)
        has_main = main >= 0
        ref = np.maximum(main, 0)
        rows = np.arange(emitters.shape[0])
        main_current = np.where(has_main, current[rows, ref], 0.0)
        snr_pll_db = np.where(has_main, fe.snr_pll_db(main_current), -np.inf)
        with np.errstate(over='ignore'):
            phase_std = dpoa.channel_phase_std_rad(snr_db)
            ref_var = np.where(has_main, 10.0 ** (-snr_pll_db / 10.0), np.nan)
        pair = above & has_main[:, None] & (np.arange(self.n)[None, :] != main[:, None])
        k = hw.metres_per_radian
        rd = np.where(pair, ranges - ranges[rows, ref][:, None], np.nan)
        var = np.where(pair, (phase_std ** 2 + ref_var[:, None]) * k * k, np.nan)
        return LinkState(emitters=emitters, ranges_m=ranges, photocurrent_a=current,
                         snr_eff_db=snr_db, above_threshold=above, coverage_index=ci,
                         main_index=main, snr_pll_db=snr_pll_db, phase_std_rad=phase_std,
                         reference_phase_var_rad2=ref_var, pair_mask=pair,
                         true_phase_rad=rd / k, range_difference_m=rd,
                         range_difference_var_m2=var, reference_var_m2=ref_var * k * k)

    def draw_dpoa(self, state: LinkState, rng: np.random.Generator,
                  true_range_difference_m: np.ndarray | None = None) -> np.ndarray:
        """Noisy DPOAs [rad] of every pair, eq. (14) (NaN where there is no pair).

        ``true_range_difference_m`` (M, N) replaces the geometric range differences (e.g. after the
        F4 lag of a moving robot); noise levels come from ``state``.
        """
        k = self.hw.metres_per_radian
        truth = state.range_difference_m if true_range_difference_m is None \
            else np.where(state.pair_mask, true_range_difference_m, np.nan)
        phase = np.where(state.pair_mask, truth / k, 0.0)
        snr = np.where(state.pair_mask, state.snr_eff_db, np.inf)
        snr_pll = np.where(np.isfinite(state.snr_pll_db), state.snr_pll_db, np.inf)
        est = dpoa.simulate_batch(phase, snr, snr_pll, self.errors, rng)
        return np.where(state.pair_mask, est, np.nan)
