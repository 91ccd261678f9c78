"""Eq. (14) estimator, eq. (16) Monte Carlo precision, phase <-> range difference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlps_receivers import dpoa
from irlps_receivers.hardware import HardwareParams

F0 = 4e6
IDEAL = dpoa.EstimatorErrors()


def test_phase_range_conversion():
    # Delta d = Phi c / (2 pi f0): 0.048 deg = 8.37758e-4 rad -> 8.37758e-4 * 11.928363 = 9.993 mm.
    assert dpoa.phase_to_range(math.radians(0.048), F0) == pytest.approx(9.99308e-3, rel=1e-5)
    assert dpoa.range_to_phase(0.01, F0) == pytest.approx(8.38338e-4, rel=1e-5)
    # One wavelength c/f0 = 74.948 m is 2 pi.
    assert dpoa.range_to_phase(299792458.0 / F0, F0) == pytest.approx(2 * math.pi)


def test_noiseless_estimator_is_exact_without_errors():
    phases = np.radians(np.linspace(-170, 170, 35))
    np.testing.assert_allclose(dpoa.estimate(phases, 0.0, 0.0, 0.0, IDEAL), phases, atol=1e-12)


def test_gain_mismatch_bias_by_hand():
    # dK = 0.001 at 45 deg: atan(1.001) - pi/4 = 4.99750e-4 rad = 0.028634 deg; none at 0 and 90.
    e = dpoa.EstimatorErrors(delta_k=0.001)
    assert dpoa.systematic_error(math.radians(45.0), e) == pytest.approx(4.99750e-4, rel=1e-5)
    assert dpoa.systematic_error(0.0, e) == pytest.approx(0.0, abs=1e-15)
    assert dpoa.systematic_error(math.pi / 2, e) == pytest.approx(0.0, abs=1e-12)


def test_offsets_common_part_is_calibrated_quadrature_part_is_not():
    # phi4_I = phi4_Q = 0.1 deg: a pure common offset, removed by calibration -> no error.
    both = dpoa.EstimatorErrors(offset_i_rad=math.radians(0.1), offset_q_rad=math.radians(0.1))
    assert np.abs(dpoa.systematic_error(np.radians([0, 30, 80]), both)).max() < 1e-12
    raw = dpoa.EstimatorErrors(offset_i_rad=math.radians(0.1), offset_q_rad=math.radians(0.1),
                               calibrated=False)
    np.testing.assert_allclose(dpoa.systematic_error(np.radians([0, 30, 80]), raw),
                               math.radians(0.1), rtol=1e-9)
    # phi4_I = 0.1, phi4_Q = 0: calibration removes 0.05 deg, the rest is d cos(2 phi) with
    # d = 0.05 deg (first order): +0.05 deg at 0, 0 at 45, -0.05 deg at 90 (exact at 0 and 90;
    # at 45 deg the second-order residue is -2 d^2 = -2 (8.727e-4 rad)^2 = -8.73e-5 deg).
    quad = dpoa.EstimatorErrors(offset_i_rad=math.radians(0.1))
    np.testing.assert_allclose(np.degrees(dpoa.systematic_error(np.radians([0, 45, 90]), quad)),
                               [0.05, -8.73e-5, -0.05], atol=2e-6)


def test_monte_carlo_matches_small_noise_theory():
    # 65 dB, no hardware errors: sigma = 10^(-65/20) = 5.6234e-4 rad = 0.032220 deg at any phase.
    p = dpoa.precision(np.radians([0.0, 40.0, 80.0]), 65.0, IDEAL, n_samples=20000,
                       rng=np.random.default_rng(1))
    np.testing.assert_allclose(np.degrees(p.rms_rad), 0.032220, rtol=0.03)
    np.testing.assert_allclose(p.bias_rad, 0.0, atol=3 * 5.6234e-4 / math.sqrt(20000))
    # PLL at 40 dB (linear model: variance 1e-4 rad^2) dominates: sqrt(1e-4 + 3.16e-7) rad = 0.5739
    # deg.
    p = dpoa.precision([0.5], 65.0, IDEAL, snr_pll_db=40.0, n_samples=20000,
                       rng=np.random.default_rng(2))
    assert math.degrees(p.rms_rad[0]) == pytest.approx(0.5739, rel=0.03)


def test_paper_case_fig8_worst_over_0_80_deg():
    # 65 dB, dK = 0.1 %, offsets 0.1 deg calibrated, noiseless PLL: sqrt(0.032220^2 + 0.028634^2)
    # = 0.04311 deg (0.90 cm) at 45 deg, 0.03222 deg at 0 deg (see docs/irlps.md for the paper's
    # "about 0.048 deg").
    e = dpoa.EstimatorErrors.from_hardware(HardwareParams())
    p = dpoa.precision(np.radians([0.0, 45.0]), 65.0, e, n_samples=40000,
                       rng=np.random.default_rng(3))
    np.testing.assert_allclose(np.degrees(p.rms_rad), [0.03222, 0.04311], rtol=0.02)
    np.testing.assert_allclose(np.degrees(dpoa.analytic_rms_rad(np.radians([0.0, 45.0]), 65.0,
                                                                e)), [0.03222, 0.04311],
                               rtol=1e-3)


def test_precision_falls_10_db_per_decade():
    # sigma ~ 10^(-SNR/20): 45 -> 55 -> 65 dB divides it by sqrt(10) each time (Fig. 8a).
    p = [dpoa.precision([0.3], s, IDEAL, n_samples=20000, rng=np.random.default_rng(4))
         .rms_rad[0] for s in (45.0, 55.0, 65.0)]
    assert p[0] / p[1] == pytest.approx(math.sqrt(10), rel=0.04)
    assert p[1] / p[2] == pytest.approx(math.sqrt(10), rel=0.04)


def test_batch_shares_the_pll_noise_between_pairs():
    # Two pairs per epoch, channels at 70 dB (var 1e-7), PLL at 60 dB (var 1e-6): each pair's
    # variance 1.1e-6 rad^2, their covariance the PLL's 1e-6 rad^2 (correlation 0.909).
    m = 20000
    est = dpoa.simulate_batch(np.full((m, 2), 0.2), np.full((m, 2), 70.0), np.full(m, 60.0),
                              IDEAL, np.random.default_rng(5))
    cov = np.cov((est - 0.2).T)
    assert cov[0, 0] == pytest.approx(1.1e-6, rel=0.05)
    assert cov[1, 1] == pytest.approx(1.1e-6, rel=0.05)
    assert cov[0, 1] == pytest.approx(1.0e-6, rel=0.05)


def test_simulate_shapes_and_reproducible():
    a = dpoa.simulate(np.zeros((3, 2)), 60.0, 7, IDEAL, rng=np.random.default_rng(9))
    b = dpoa.simulate(np.zeros((3, 2)), 60.0, 7, IDEAL, rng=np.random.default_rng(9))
    assert a.shape == (3, 2, 7)
    np.testing.assert_array_equal(a, b)
    assert dpoa.pll_phase_std_rad(None) == 0.0
    assert dpoa.pll_phase_std_rad(40.0) == pytest.approx(0.01)
