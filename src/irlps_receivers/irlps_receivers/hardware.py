"""The IR-LPS hardware parameter set (paper Table I), validated, with units in every key.

One frozen dataclass holds every number of the model chain: emitter, channel, detector, lens, the
transimpedance (i-v) stage, the demodulation chain and the DPOA estimator's hardware errors. The
defaults are Table I of the paper (Martín-Gorostiza et al., IEEE TIM 2010); the few values the
paper does not give are marked ``ASSUMPTION`` below and in ``config/irlps_hardware.yaml``.

Every impossible value is refused at construction (also through ``dataclasses.replace``) with a
``ConfigError`` naming the key: a negative area, a FOV of 180 degrees or more, a detector at or
beyond the focal plane (s' >= f'), an F4 wider than the intermediate frequency, ...
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import yaml

from interfaces_py.errors import ConfigError

SPEED_OF_LIGHT_M_PER_S = 299_792_458.0
BOLTZMANN_J_PER_K = 1.380649e-23
ELECTRON_CHARGE_C = 1.602176634e-19


@dataclass(frozen=True)
class HardwareParams:
    """All parameters of the IR-LPS model; SI units unless the key says otherwise."""

    # --- emitter (HIRL5012 IRED on the robot, pointing up) ---
    emitter_radiant_intensity_w_per_sr: float = 0.080   # P_emx: 80 mW/sr at I_DC = 100 mA
    emitter_lambertian_order: float = 1.0               # n of the generalized Lambertian pattern
    modulation_frequency_hz: float = 4.0e6              # f0 (VCXO, +-100 ppm)
    # --- detector (NT54-520L PIN, on the ceiling, pointing down) ---
    detector_responsivity_a_per_w: float = 0.55         # at 850 nm
    spectral_matching_factor: float = 1.0               # rho(lambda) = responsivity x this (eq. 1)
    detector_area_mm2: float = 5.1                      # A_s
    detector_side_mm: float | None = None               # L of the square detector; None = sqrt(A_s)
    detector_capacitance_pf: float = 15.0               # C_D
    detector_fov_half_angle_deg: float = 60.0           # FOV +-60 deg
    detector_dark_current_a: float = 1.0e-9             # ASSUMPTION (shot noise only; negligible)
    background_photocurrent_a: float = 0.0              # ambient light DC photocurrent (shot noise)
    # --- optical arrangement: detector out of focus behind a convergent lens (eq. 2) ---
    lens_enabled: bool = True
    lens_focal_length_mm: float = 25.0                  # f'
    lens_detector_distance_mm: float = 15.0             # s' (< f')
    lens_radius_mm: float = 30.0                        # R_l: ASSUMPTION, not in Table I
    # --- i-v converter: OPA655P transimpedance stage (eq. 3-6) ---
    opamp_voltage_noise_v_per_sqrt_hz: float = 6.0e-9   # e_nAO
    opamp_current_noise_a_per_sqrt_hz: float = 1.3e-15  # i_nAO
    opamp_open_loop_pole_hz: float = 2.4e5              # w_cH / 2 pi
    opamp_open_loop_gain: float = 1000.0                # A_vo: ASSUMPTION = 240 MHz GBW / 240 kHz
    opamp_input_capacitance_pf: float = 2.2             # C_inAO
    feedback_resistance_ohm: float = 7.1e3              # R_F
    feedback_capacitance_pf: float = 4.7                # C_F
    noninverting_resistance_ohm: float = 8.2e3          # R_ni
    noninverting_capacitance_nf: float = 1.0            # C_ni
    temperature_k: float = 300.0                        # ASSUMPTION (room temperature)
    # --- signal-treatment chain (stages II-V, eq. 7-13, 18) ---
    transimpedance_gain_v_per_a: float = 852.0e3        # K01 * K_Z (Table I)
    stage2_gain: float = 0.97                           # K02
    stage3_gain: float = 0.98                           # K03
    intermediate_frequency_hz: float = 8.0e3            # f_L = LO 32 kHz / 4
    demodulation_harmonics: int = 64                    # terms of the sums of eq. (8)-(10)
    f4_cutoff_hz: float = 32.0                          # first-order F4 (I and Q), 3 dB
    # BW_N of eq. (10) [Hz]; None = the one-sided noise bandwidth of the first-order F4,
    # (pi/2) f4_cutoff_hz = 50.3 Hz (the paper gives no number but the conclusion's "100 Hz").
    noise_bandwidth_hz: float | None = None
    # K_N3 of eq. (10) = this x K01 K02 K03: sqrt(2) when both mixings fold the noise of both
    # sides of each product onto the output (ASSUMPTION; the paper does not give K_N3), 1 = one.
    noise_folding_factor: float = math.sqrt(2.0)
    pll_loop_noise_bandwidth_hz: float = 1000.0         # ASSUMPTION; only matters below F4's BW_N
    # Fig. 8's SNR_PLL read as the SNR at the PLL input over this bandwidth [Hz]: the loop then
    # sees SNR_PLL + 10 log10(B_in / min(B_L, BW_N)). None = the literal model (SNR_PLL is the
    # loop SNR, phase variance 1/SNR_PLL).
    pll_input_bandwidth_hz: float | None = None
    # --- DPOA estimator hardware errors (eq. 14-15) ---
    gain_mismatch_delta_k: float = 0.001                # Delta K between I and Q branches
    phase_offset_i_deg: float = 0.1                     # phi_4^I
    phase_offset_q_deg: float = 0.1                     # phi_4^Q
    phase_offsets_calibrated: bool = True               # their common part removed by calibration
    # --- coverage (eq. 17-22) ---
    snr_threshold_db: float = 65.0                      # SNR_eff_TH (1 cm at 0.1 % Delta K)

    def __post_init__(self) -> None:
        _validate(self, 'HardwareParams')

    # ---- derived SI values ----
    @property
    def detector_area_m2(self) -> float:
        return self.detector_area_mm2 * 1e-6

    @property
    def detector_side_m(self) -> float:
        side = self.detector_side_mm if self.detector_side_mm is not None \
            else math.sqrt(self.detector_area_mm2)
        return side * 1e-3

    @property
    def responsivity_a_per_w(self) -> float:
        """rho(lambda) of eq. (1): responsivity times the spectral matching factor."""
        return self.detector_responsivity_a_per_w * self.spectral_matching_factor

    @property
    def wavelength_m(self) -> float:
        """Modulation wavelength c / f0 (75 m at 4 MHz)."""
        return SPEED_OF_LIGHT_M_PER_S / self.modulation_frequency_hz

    @property
    def metres_per_radian(self) -> float:
        """Range difference per radian of DPOA: c / (2 pi f0) (11.9 m/rad at 4 MHz)."""
        return SPEED_OF_LIGHT_M_PER_S / (2.0 * math.pi * self.modulation_frequency_hz)

    @property
    def effective_noise_bandwidth_hz(self) -> float:
        """BW_N of eq. (10) [Hz]: ``noise_bandwidth_hz``, or the one-sided noise bandwidth
        (pi/2) f_3dB of the first-order F4."""
        if self.noise_bandwidth_hz is not None:
            return self.noise_bandwidth_hz
        return 0.5 * math.pi * self.f4_cutoff_hz

    @property
    def pll_phase_bandwidth_hz(self) -> float:
        """Bandwidth of the PLL phase noise that reaches the DPOA: min(B_L, BW_N) [Hz]."""
        return min(self.pll_loop_noise_bandwidth_hz, self.effective_noise_bandwidth_hz)

    def pll_loop_snr_db(self, snr_pll_db: float | None) -> float | None:
        """The loop SNR [dB] that sets the PLL phase noise for a given Fig. 8 SNR_PLL: the value
        itself in the literal model (``pll_input_bandwidth_hz`` null), else the input SNR over
        B_in narrowed to the loop: SNR_PLL + 10 log10(B_in / min(B_L, BW_N)). None stays None
        (a noiseless reference)."""
        if snr_pll_db is None or self.pll_input_bandwidth_hz is None:
            return snr_pll_db
        return snr_pll_db + 10.0 * math.log10(self.pll_input_bandwidth_hz
                                              / self.pll_phase_bandwidth_hz)

    def replace(self, **changes: Any) -> 'HardwareParams':
        """A copy with some keys changed (validated like the original)."""
        unknown = sorted(set(changes) - set(KEYS))
        if unknown:
            raise ConfigError(f'HardwareParams: unknown key(s) {", ".join(unknown)}')
        return dataclasses.replace(self, **changes)


KEYS: tuple[str, ...] = tuple(f.name for f in fields(HardwareParams))
_BOOL_KEYS = {'lens_enabled', 'phase_offsets_calibrated'}
_INT_KEYS = {'demodulation_harmonics'}
_OPTIONAL_KEYS = {'detector_side_mm', 'noise_bandwidth_hz', 'pll_input_bandwidth_hz'}


def _check(where: str, key: str, ok: bool, rule: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f'{where}: {key}: {rule}, got {value!r}')


def _validate(p: HardwareParams, where: str) -> None:
    # Types first, so the range checks below compare numbers.
    for key in KEYS:
        v = getattr(p, key)
        if key in _OPTIONAL_KEYS and v is None:
            continue
        if key in _BOOL_KEYS:
            _check(where, key, isinstance(v, bool), 'must be true or false', v)
        elif key in _INT_KEYS:
            _check(where, key, isinstance(v, int) and not isinstance(v, bool),
                   'must be an integer', v)
        else:
            hint = ' (YAML reads 4.0e6 as text: write 4.0e+6)' if isinstance(v, str) else ''
            _check(where, key, isinstance(v, (int, float)) and not isinstance(v, bool),
                   'must be a number' + hint, v)
            _check(where, key, math.isfinite(v), 'must be finite', v)
    positive = ('emitter_radiant_intensity_w_per_sr', 'modulation_frequency_hz',
                'detector_responsivity_a_per_w', 'detector_area_mm2', 'detector_capacitance_pf',
                'lens_focal_length_mm', 'lens_detector_distance_mm', 'lens_radius_mm',
                'opamp_open_loop_pole_hz', 'feedback_resistance_ohm', 'temperature_k',
                'transimpedance_gain_v_per_a', 'stage2_gain', 'stage3_gain',
                'intermediate_frequency_hz', 'f4_cutoff_hz', 'pll_loop_noise_bandwidth_hz')
    for key in positive:
        v = getattr(p, key)
        _check(where, key, v > 0, 'must be > 0', v)
    non_negative = ('emitter_lambertian_order', 'detector_dark_current_a',
                    'background_photocurrent_a', 'opamp_voltage_noise_v_per_sqrt_hz',
                    'opamp_current_noise_a_per_sqrt_hz', 'opamp_input_capacitance_pf',
                    'feedback_capacitance_pf', 'noninverting_resistance_ohm',
                    'noninverting_capacitance_nf')
    for key in non_negative:
        v = getattr(p, key)
        _check(where, key, v >= 0, 'must be >= 0', v)
    if p.detector_side_mm is not None:
        _check(where, 'detector_side_mm', p.detector_side_mm > 0, 'must be > 0 (or null for '
               'sqrt(detector_area_mm2))', p.detector_side_mm)
    _check(where, 'spectral_matching_factor', 0 < p.spectral_matching_factor <= 1,
           'must be in (0, 1] (a matching efficiency)', p.spectral_matching_factor)
    _check(where, 'detector_fov_half_angle_deg', 0 < p.detector_fov_half_angle_deg < 90,
           'must be in (0, 90) degrees (a FOV of 180 degrees or more is impossible)',
           p.detector_fov_half_angle_deg)
    _check(where, 'lens_detector_distance_mm',
           p.lens_detector_distance_mm < p.lens_focal_length_mm,
           f'must be < lens_focal_length_mm ({p.lens_focal_length_mm}): the detector sits out of '
           f'focus between the lens and its focal plane (eq. 2)', p.lens_detector_distance_mm)
    _check(where, 'opamp_open_loop_gain', p.opamp_open_loop_gain > 1, 'must be > 1',
           p.opamp_open_loop_gain)
    _check(where, 'demodulation_harmonics', p.demodulation_harmonics >= 1, 'must be >= 1',
           p.demodulation_harmonics)
    top = p.modulation_frequency_hz / 2.0
    _check(where, 'intermediate_frequency_hz',
           2 * p.demodulation_harmonics * p.intermediate_frequency_hz < top,
           f'2 x demodulation_harmonics x f_L must stay below f0/2 = {top:g} Hz',
           p.intermediate_frequency_hz)
    _check(where, 'f4_cutoff_hz', p.f4_cutoff_hz < p.intermediate_frequency_hz / 10.0,
           f'must be well below intermediate_frequency_hz/10 = '
           f'{p.intermediate_frequency_hz / 10.0:g} Hz (F4 extracts the dc term)', p.f4_cutoff_hz)
    if p.noise_bandwidth_hz is not None:
        _check(where, 'noise_bandwidth_hz',
               0 < p.noise_bandwidth_hz < p.intermediate_frequency_hz / 10.0,
               f'must be > 0 and below intermediate_frequency_hz/10 = '
               f'{p.intermediate_frequency_hz / 10.0:g} Hz (or null for (pi/2) x f4_cutoff_hz)',
               p.noise_bandwidth_hz)
    _check(where, 'noise_folding_factor', 1.0 <= p.noise_folding_factor <= 2.0,
           'must be in [1, 2] (noise amplitude folded onto the output: 1 = one side, '
           'sqrt(2) = both sides of each mixing product)', p.noise_folding_factor)
    if p.pll_input_bandwidth_hz is not None:
        loop = p.pll_phase_bandwidth_hz
        _check(where, 'pll_input_bandwidth_hz',
               loop <= p.pll_input_bandwidth_hz < p.modulation_frequency_hz,
               f'must be between the loop bandwidth min(B_L, BW_N) = {loop:g} Hz and f0 '
               f'(or null for the literal model)', p.pll_input_bandwidth_hz)
    _check(where, 'gain_mismatch_delta_k', -0.5 < p.gain_mismatch_delta_k < 0.5,
           'must be in (-0.5, 0.5) (a relative I/Q gain error)', p.gain_mismatch_delta_k)
    for key in ('phase_offset_i_deg', 'phase_offset_q_deg'):
        v = getattr(p, key)
        _check(where, key, abs(v) < 45, 'must be in (-45, 45) degrees', v)
    _check(where, 'snr_threshold_db', -50 < p.snr_threshold_db < 200,
           'must be in (-50, 200) dB', p.snr_threshold_db)


def hardware_from_mapping(data: Mapping[str, Any], source: str = 'hardware') -> HardwareParams:
    """Build the parameter set from a mapping (missing keys keep their Table I default)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f'{source}: expected a mapping of keys to values, got '
                          f'{type(data).__name__}')
    unknown = sorted(str(k) for k in data if k not in KEYS)
    if unknown:
        raise ConfigError(f'{source}: unknown key(s) {", ".join(unknown)} (a typo?). '
                          f'Known keys: {", ".join(KEYS)}')
    values = dict(data)
    # YAML writes 1 for 1.0: accept integers for float keys, but keep bools and strings out.
    for key, v in values.items():
        if key in _INT_KEYS and isinstance(v, float) and v.is_integer():
            values[key] = int(v)
    try:
        params = HardwareParams(**values)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace('HardwareParams', source, 1)) from None
    except TypeError as exc:  # pragma: no cover - guarded by the unknown-key check
        raise ConfigError(f'{source}: {exc}') from None
    return params


_HARDWARE_CACHE: dict = {}


def load_hardware(path: str | Path) -> HardwareParams:
    """Read and validate a hardware YAML file (a flat mapping of the keys of HardwareParams);
    parsed once per file version (path, size, mtime: HardwareParams is immutable)."""
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
        if key in _HARDWARE_CACHE:
            return _HARDWARE_CACHE[key]
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read hardware file: {exc.strerror}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from None
    if data is None:
        data = {}
    hw = _HARDWARE_CACHE[key] = hardware_from_mapping(data, str(path))
    return hw


def default_hardware_path() -> Path:
    """``irlps_hardware.yaml``, package data of irlps_receivers (``irlps_receivers/config/``)."""
    from interfaces_py.package_files import config_file

    return config_file('irlps_receivers', 'irlps_hardware.yaml')


def default_hardware() -> HardwareParams:
    """The package's hardware file when present, else the Table I defaults of the dataclass
    (they are the same values: a unit test keeps them in step)."""
    path = default_hardware_path()
    return load_hardware(path) if path.is_file() else HardwareParams()
