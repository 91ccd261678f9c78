"""Eq. (17)-(22): threshold, threshold photocurrent, CI maps, and the qualitative results of
Section VII (larger area, shorter lens, higher threshold)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlps_receivers.cell import ReceiverCell, square_cell
from irlps_receivers.coverage import coverage_map, snr_threshold_for_precision, threshold
from irlps_receivers.frontend import FrontEnd
from irlps_receivers.hardware import HardwareParams

HW = HardwareParams()
NOMINAL_LENS = dict(lens_focal_length_mm=30.0, lens_detector_distance_mm=20.0)   # Fig. 12 text


def _map(hw, side=2.5, grid=0.02, **kw):
    return coverage_map(hw, square_cell((0.0, 0.0), side, 3.0), emitter_height_m=0.5,
                        grid_m=grid, **kw)


def test_threshold_from_wanted_precision():
    # 1 cm = 8.38338e-4 rad; worst gain-mismatch bias over 0..80 deg (at 45 deg) 4.99750e-4 rad:
    # 1/SNR = 8.38338e-4^2 - 4.99750e-4^2 = 4.5306e-7 -> 63.438 dB (the paper reads 65 dB off
    # its 45/55/65 dB curves).
    assert snr_threshold_for_precision(HW, 0.01) == pytest.approx(63.4384, abs=1e-3)
    # Without hardware errors: 1/SNR = 8.38338e-4^2 -> 61.532 dB.
    ideal = HW.replace(gain_mismatch_delta_k=0.0)
    assert snr_threshold_for_precision(ideal, 0.01) == pytest.approx(61.532, abs=1e-3)
    # A 40 dB PLL (0.573 deg of phase noise) alone exceeds 0.048 deg: refused, naming the input.
    with pytest.raises(ValueError, match='wanted_range_std_m'):
        snr_threshold_for_precision(HW, 0.01, snr_pll_db=40.0)
    # Read as the PLL input SNR over 100 kHz it is 72.99 dB in the loop (1/SNR 5.03e-8):
    # 1/SNR = 4.5306e-7 - 5.0266e-8 = 4.0279e-7 -> 63.949 dB.
    wide = HW.replace(pll_input_bandwidth_hz=1e5)
    assert snr_threshold_for_precision(wide, 0.01, snr_pll_db=40.0) == \
        pytest.approx(63.949, abs=1e-3)
    with pytest.raises(ValueError, match='wanted_range_std_m'):
        snr_threshold_for_precision(HW, -0.01)


def test_threshold_photocurrent_eq17_eq20():
    # 65 dB: I_0_TH = sqrt(10^6.5 BW_N sum (16/pi^2)) / |Z| = sqrt(3.1623e6 * 50.2655 *
    # 5.0897e-16 * 1.62114) / 5588.36 = 64.81 nA rms (64.85 nA with its own shot noise).
    th = threshold(HW, 65.0)
    assert th.photocurrent_a == pytest.approx(64.85e-9, rel=1e-3)
    fe = FrontEnd.from_hardware(HW)
    assert fe.snr_eff_db(th.photocurrent_a) == pytest.approx(65.0, abs=1e-9)
    # eq. (17): K3_TH = (4/pi) sqrt(N 10^(SNR/10)); eq. (20): I_0_TH = K3_TH / (sqrt 2 K_Z K02 K03)
    assert th.k3_v == pytest.approx(4 / math.pi * math.sqrt(th.noise_power_v2 * 10 ** 6.5))
    assert th.k3_v == pytest.approx(math.sqrt(2) * th.photocurrent_a * 852e3 * 0.97 * 0.98)
    assert threshold(HW).snr_db == 65.0                       # default: the hardware file's


def test_single_receiver_coverage_is_a_disc_signal_limited():
    # Overhead current 224.40 nA; threshold 64.85 nA: cos^4(theta) = 0.28900 -> theta = 42.84 deg
    # (inside FOV* = 43.55 deg) -> r = 2.5 tan(42.84 deg) = 2.3186 m, area pi r^2 = 16.889 m^2.
    m = coverage_map(HW, [[0.0, 0.0, 3.0]], emitter_height_m=0.5, grid_m=0.01,
                     region=(-3, 3, -3, 3))
    assert m.area_by_ci_m2()[1] == pytest.approx(16.889, rel=2e-3)


def test_single_receiver_coverage_is_a_disc_fov_limited():
    # f' 30 / s' 20: FOV*/2 = 31.505 deg limits first: r = 2.5 tan(31.505 deg) = 1.5323 m,
    # area 7.376 m^2.
    m = coverage_map(HW.replace(**NOMINAL_LENS), [[0.0, 0.0, 3.0]], emitter_height_m=0.5,
                     grid_m=0.01, region=(-3, 3, -3, 3))
    assert m.area_by_ci_m2()[1] == pytest.approx(7.376, rel=2e-3)


def test_larger_sensitive_area_enlarges_coverage():
    """Fig. 12(b): A_s = 9 mm^2 instead of 5.1 on the 2.5 m cell (nominal 30/20 lens)."""
    base = HW.replace(**NOMINAL_LENS)
    small = _map(base)
    big = _map(base.replace(detector_area_mm2=9.0))
    # More current everywhere and a wider FOV* (larger L): every subcell keeps or gains CI.
    assert np.all(big.ci >= small.ci)
    assert big.area_at_least_m2(3) > small.area_at_least_m2(3)
    assert big.area_at_least_m2(2) > small.area_at_least_m2(2)   # (CI >= 1 is the whole cell)
    # Even if the junction capacitance grows with the area (15 pF * 9/5.1 = 26.5 pF: more noise,
    # eq. 6), the net effect still enlarges the CI >= 3 area.
    scaled = _map(base.replace(detector_area_mm2=9.0, detector_capacitance_pf=15.0 * 9 / 5.1))
    assert scaled.area_at_least_m2(3) > small.area_at_least_m2(3)


def test_shorter_lens_arrangement_enlarges_coverage():
    """Fig. 12(c): f' 25 mm / s' 15 mm gives larger areas than the nominal 30 / 20 mm."""
    nominal = _map(HW.replace(**NOMINAL_LENS))
    short = _map(HW)                                      # Table I: 25 / 15
    for k in (2, 3):
        assert short.area_at_least_m2(k) > nominal.area_at_least_m2(k)
    assert short.area_at_least_m2(4) > 0.0 == nominal.area_at_least_m2(4)


def test_higher_threshold_shrinks_coverage():
    low = _map(HW, threshold_db=65.0)
    high = _map(HW, threshold_db=70.0)
    assert np.all(high.ci <= low.ci)
    assert high.area_at_least_m2(3) < low.area_at_least_m2(3)


def test_ci_grid_matches_the_cell_model_and_main_is_best_signal():
    receivers = square_cell((1.5, 1.0), 3.0, 3.0)
    m = coverage_map(HW, receivers, emitter_height_m=0.5, grid_m=0.1)
    assert m.shape == (30, 30) and m.origin_xy == (0.0, -0.5)
    xs, ys = m.centres()
    gx, gy = np.meshgrid(xs, ys)
    state = ReceiverCell(HW, receivers).evaluate(
        np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.5)]))
    np.testing.assert_array_equal(m.ci.ravel(), state.coverage_index)     # eq. (21) two ways
    np.testing.assert_array_equal(m.main.ravel(), state.main_index)
    assert m.main[15, 15] == 4                            # the centre receiver RP5 near the centre
    assert sum(m.area_by_ci_m2().values()) == pytest.approx(9.0)


def test_table_one_cell_areas_and_wall_band():
    m = coverage_map(HW, square_cell((0, 0), 3.0, 3.0), emitter_height_m=0.5, grid_m=0.01,
                     wall_margin_m=0.7)
    # 300 x 300 subcells; the band keeps the inner 160 x 160: 9 - 2.56 = 6.44 m^2 excluded.
    assert m.excluded_area_m2() == pytest.approx(6.44)
    assert sum(m.area_by_ci_m2().values()) == pytest.approx(2.56)
    assert (m.ci[150, 150], m.main[150, 150]) == (5, 4)   # centre: all five above threshold


def test_three_metre_cell_at_one_centimetre():
    # Its speed (the issue's < 2 s) is a figure of bench/bench_irlps.py, not an assertion here.
    m = coverage_map(HW, square_cell((0, 0), 3.0, 3.0), emitter_height_m=0.5, grid_m=0.01)
    assert m.shape == (300, 300)
    assert (m.ci[150, 150], m.main[150, 150]) == (5, 4)


def test_bad_coverage_inputs_are_refused():
    r = square_cell((0, 0), 3.0, 3.0)
    with pytest.raises(ValueError, match='grid_m'):
        coverage_map(HW, r, emitter_height_m=0.5, grid_m=0.0)
    with pytest.raises(ValueError, match='emitter_height_m'):
        coverage_map(HW, r, emitter_height_m=3.0, grid_m=0.1)
    with pytest.raises(ValueError, match='region'):
        coverage_map(HW, r, emitter_height_m=0.5, grid_m=0.1, region=(1, 0, 0, 1))
