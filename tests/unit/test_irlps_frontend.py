"""Eq. (3)-(6) transimpedance signal and noise, eq. (9)-(12) SNR_eff, the F4 trade-offs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlps_receivers.frontend import (F4Lag, FrontEnd, f4_cutoff_for_speed, f4_noise_bandwidth_hz,
                                      open_loop_gain, output_noise_psd, speed_snr_penalty_db,
                                      tracking_error_m, transimpedance)
from irlps_receivers.hardware import HardwareParams

KB, Q, T = 1.380649e-23, 1.602176634e-19, 300.0


def test_transimpedance_ideal_limit_and_dc():
    # A_vo -> infinity: Z = R_F / (1 + jw R_F C_F); at 4 MHz w R_F C_F = 0.838685:
    # |Z| = 7100 / sqrt(1 + 0.703392) = 5440.04 ohm.
    ideal = HardwareParams(opamp_open_loop_gain=1e9)
    assert abs(transimpedance(ideal, 4e6)) == pytest.approx(5440.04, rel=1e-6)
    # dc with the finite gain: A_vo R_F / (1 + A_vo) = 1000 * 7100 / 1001 = 7092.907 ohm.
    assert abs(transimpedance(HardwareParams(), 0.0)) == pytest.approx(7092.907, rel=1e-6)
    assert abs(open_loop_gain(HardwareParams(), 2.4e5)) == pytest.approx(1000 / math.sqrt(2))


def test_transimpedance_equals_nodal_analysis():
    # Independent textbook form: node equation at the inverting input,
    # i_D = V_-(jw C_T) + (V_- - V_o)/Z_F with V_o = -A V_-  =>  |Z| = |A / (jw C_T + (1 + A)/Z_F)|.
    hw = HardwareParams()
    f = np.array([1e3, 1e5, 1e6, 4e6, 2e7])
    w = 2 * np.pi * f
    a = 1000.0 / (1 + 1j * f / 2.4e5)
    z_f = 7100.0 / (1 + 1j * w * 7100.0 * 4.7e-12)
    expected = np.abs(a / (1j * w * 17.2e-12 + (1 + a) / z_f))
    np.testing.assert_allclose(np.abs(transimpedance(hw, f)), expected, rtol=1e-12)
    # Table I value at f0: |Z(4 MHz)| = 5588.36 ohm (the loop gain is only |A_o| = 60 there).
    assert abs(transimpedance(hw, 4e6)) == pytest.approx(5588.356, rel=1e-6)


def test_output_noise_psd_eq6_at_f0():
    # At 4 MHz: voltage-noise gain (1 + (w R_F (C_F + C_T))^2) / (1 + (w C_F R_F)^2) = 9.55252,
    # current gain R_F^2 / (1 + (w C_F R_F)^2) = 2.95940e7 ohm^2.
    # (6e-9)^2 * 9.55252 = 3.43891e-16; (4kT/R_F + (1.3e-15)^2) * 2.95940e7 = 6.9041e-17;
    # R_ni || C_ni: 4kT * 8200/(1 + (w 8200 1e-9)^2) * 9.55252 = 3.06e-20;
    # dark-current shot noise 2 q 1e-9 * 2.9594e7 = 9.48e-21. Total 4.12988e-16 V^2/Hz.
    hw = HardwareParams()
    assert output_noise_psd(hw, 4e6) == pytest.approx(4.12988e-16, rel=1e-5)
    # 10 uA of photocurrent adds 2 q 1e-5 * 2.9594e7 = 9.4830e-17 V^2/Hz of shot noise.
    assert output_noise_psd(hw, 4e6, 1e-5) - output_noise_psd(hw, 4e6) == \
        pytest.approx(2 * Q * 1e-5 * 2.959404e7, rel=1e-5)
    # dc: V_n^2 + 4kT R_ni + 4kT R_F + I_n^2 R_F^2 (+ dark shot) = 2.89503e-16 V^2/Hz.
    assert output_noise_psd(hw, 0.0) == pytest.approx(
        36e-18 + 4 * KB * T * 8200 + 4 * KB * T * 7100 + (1.3e-15 * 7100) ** 2
        + 2 * Q * 1e-9 * 7100 ** 2, rel=1e-9)


def test_snr_eff_single_harmonic_by_hand():
    # With one harmonic the sum of eq. (10) is eta(f0) = 4.12988e-16 V^2/Hz, BW_N = pi/2 * 32 =
    # 50.2655 Hz. SNR = (pi^2/16) K3^2 / N = (pi^2/16) I^2 |Z|^2 / (BW_N eta) for I = 100 nA rms:
    # 0.616850 * 1e-14 * 5588.356^2 / (50.2655 * 4.12988e-16) = 9.2659e6 -> 69.669 dB.
    fe = FrontEnd.from_hardware(HardwareParams(demodulation_harmonics=1))
    assert f4_noise_bandwidth_hz(HardwareParams()) == pytest.approx(50.26548)
    assert fe.snr_eff_db(1e-7) == pytest.approx(69.6654, abs=1e-3)
    # The chain gains cancel: K01 = 852e3 / 5588.36 = 152.46, K_N3 = sqrt(2) K01 K02 K03.
    assert fe.k01 == pytest.approx(152.4599, rel=1e-5)
    assert fe.noise_gain_kn3 == pytest.approx(math.sqrt(2) * 152.4599 * 0.97 * 0.98, rel=1e-5)
    assert fe.k3(1e-7) == pytest.approx(math.sqrt(2) * 1e-7 * 852e3 * 0.97 * 0.98)


def test_snr_eff_harmonics_add_pi2_over_8_of_noise():
    # The square-wave harmonics fold noise weighted 1/(2n+1)^2: for a nearly flat eta the noise
    # grows by sum 1/(2n+1)^2 = pi^2/8, i.e. 0.912 dB (0.908 dB with the real eta(f)).
    one = FrontEnd.from_hardware(HardwareParams(demodulation_harmonics=1)).snr_eff_db(1e-7)
    many = FrontEnd.from_hardware(HardwareParams()).snr_eff_db(1e-7)
    assert one - many == pytest.approx(10 * math.log10(math.pi ** 2 / 8), abs=0.01)


def test_snr_scales_with_photocurrent_and_f4_bandwidth():
    fe = FrontEnd.from_hardware(HardwareParams())
    # Doubling the photocurrent: +20 log10(2) = 6.0206 dB, less the rise of its own shot noise
    # (2 q I: 1e-7 A adds 0.23 % to the noise, 2e-7 A 0.46 %): 6.0206 - 0.0099 = 6.0107 dB.
    assert fe.snr_eff_db(2e-7) - fe.snr_eff_db(1e-7) == pytest.approx(6.0107, abs=2e-4)
    # K_v = 2 times faster robot -> F4 twice as wide -> 10 log10(2) = 3.0103 dB less (Section V-B).
    wide = FrontEnd.from_hardware(HardwareParams(f4_cutoff_hz=64.0))
    assert fe.snr_eff_db(1e-7) - wide.snr_eff_db(1e-7) == pytest.approx(3.0103, abs=1e-4)
    assert speed_snr_penalty_db(2.0) == pytest.approx(3.0103, abs=1e-4)
    assert np.isneginf(fe.snr_eff_db(0.0))


def test_f4_movement_lag():
    # 1 m/s: a range difference changes at up to 2 m/s; lag of a first-order 32 Hz filter:
    # 2 / (2 pi 32) = 9.947 mm (the paper's 1 cm at 1 m/s).
    assert tracking_error_m(1.0, 32.0) == pytest.approx(9.9472e-3, rel=1e-4)
    assert f4_cutoff_for_speed(1.0, 0.01) == pytest.approx(31.831, rel=1e-4)


def test_photocurrent_for_snr_inverts_eq9_with_shot_noise():
    for hw in (HardwareParams(), HardwareParams(background_photocurrent_a=2e-5)):
        fe = FrontEnd.from_hardware(hw)
        for snr in (45.0, 65.0, 80.0):
            assert fe.snr_eff_db(fe.photocurrent_for_snr(snr)) == pytest.approx(snr, abs=1e-9)
    # Ambient light (20 uA dc) adds shot noise: more photocurrent is needed for 65 dB.
    assert FrontEnd.from_hardware(HardwareParams(background_photocurrent_a=2e-5)) \
        .photocurrent_for_snr(65.0) > FrontEnd.from_hardware(HardwareParams()) \
        .photocurrent_for_snr(65.0)


def test_snr_pll():
    # One harmonic: SNR_PLL / SNR_eff = [I^2 Z^2/(eta BW)] / [(pi^2/16) I^2 Z^2/(BW eta)] = 16/pi^2
    # = 2.098 dB; with 64 harmonics the channel's extra folded noise makes it ~3.0 dB.
    one = FrontEnd.from_hardware(HardwareParams(demodulation_harmonics=1))
    assert one.snr_pll_db(1e-7) - one.snr_eff_db(1e-7) == pytest.approx(2.0982, abs=1e-4)
    fe = FrontEnd.from_hardware(HardwareParams())
    assert fe.snr_pll_db(1e-7) - fe.snr_eff_db(1e-7) == pytest.approx(3.006, abs=0.01)
    # A loop narrower than F4's 50.27 Hz noise bandwidth cleans the reference further:
    # B_L = 10 Hz -> + 10 log10(50.27/10) = 7.013 dB.
    narrow = FrontEnd.from_hardware(HardwareParams(pll_loop_noise_bandwidth_hz=10.0))
    assert narrow.snr_pll_db(1e-7) - fe.snr_pll_db(1e-7) == pytest.approx(7.0127, abs=1e-3)


def test_noise_bandwidth_and_folding_keys_scale_the_noise_of_eq10():
    """N = K_N3^2 BW_N sum(...): BW_N = 100 Hz costs 10 log10(100/50.27) = 2.987 dB of SNR_eff,
    K_N3 = 1 x K01 K02 K03 (no folding) gains 10 log10(2) = 3.010 dB; the PLL loop SNR follows
    BW_N (min(B_L, BW_N)) but not the folding (it tracks the carrier before the mixers)."""
    fe = FrontEnd.from_hardware(HardwareParams())
    wide = FrontEnd.from_hardware(HardwareParams(noise_bandwidth_hz=100.0))
    single = FrontEnd.from_hardware(HardwareParams(noise_folding_factor=1.0))
    assert fe.snr_eff_db(1e-7) - wide.snr_eff_db(1e-7) == pytest.approx(2.9868, abs=1e-3)
    assert single.snr_eff_db(1e-7) - fe.snr_eff_db(1e-7) == pytest.approx(3.0103, abs=1e-3)
    assert fe.snr_pll_db(1e-7) - wide.snr_pll_db(1e-7) == pytest.approx(2.9868, abs=1e-3)
    assert single.snr_pll_db(1e-7) == pytest.approx(fe.snr_pll_db(1e-7), abs=1e-9)
    # The threshold photocurrent of a given SNR moves by the same factor (eq. 17, 20 inverted).
    assert single.photocurrent_for_snr(65.0) < fe.photocurrent_for_snr(65.0)


def test_f4_lag_on_a_ramp_reaches_the_steady_state_lag():
    # Ramp x = 2 v t with v = 1 m/s through a 32 Hz first-order filter: after >> tau = 4.97 ms the
    # output trails by rate * tau = 2 / (2 pi 32) = 9.947 mm, at any sample period.
    for dt in (0.001, 0.02, 0.1):
        lag = F4Lag(32.0)
        t = np.arange(0.0, 1.0 + dt / 2, dt)
        y = [lag.update(ti, np.array([2.0 * ti, 1.0])) for ti in t]
        assert 2.0 * t[-1] - y[-1][0] == pytest.approx(tracking_error_m(1.0, 32.0), rel=1e-6)
        assert y[-1][1] == pytest.approx(1.0)          # a constant input passes unchanged
    # An input rising linearly from 0 to 1 in 10 ms: the filter's exact response to that ramp,
    # 1 - tau (1 - exp(-dt/tau)) / dt with tau = 4.974 ms (= 0.5692).
    lag = F4Lag(32.0)
    lag.update(0.0, np.array([0.0]))
    assert lag.update(0.01, np.array([1.0]))[0] == pytest.approx(0.56924, rel=1e-5)
    assert lag.update(0.005, np.array([5.0]))[0] == 5.0   # time going back restarts the filter
    with pytest.raises(ValueError, match='cutoff_hz'):
        F4Lag(0.0)
