"""The DPOA estimator of eq. (14), its Monte Carlo precision (eq. 16) and phase <-> range.

Eq. (14): the PC computes the DPOA from the two dc outputs of the I-Q demodulator,

    Phi_hat = arctan[ (1 + dK) (sin(phi + n_phi + phi4_I) + n_I/(pi/4))
                      / (cos(phi + n_phi + phi4_Q) + n_Q/(pi/4)) ]

with n_I/(pi/4), n_Q/(pi/4) the normalised Gaussian noises (variance 10^(-SNR_eff/10) each, see
``frontend``), dK the I/Q gain mismatch (eq. 15), n_phi the PLL phase noise of the reference
branch (variance 1/SNR_PLL, linear PLL model) and phi4_I, phi4_Q the phase offsets. The paper writes
phi4_I in both branches; a distinct phi4_Q is kept so that a quadrature error can be modelled. The
common part (phi4_I + phi4_Q)/2 is a deterministic offset "removable by calibration" (Section IV);
it is subtracted when ``calibrated``. The four-quadrant arctan (atan2) is used: identical to the
paper's arctan for |phi| < 90 deg and unambiguous beyond.

Eq. (16): the error is the RMS of Phi_hat - phi over NSIM draws (bias included). The DPOA converts
to a range difference with c / (2 pi f0): 0.048 deg <-> 1.0 cm at 4 MHz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from interfaces_py.planar import wrap_angle

from .hardware import SPEED_OF_LIGHT_M_PER_S, HardwareParams


def phase_to_range(phase_rad, f0_hz: float):
    """Range difference [m] of a DPOA [rad]: Delta d = Phi c / (2 pi f0)."""
    return np.asarray(phase_rad, dtype=float) * SPEED_OF_LIGHT_M_PER_S / (2.0 * math.pi * f0_hz)


def range_to_phase(range_m, f0_hz: float):
    """DPOA [rad] of a range difference [m]: Phi = 2 pi f0 Delta d / c."""
    return np.asarray(range_m, dtype=float) * (2.0 * math.pi * f0_hz) / SPEED_OF_LIGHT_M_PER_S


def channel_phase_std_rad(snr_eff_db):
    """One-sigma phase noise of a channel: 1/sqrt(SNR_eff) [rad] (small-noise limit of eq. 14)."""
    return 10.0 ** (-np.asarray(snr_eff_db, dtype=float) / 20.0)


def pll_phase_std_rad(snr_pll_db):
    """One-sigma PLL phase noise 1/sqrt(SNR_PLL) [rad] (linear PLL model); None -> 0 (ideal)."""
    if snr_pll_db is None:
        return 0.0
    return 10.0 ** (-np.asarray(snr_pll_db, dtype=float) / 20.0)


@dataclass(frozen=True)
class EstimatorErrors:
    """Hardware errors of the estimator (eq. 14-15)."""

    delta_k: float = 0.0
    offset_i_rad: float = 0.0
    offset_q_rad: float = 0.0
    calibrated: bool = True

    @classmethod
    def from_hardware(cls, hw: HardwareParams) -> 'EstimatorErrors':
        return cls(hw.gain_mismatch_delta_k, math.radians(hw.phase_offset_i_deg),
                   math.radians(hw.phase_offset_q_deg), hw.phase_offsets_calibrated)

    @property
    def calibration_rad(self) -> float:
        """The constant offset removed by calibration: (phi4_I + phi4_Q) / 2."""
        return 0.5 * (self.offset_i_rad + self.offset_q_rad) if self.calibrated else 0.0




def estimate(true_phase_rad, noise_i, noise_q, pll_noise_rad, errors: EstimatorErrors):
    """Eq. (14) for given draws (all arguments broadcast); returns Phi_hat in (-pi, pi] [rad].

    ``noise_i``/``noise_q`` are the normalised noises n/(pi/4) of each branch.
    """
    arg = np.asarray(true_phase_rad, dtype=float) + pll_noise_rad
    num = (1.0 + errors.delta_k) * (np.sin(arg + errors.offset_i_rad) + noise_i)   # eq. (14)
    den = np.cos(arg + errors.offset_q_rad) + noise_q                              # eq. (14)
    return wrap_angle(np.arctan2(num, den) - errors.calibration_rad)


def systematic_error(true_phase_rad, errors: EstimatorErrors):
    """Deterministic error of eq. (14) without noise (gain mismatch and offsets) [rad]."""
    phase = np.asarray(true_phase_rad, dtype=float)
    return wrap_angle(estimate(phase, 0.0, 0.0, 0.0, errors) - phase)


def simulate(true_phase_rad, snr_eff_db, n_samples: int, errors: EstimatorErrors, *,
             snr_pll_db: float | None = None, rng: np.random.Generator) -> np.ndarray:
    """Monte Carlo of eq. (14): ``n_samples`` estimates at every true phase.

    Returns an array of shape ``np.shape(true_phase_rad) + (n_samples,)`` [rad].
    """
    phase = np.asarray(true_phase_rad, dtype=float)[..., None]
    shape = phase.shape[:-1] + (n_samples,)
    sigma = channel_phase_std_rad(snr_eff_db)
    sigma = np.asarray(sigma, dtype=float)[..., None] if np.ndim(sigma) else sigma
    noise_i = rng.standard_normal(shape) * sigma
    noise_q = rng.standard_normal(shape) * sigma
    pll = rng.standard_normal(shape) * pll_phase_std_rad(snr_pll_db) if snr_pll_db is not None \
        else 0.0
    return estimate(phase, noise_i, noise_q, pll, errors)


@dataclass(frozen=True)
class Precision:
    """Eq. (16) at each true phase [rad]: RMS error (bias included), its noise and bias parts."""

    phase_rad: np.ndarray
    rms_rad: np.ndarray
    std_rad: np.ndarray
    bias_rad: np.ndarray


def precision(true_phase_rad, snr_eff_db: float, errors: EstimatorErrors, *,
              snr_pll_db: float | None = None, n_samples: int = 20000,
              rng: np.random.Generator | None = None) -> Precision:
    """The precision of eq. (16) from ``n_samples`` Monte Carlo draws per phase (Fig. 7)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    phase = np.atleast_1d(np.asarray(true_phase_rad, dtype=float))
    err = wrap_angle(simulate(phase, snr_eff_db, n_samples, errors, snr_pll_db=snr_pll_db, rng=rng)
                - phase[:, None])
    rms = np.sqrt(np.mean(err ** 2, axis=1))                                        # eq. (16)
    return Precision(phase, rms, np.std(err, axis=1), np.mean(err, axis=1))


def analytic_rms_rad(true_phase_rad, snr_eff_db, errors: EstimatorErrors,
                     snr_pll_db: float | None = None):
    """Small-noise value of eq. (16): sqrt(1/SNR_eff + 1/SNR_PLL + bias^2) [rad]."""
    var = channel_phase_std_rad(snr_eff_db) ** 2 + pll_phase_std_rad(snr_pll_db) ** 2
    return np.sqrt(var + systematic_error(true_phase_rad, errors) ** 2)


def simulate_batch(true_phase_rad: np.ndarray, snr_eff_db: np.ndarray, snr_pll_db: np.ndarray,
                   errors: EstimatorErrors, rng: np.random.Generator) -> np.ndarray:
    """One noisy DPOA per receiver pair for M epochs, eq. (14).

    ``true_phase_rad`` and ``snr_eff_db`` are (M, N) (pairs i vs the main receiver of the epoch);
    ``snr_pll_db`` is (M,), the main receiver's PLL. The PLL phase noise is drawn once per epoch and
    shared by every pair of that epoch (they all use the same reference), which is why the range
    differences of one batch are correlated (covariance = the reference variance).
    """
    phase = np.asarray(true_phase_rad, dtype=float)
    sigma = channel_phase_std_rad(snr_eff_db)
    noise_i = rng.standard_normal(phase.shape) * sigma
    noise_q = rng.standard_normal(phase.shape) * sigma
    pll = rng.standard_normal((phase.shape[0], 1)) \
        * pll_phase_std_rad(np.asarray(snr_pll_db, dtype=float))[:, None]
    return estimate(phase, noise_i, noise_q, pll, errors)
