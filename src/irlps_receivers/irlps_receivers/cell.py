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

import math
from dataclasses import dataclass

import numpy as np

from interfaces_py.planar import wrap_angle

from . import dpoa
from .coverage import check_main_receiver, choose_main
from .frontend import FrontEnd
from .hardware import HardwareParams
from .radiometry import (DOWN, Optics, lens_arrangement, photocurrent_and_distance,
                         photocurrent_rms)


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
        # for _evaluate_one: the receivers and their normals as rows of floats
        self._rows = receivers.tolist()
        self._normal_rows = (np.broadcast_to(DOWN, receivers.shape) if receiver_normals is None
                             else np.broadcast_to(np.asarray(receiver_normals, dtype=float),
                                                  receivers.shape)).tolist()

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
        if emitters.shape[0] == 1:
            return self._evaluate_one(emitters, threshold)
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

    def _evaluate_one(self, emitters: np.ndarray, threshold: float) -> LinkState:
        """:meth:`evaluate` at one emitter position ((1, 3)), on Python floats: the same
        equations receiver by receiver (numpy's per-call cost on (1, N) arrays was ~3/4 of a
        readout); tests/unit/test_irlps_cell.py checks it against the vectorised path."""
        hw, fe, optics = self.hw, self.frontend, self.optics
        ex, ey, ez = emitters[0].tolist()
        cos_fov = math.cos(optics.fov_half_angle_rad)
        gain = hw.responsivity_a_per_w * hw.emitter_radiant_intensity_w_per_sr * optics.area_m2
        order = hw.emitter_lambertian_order
        ranges, current = [], []
        for (rx, ry, rz), (nx, ny, nz) in zip(self._rows, self._normal_rows):
            vx, vy, vz = rx - ex, ry - ey, rz - ez
            d = math.sqrt(vx * vx + vy * vy + vz * vz)
            i = 0.0
            if d * d > 0.0:                  # (at a receiver, or closer than 1e-162 m: none)
                # radiometry.link_geometry: cos θ_e = u_er · UP, cos θ_r = −u_er · u_r
                ux, uy, uz = vx / d, vy / d, vz / d
                cos_r = -(ux * nx + uy * ny + uz * nz)
                if uz > 0.0 and cos_r > cos_fov:                          # Pi(.) of eq. (1)
                    i = gain / d ** 2 * uz ** order * cos_r                     # eq. (1)
            ranges.append(d)
            current.append(i)
        snr_db = [_db(fe.snr_eff(i)) for i in current]                   # eq. (9)-(12)
        above = [s >= threshold for s in snr_db]                         # eq. (21)
        # coverage.choose_main: the best signal above threshold, or the fixed main receiver
        main = -1
        for j, (a, i) in enumerate(zip(above, current)):
            if a and (main < 0 or i > current[main]):
                main = j
        if self.main_receiver is not None and above[self.main_receiver]:
            main = self.main_receiver
        nan = math.nan
        if main >= 0:
            snr_pll_db = _db(fe.snr_pll(current[main]))
            ref_var = _pow10(-snr_pll_db / 10.0)
            r_main = ranges[main]
        else:
            snr_pll_db, ref_var, r_main = -math.inf, nan, nan
        phase_std = [_pow10(-s / 20.0) for s in snr_db]       # dpoa.channel_phase_std_rad
        pair = [a and main >= 0 and j != main for j, a in enumerate(above)]
        k = hw.metres_per_radian
        rd = [r - r_main if p else nan for r, p in zip(ranges, pair)]
        var = [(ps ** 2 + ref_var) * k * k if p else nan for ps, p in zip(phase_std, pair)]
        rd_a = np.array([rd])
        return LinkState(emitters=emitters, ranges_m=np.array([ranges]),
                         photocurrent_a=np.array([current]), snr_eff_db=np.array([snr_db]),
                         above_threshold=np.array([above]),
                         coverage_index=np.array([sum(above)]), main_index=np.array([main]),
                         snr_pll_db=np.array([snr_pll_db]), phase_std_rad=np.array([phase_std]),
                         reference_phase_var_rad2=np.array([ref_var]), pair_mask=np.array([pair]),
                         true_phase_rad=rd_a / k, range_difference_m=rd_a,
                         range_difference_var_m2=np.array([var]),
                         reference_var_m2=np.array([ref_var * k * k]))

    def draw_dpoa(self, state: LinkState, rng: np.random.Generator,
                  true_range_difference_m: np.ndarray | None = None) -> np.ndarray:
        """Noisy DPOAs [rad] of every pair, eq. (14) (NaN where there is no pair).

        ``true_range_difference_m`` (M, N) replaces the geometric range differences (e.g. after the
        F4 lag of a moving robot); noise levels come from ``state``.
        """
        if state.pair_mask.shape[0] == 1:
            return self._draw_dpoa_one(state, rng, true_range_difference_m)
        k = self.hw.metres_per_radian
        truth = state.range_difference_m if true_range_difference_m is None \
            else np.where(state.pair_mask, true_range_difference_m, np.nan)
        phase = np.where(state.pair_mask, truth / k, 0.0)
        snr = np.where(state.pair_mask, state.snr_eff_db, np.inf)
        snr_pll = np.where(np.isfinite(state.snr_pll_db), state.snr_pll_db, np.inf)
        est = dpoa.simulate_batch(phase, snr, snr_pll, self.errors, rng)
        return np.where(state.pair_mask, est, np.nan)

    def _draw_dpoa_one(self, state: LinkState, rng: np.random.Generator,
                       true_range_difference_m: np.ndarray | None) -> np.ndarray:
        """:meth:`draw_dpoa` of one epoch on Python floats: dpoa.simulate_batch's draws (the
        same calls on the generator, so the same numbers) and eq. (14) pair by pair."""
        pair = state.pair_mask[0].tolist()
        k = self.hw.metres_per_radian
        truth = (state.range_difference_m if true_range_difference_m is None
                 else true_range_difference_m)[0].tolist()
        snr = state.snr_eff_db[0].tolist()
        snr_pll = float(state.snr_pll_db[0])
        n = len(pair)
        # channel noise σ_i = 1/sqrt(SNR_eff) (none off the pairs), the PLL's shared by the epoch
        noise_i = rng.standard_normal((1, n))[0].tolist()
        noise_q = rng.standard_normal((1, n))[0].tolist()
        pll = float(rng.standard_normal((1, 1))[0, 0]) \
            * (_pow10(-snr_pll / 20.0) if math.isfinite(snr_pll) else 0.0)
        e = self.errors
        gain, cal = 1.0 + e.delta_k, e.calibration_rad
        out = []
        for p, d, s, ni, nq in zip(pair, truth, snr, noise_i, noise_q):
            if not p:
                out.append(math.nan)
                continue
            sigma = _pow10(-s / 20.0)
            arg = d / k + pll
            num = gain * (math.sin(arg + e.offset_i_rad) + ni * sigma)             # eq. (14)
            den = math.cos(arg + e.offset_q_rad) + nq * sigma                      # eq. (14)
            out.append(wrap_angle(math.atan2(num, den) - cal))
        return np.array([out])


def _db(x: float) -> float:
    """10·log10(x) [dB] of a float, −inf at 0 (as numpy's under errstate(divide='ignore'))."""
    return 10.0 * math.log10(x) if x > 0.0 else -math.inf


def _pow10(x: float) -> float:
    """10 ** x of a float, inf when it overflows (as numpy's under errstate(over='ignore'))."""
    try:
        return 10.0 ** x
    except OverflowError:
        return math.inf
