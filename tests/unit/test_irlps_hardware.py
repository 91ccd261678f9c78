"""The IR-LPS hardware parameter set: Table I defaults, the YAML file, refusal of impossible values
with an error naming the key."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from interfaces_py.errors import ConfigError
from irlps_receivers.hardware import (KEYS, HardwareParams, default_hardware,
                                      default_hardware_path, hardware_from_mapping, load_hardware)

REPO = Path(__file__).resolve().parents[2]


def test_defaults_are_table_one():
    hw = HardwareParams()
    assert hw.emitter_radiant_intensity_w_per_sr == 0.080       # HIRL5012: 80 mW/sr
    assert hw.emitter_lambertian_order == 1.0
    assert hw.modulation_frequency_hz == 4.0e6
    assert (hw.detector_responsivity_a_per_w, hw.detector_area_mm2,
            hw.detector_capacitance_pf, hw.detector_fov_half_angle_deg) == (0.55, 5.1, 15.0, 60.0)
    assert (hw.lens_focal_length_mm, hw.lens_detector_distance_mm) == (25.0, 15.0)
    assert (hw.opamp_voltage_noise_v_per_sqrt_hz, hw.opamp_current_noise_a_per_sqrt_hz,
            hw.opamp_open_loop_pole_hz, hw.opamp_input_capacitance_pf) == (6e-9, 1.3e-15, 2.4e5,
                                                                           2.2)
    assert (hw.feedback_resistance_ohm, hw.feedback_capacitance_pf) == (7.1e3, 4.7)
    assert (hw.noninverting_resistance_ohm, hw.noninverting_capacitance_nf) == (8.2e3, 1.0)
    assert (hw.transimpedance_gain_v_per_a, hw.stage2_gain, hw.stage3_gain) == (852e3, 0.97, 0.98)
    assert (hw.f4_cutoff_hz, hw.intermediate_frequency_hz) == (32.0, 8e3)
    assert hw.snr_threshold_db == 65.0 and hw.gain_mismatch_delta_k == 0.001


def test_derived_values():
    hw = HardwareParams()
    # L = sqrt(5.1 mm^2) = 2.2583 mm; c / f0 = 74.948 m;
    # c / (2 pi f0) = 74.948 / 6.2832 = 11.92836 m/rad.
    assert math.isclose(hw.detector_side_m, 2.2583179e-3, rel_tol=1e-6)
    assert math.isclose(hw.wavelength_m, 74.9481145, rel_tol=1e-9)
    assert math.isclose(hw.metres_per_radian, 11.928363, rel_tol=1e-6)
    assert math.isclose(hw.responsivity_a_per_w, 0.55)


def test_config_file_equals_the_dataclass_defaults():
    assert default_hardware_path() == (REPO / 'src' / 'irlps_receivers' / 'irlps_receivers' / 'config'
                                       / 'irlps_hardware.yaml')   # package data (editable here)
    assert (REPO / 'config' / 'irlps_hardware.yaml').resolve() == default_hardware_path()
    data = yaml.safe_load(default_hardware_path().read_text())
    assert set(data) == set(KEYS)                  # every key written out, none extra
    assert load_hardware(default_hardware_path()) == HardwareParams() == default_hardware()


@pytest.mark.parametrize('key, value, words', [
    ('detector_area_mm2', -5.1, 'must be > 0'),
    ('detector_fov_half_angle_deg', 90.0, '180 degrees'),
    ('detector_fov_half_angle_deg', 0.0, '(0, 90)'),
    ('lens_detector_distance_mm', 25.0, 'lens_focal_length_mm'),
    ('lens_detector_distance_mm', 30.0, 'out of focus'),
    ('feedback_resistance_ohm', 0.0, 'must be > 0'),
    ('detector_capacitance_pf', -1.0, 'must be > 0'),
    ('opamp_voltage_noise_v_per_sqrt_hz', -1e-9, 'must be >= 0'),
    ('temperature_k', -3.0, 'must be > 0'),
    ('f4_cutoff_hz', 2000.0, 'intermediate_frequency_hz'),
    ('intermediate_frequency_hz', 1.0e6, 'f0/2'),
    ('gain_mismatch_delta_k', 1.5, '(-0.5, 0.5)'),
    ('spectral_matching_factor', 1.2, '(0, 1]'),
    ('opamp_open_loop_gain', 0.5, 'must be > 1'),
    ('demodulation_harmonics', 0, 'must be >= 1'),
    ('detector_side_mm', -1.0, 'must be > 0'),
    ('emitter_radiant_intensity_w_per_sr', float('nan'), 'finite'),
    ('emitter_lambertian_order', -1.0, 'must be >= 0'),
    ('lens_enabled', 'yes', 'true or false'),
    ('demodulation_harmonics', 2.5, 'integer'),
    ('detector_area_mm2', True, 'number'),
    ('noise_folding_factor', 0.9, '[1, 2]'),
    ('noise_folding_factor', 'sqrt2', 'number'),
    ('noise_bandwidth_hz', 0.0, 'must be > 0'),
    ('noise_bandwidth_hz', 900.0, 'intermediate_frequency_hz/10'),
    ('pll_input_bandwidth_hz', 20.0, 'loop bandwidth min(B_L, BW_N) = 50.2655 Hz'),
    ('pll_input_bandwidth_hz', 5e6, 'and f0'),
    ('pll_input_bandwidth_hz', float('inf'), 'finite'),
])
def test_impossible_values_are_refused_naming_the_key(key, value, words):
    with pytest.raises(ConfigError) as exc:
        hardware_from_mapping({key: value}, 'hw.yaml')
    msg = str(exc.value)
    assert msg.startswith(f'hw.yaml: {key}:') and words in msg, msg
    with pytest.raises(ConfigError, match=key):    # replace() validates the same way
        HardwareParams().replace(**{key: value})


def test_yaml_exponent_without_sign_gets_a_hint(tmp_path):
    path = tmp_path / 'hw.yaml'
    path.write_text('modulation_frequency_hz: 4.0e6\n')   # YAML 1.1: this is a string
    with pytest.raises(ConfigError, match=r'modulation_frequency_hz: must be a number .*4\.0e\+6'):
        load_hardware(path)


def test_unknown_key_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match=r'unknown key\(s\) detector_aera_mm2'):
        hardware_from_mapping({'detector_aera_mm2': 9.0})
    with pytest.raises(ConfigError, match='unknown key'):
        HardwareParams().replace(nope=1)
    with pytest.raises(ConfigError, match='cannot read'):
        load_hardware(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_hardware(bad)
    top = tmp_path / 'list.yaml'
    top.write_text('- 1\n- 2\n')
    with pytest.raises(ConfigError, match='expected a mapping'):
        load_hardware(top)


def test_partial_file_keeps_defaults_and_is_frozen(tmp_path):
    path = tmp_path / 'hw.yaml'
    path.write_text('detector_area_mm2: 9\nlens_focal_length_mm: 30\n'
                    'lens_detector_distance_mm: 20\n')
    hw = load_hardware(path)
    assert (hw.detector_area_mm2, hw.lens_focal_length_mm, hw.detector_capacitance_pf) == \
        (9, 30, 15.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        hw.detector_area_mm2 = 1.0


def test_noise_and_pll_input_keys():
    """BW_N and K_N3 (eq. 10) are explicit keys with the former fixed values as defaults; the PLL
    input bandwidth turns Fig. 8's SNR_PLL into a loop SNR, off (null) by default."""
    hw = HardwareParams()
    assert hw.noise_bandwidth_hz is None and hw.pll_input_bandwidth_hz is None
    assert hw.effective_noise_bandwidth_hz == pytest.approx(math.pi / 2 * 32.0)
    assert hw.noise_folding_factor == math.sqrt(2.0)
    assert hw.pll_phase_bandwidth_hz == pytest.approx(50.26548)      # min(1 kHz, BW_N)
    assert hw.pll_loop_snr_db(40.0) == 40.0 and hw.pll_loop_snr_db(None) is None
    wide = hw.replace(pll_input_bandwidth_hz=1e5)
    # 40 dB over 100 kHz -> 40 + 10 log10(1e5 / 50.2655) = 72.987 dB in the loop
    assert wide.pll_loop_snr_db(40.0) == pytest.approx(72.9873, abs=1e-4)
    assert hw.replace(noise_bandwidth_hz=100.0, pll_loop_noise_bandwidth_hz=80.0) \
        .pll_phase_bandwidth_hz == 80.0
    path = default_hardware_path()
    text = yaml.safe_load(path.read_text())
    assert text['noise_folding_factor'] == math.sqrt(2.0) and text['noise_bandwidth_hz'] is None
