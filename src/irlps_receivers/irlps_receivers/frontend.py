"""Transimpedance stage, its noise, and the effective SNR after the demodulation chain.

Eq. (3)-(4): the i-v converter with a finite open-loop gain A_o(jw) = A_vo / (1 + jw/w_cH):

    A_F = R_F / (1 + A_o),  C_e = C_T + C_F (1 + A_o),  C_T = C_inAO + C_D,
    Z(jw) = A_o A_F / (1 + jw A_F C_e)

Eq. (6): the one-sided output noise PSD N_0,f [V^2/Hz] (op-amp voltage and current noise, R_F
thermal noise, photodiode shot noise). The noise of R_ni || C_ni, which the paper's eq. (6) leaves
out, is added to the op-amp voltage noise (it is ~1e-21 V^2/Hz at 4 MHz: negligible, but real).

Eq. (9)-(12): SNR_eff = (pi^2/16) K3^2 / N with K3 = I_p0 K01 K_Z K02 K03 (eq. 18) the stage-III
amplitude and N = K_N3^2 BW_N sum_n eta_n / (2n+1)^2 (eq. 10) the noise after F4, eta_n = N_0,f at
f0 + 2 n f_L. The paper gives neither K_N3 nor BW_N as numbers; both are hardware keys. By
default the two mixings fold the noise of both sides of every mixing product onto the same
output frequency, hence K_N3 = sqrt(2) K01 K02 K03 (``noise_folding_factor``). With this, the
normalised noise of eq. (14) has variance 10^(-SNR_eff/10) on each branch and the phase noise of
one channel is sigma^2 = 1/SNR_eff [rad^2] (for a flat eta: SNR_eff = A^2 / (4 eta BW_N),
A = I_p0 |Z|). BW_N (``noise_bandwidth_hz``) defaults to the noise bandwidth of the first-order
F4: (pi/2) f_3dB (50.3 Hz at 32 Hz; its two-sided value pi f_3dB = 100 Hz is the "100 Hz" of the
paper's conclusion). K01 is the table's K01 K_Z
divided by |Z(f0)| of eq. (4); it multiplies signal and noise alike and cancels in SNR_eff.
K04 (F4's dc gain) is taken as 1: with it the estimator noise of eq. (14) matches eq. (11).

PLL (main receiver): the linear PLL model of Proakis & Salehi gives a phase-noise variance
1/SNR_PLL with SNR_PLL = carrier power / noise power in the loop noise bandwidth; only the part
inside F4 reaches the DPOA, so the bandwidth used is min(B_L, BW_N):
SNR_PLL = (A^2/2) / (eta(f0) min(B_L, BW_N)). (Fig. 8 takes SNR_PLL as an input; with the
hardware key ``pll_input_bandwidth_hz`` that input is read as the SNR at the PLL input and narrowed
to the loop, ``HardwareParams.pll_loop_snr_db``.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .hardware import BOLTZMANN_J_PER_K, ELECTRON_CHARGE_C, HardwareParams


def open_loop_gain(hw: HardwareParams, f_hz):
    """A_o(jw) of eq. (3) (complex)."""
    return hw.opamp_open_loop_gain / (1.0 + 1j * np.asarray(f_hz, dtype=float)
                                      / hw.opamp_open_loop_pole_hz)


def transimpedance(hw: HardwareParams, f_hz):
    """Z(jw) of eq. (3)-(4) [V/A, complex] (magnitude = i-v gain at f)."""
    w = 2.0 * math.pi * np.asarray(f_hz, dtype=float)
    a_o = open_loop_gain(hw, f_hz)
    c_t = (hw.opamp_input_capacitance_pf + hw.detector_capacitance_pf) * 1e-12  # eq. (3)
    c_f = hw.feedback_capacitance_pf * 1e-12
    a_f = hw.feedback_resistance_ohm / (1.0 + a_o)                                # eq. (3)
    c_e = c_t + c_f * (1.0 + a_o)                                                 # eq. (3)
    return a_o * a_f / (1.0 + 1j * w * a_f * c_e)                                 # eq. (4)


def _noise_parts(hw: HardwareParams, f_hz):
    """(PSD without shot noise [V^2/Hz], PSD per ampere of dc photocurrent [V^2/Hz/A]) at f."""
    f = np.asarray(f_hz, dtype=float)
    w = 2.0 * math.pi * f
    r_f = hw.feedback_resistance_ohm
    c_f = hw.feedback_capacitance_pf * 1e-12
    c_t = (hw.opamp_input_capacitance_pf + hw.detector_capacitance_pf) * 1e-12
    kt4 = 4.0 * BOLTZMANN_J_PER_K * hw.temperature_k
    # Thermal noise of R_ni || C_ni at the non-inverting input: 4kT Re(Z_ni).
    r_ni, c_ni = hw.noninverting_resistance_ohm, hw.noninverting_capacitance_nf * 1e-9
    re_z_ni = r_ni / (1.0 + (w * r_ni * c_ni) ** 2)
    e_n2 = hw.opamp_voltage_noise_v_per_sqrt_hz ** 2 + kt4 * re_z_ni
    feedback = 1.0 + (w * c_f * r_f) ** 2
    voltage_gain2 = (1.0 + (w * r_f * (c_f + c_t)) ** 2) / feedback                # eq. (6)
    current_gain2 = r_f ** 2 / feedback                                             # eq. (6)
    base = e_n2 * voltage_gain2 + (kt4 / r_f + hw.opamp_current_noise_a_per_sqrt_hz ** 2) \
        * current_gain2
    per_amp = 2.0 * ELECTRON_CHARGE_C * current_gain2   # I_DN^2 = 2 q I_dc (shot noise)
    return base, per_amp


def output_noise_psd(hw: HardwareParams, f_hz, dc_photocurrent_a=0.0):
    """N_0,f of eq. (6): one-sided RTO noise PSD of the i-v converter [V^2/Hz].

    ``dc_photocurrent_a`` is the signal's mean photocurrent; dark current and background are added.
    """
    base, per_amp = _noise_parts(hw, f_hz)
    i_dc = np.asarray(dc_photocurrent_a, dtype=float) + hw.detector_dark_current_a \
        + hw.background_photocurrent_a
    return base + per_amp * i_dc


def f4_noise_bandwidth_hz(hw: HardwareParams) -> float:
    """Equivalent noise bandwidth of the first-order F4: (pi/2) f_3dB [Hz, one-sided]."""
    return 0.5 * math.pi * hw.f4_cutoff_hz


def tracking_error_m(speed_m_per_s, f4_cutoff_hz):
    """Steady-state lag of the first-order F4 for a ramp input (Section V-B) [m].

    A range difference changes at up to 2 v (each of the two ranges at up to v); a first-order
    filter lags a ramp by rate / (2 pi f_3dB): 1 m/s at 32 Hz -> 9.9 mm ~ 1 cm.
    """
    return 2.0 * np.asarray(speed_m_per_s, dtype=float) / (2.0 * math.pi * f4_cutoff_hz)


def f4_cutoff_for_speed(speed_m_per_s: float, max_error_m: float) -> float:
    """Narrowest F4 (3 dB, Hz) keeping the movement lag below ``max_error_m`` (Section V-B)."""
    return 2.0 * speed_m_per_s / (2.0 * math.pi * max_error_m)


def speed_snr_penalty_db(speed_factor):
    """SNR_eff lost when F4 is widened K_v times for a K_v times faster robot: 10 log10(K_v)."""
    return 10.0 * np.log10(np.asarray(speed_factor, dtype=float))


class F4Lag:
    """The first-order F4 applied to a time series of ranges (Section V-B: a moving robot).

    F4 filters the I and Q dc outputs; for a slowly varying DPOA this lags the phase itself, and
    since the filter is linear, lagging each receiver's range and differencing afterwards is the
    same as lagging every pair (so a change of main receiver needs no reset). The input is taken
    as linear between samples (the robot moves continuously), for which this update is exact:

        y_k+1 = e y_k + (1 - e) x_k + (1 - tau (1 - e) / dt) (x_k+1 - x_k),  e = exp(-dt / tau)

    with tau = 1 / (2 pi f_3dB); a ramp of slope r ends up trailing by r tau at any sample rate.
    """

    def __init__(self, cutoff_hz: float) -> None:
        if not cutoff_hz > 0:
            raise ValueError(f'cutoff_hz: must be > 0, got {cutoff_hz!r}')
        self.tau_s = 1.0 / (2.0 * math.pi * float(cutoff_hz))
        self._t: float | None = None
        self._x: np.ndarray | None = None
        self._y: np.ndarray | None = None

    def update(self, t: float, x: np.ndarray) -> np.ndarray:
        """Feed the input ``x`` at time ``t`` [s]; returns the filter output. A first sample, a
        non-increasing time or a change of shape restarts the filter on ``x``."""
        x = np.asarray(x, dtype=float)
        if self._y is None or self._t is None or t <= self._t or self._y.shape != x.shape:
            self._y = x.copy()
        else:
            dt = t - self._t
            e = math.exp(-dt / self.tau_s)
            self._y = e * self._y + (1.0 - e) * self._x \
                + (1.0 - self.tau_s * (1.0 - e) / dt) * (x - self._x)
        self._t = float(t)
        self._x = x.copy()
        return self._y.copy()


@dataclass(frozen=True)
class FrontEnd:
    """The noise budget of one receiver channel, precomputed from the hardware set.

    The sums of eq. (10) are split into a part independent of the photocurrent and a shot-noise
    part proportional to the dc photocurrent, so SNR_eff of many receivers at many positions is one
    vectorised expression.
    """

    hw: HardwareParams
    kz_ohm: float             # |Z(j 2 pi f0)| of eq. (19)
    k01: float                # amplifier gain: (K01 K_Z) / |Z(f0)|
    bw_n_hz: float            # BW_N of eq. (10) (hardware effective_noise_bandwidth_hz)
    noise_sum_base: float     # sum_n eta_n/(2n+1)^2 without shot noise [V^2/Hz]
    noise_sum_per_amp: float  # shot-noise part of that sum per ampere of dc photocurrent
    eta0_base: float          # N_0,f at f0 (PLL)
    eta0_per_amp: float

    @classmethod
    def from_hardware(cls, hw: HardwareParams) -> 'FrontEnd':
        f0, f_l = hw.modulation_frequency_hz, hw.intermediate_frequency_hz
        n = np.arange(hw.demodulation_harmonics)
        base, per_amp = _noise_parts(hw, f0 + 2.0 * n * f_l)      # eta_n at f0 + 2 n f_L (eq. 10)
        w = 1.0 / (2.0 * n + 1.0) ** 2
        b0, p0 = _noise_parts(hw, f0)
        kz = float(abs(transimpedance(hw, f0)))                    # eq. (19)
        return cls(hw, kz, hw.transimpedance_gain_v_per_a / kz, hw.effective_noise_bandwidth_hz,
                   float(np.sum(base * w)), float(np.sum(per_amp * w)), float(b0), float(p0))

    def _dc(self, i_rms):
        return _values(i_rms) + self.hw.detector_dark_current_a \
            + self.hw.background_photocurrent_a

    @property
    def noise_gain_kn3(self) -> float:
        """K_N3 = noise_folding_factor x K01 K02 K03 (sqrt(2): noise folded from both sides of
        each mixing product)."""
        return self.hw.noise_folding_factor * self.k01 * self.hw.stage2_gain * self.hw.stage3_gain

    def k3(self, i_rms):
        """Stage-III amplitude K3 = I_p0 K01 K_Z K02 K03 of eq. (18), I_p0 = sqrt(2) I_0 [V]."""
        hw = self.hw
        return math.sqrt(2.0) * _values(i_rms) * hw.transimpedance_gain_v_per_a \
            * hw.stage2_gain * hw.stage3_gain

    def noise_power(self, i_rms):
        """N of eq. (10): noise power after F4 (K04 = 1) [V^2], at the photocurrent ``i_rms``."""
        total = self.noise_sum_base + self.noise_sum_per_amp * self._dc(i_rms)
        return self.noise_gain_kn3 ** 2 * self.bw_n_hz * total

    def snr_eff(self, i_rms):
        """Linear SNR_eff of eq. (9): (pi^2/16) K3^2 / N (0 where the photocurrent is 0)."""
        return (math.pi ** 2 / 16.0) * self.k3(i_rms) ** 2 / self.noise_power(i_rms)

    def snr_eff_db(self, i_rms):
        """SNR_eff [dB] of eq. (9)-(12) for rms photocurrent(s) ``i_rms`` [A] (-inf at 0 A)."""
        with np.errstate(divide='ignore'):
            return 10.0 * np.log10(self.snr_eff(i_rms))

    def snr_pll(self, i_rms):
        """Linear loop SNR of the PLL tracking a main receiver with photocurrent ``i_rms``."""
        hw = self.hw
        amp = math.sqrt(2.0) * _values(i_rms) * self.kz_ohm   # at the i-v output
        eta0 = self.eta0_base + self.eta0_per_amp * self._dc(i_rms)
        return 0.5 * amp ** 2 / (eta0 * hw.pll_phase_bandwidth_hz)

    def snr_pll_db(self, i_rms):
        with np.errstate(divide='ignore'):
            return 10.0 * np.log10(self.snr_pll(i_rms))

    def photocurrent_for_snr(self, snr_db: float) -> float:
        """The rms photocurrent [A] whose SNR_eff is ``snr_db`` (inverse of eq. 9, exact with the
        shot noise: a quadratic in I)."""
        snr = 10.0 ** (snr_db / 10.0)
        hw = self.hw
        # SNR = c I^2 / (s0 + s1 (I + d))  with  c = (pi^2/16) (K3/I)^2 / (K_N3^2 BW_N)
        c = (math.pi ** 2 / 16.0) * (self.k3(1.0) ** 2) / (self.noise_gain_kn3 ** 2
                                                           * self.bw_n_hz)
        a = c / snr
        s1 = self.noise_sum_per_amp
        s0 = self.noise_sum_base + s1 * (hw.detector_dark_current_a
                                         + hw.background_photocurrent_a)
        return float((s1 + math.sqrt(s1 * s1 + 4.0 * a * s0)) / (2.0 * a))


def _values(i_rms):
    """A float stays a float (ReceiverCell's one-emitter path), anything else is an array."""
    return i_rms if type(i_rms) is float else np.asarray(i_rms, dtype=float)
