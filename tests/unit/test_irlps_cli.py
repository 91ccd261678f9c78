"""The two console tools: flags, JSON keys, plots, refusals."""

from __future__ import annotations

import json

import pytest

from irlps_receivers import coverage_cli, precision_cli


def _json(capsys, main, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_precision_json_paper_case(capsys):
    out = _json(capsys, precision_cli.main, ['--snr-db', '65', '--delta-k', '0.001', '--json',
                                             '--samples', '20000'])
    # Worst over 0..80 deg at 45 deg: sqrt(0.032220^2 + 0.028634^2) = 0.04311 deg;
    # 0.04311 deg * pi/180 * 11.928363 m/rad = 8.975 mm.
    assert out['phase_std_deg'] == pytest.approx(0.04311, rel=0.02)
    assert out['range_std_m'] == pytest.approx(8.975e-3, rel=0.02)
    assert out['at_phase_deg'] in (40.0, 45.0, 50.0)
    assert out['delta_k'] == 0.001 and out['snr_pll_db'] is None


def test_precision_with_pll_and_single_phase(capsys):
    out = _json(capsys, precision_cli.main, ['--snr-db', '65', '--snr-pll-db', '40',
                                             '--phase-deg', '10', '--json', '--samples', '5000'])
    # PLL at 40 dB: sqrt(1e-4) rad = 0.573 deg of phase noise dominates.
    assert out['phase_std_deg'] == pytest.approx(0.5739, rel=0.05)
    assert out['phases_deg'] == [10.0]


def test_fig8_at_40_db_with_the_pll_input_bandwidth(capsys):
    """Fig. 8: 65 dB, dK 0.1 %, SNR_PLL 40 dB -> 1 cm. Literal model (default): 40 dB is the loop
    SNR, 0.57 deg of reference noise, 12 cm. Read as the PLL input SNR over B_in = 100 kHz, the
    loop sees 40 + 10 log10(1e5/50.27) = 72.99 dB: sqrt(0.04311^2 + (180/pi 10^-3.649)^2) =
    0.0450 deg = 0.936 cm, under the paper's 1 cm; the Monte Carlo worst case agrees with the
    analytic value printed next to it."""
    base = ['--snr-db', '65', '--delta-k', '0.001', '--snr-pll-db', '40', '--json',
            '--samples', '20000']
    literal = _json(capsys, precision_cli.main, base)
    assert literal['range_std_m'] == pytest.approx(0.1196, rel=0.02)
    assert literal['snr_pll_input_db'] is None and literal['snr_pll_db'] == 40.0
    out = _json(capsys, precision_cli.main, base + ['--pll-input-bandwidth-hz', '1e5'])
    assert out['snr_pll_input_db'] == 40.0
    assert out['snr_pll_db'] == pytest.approx(72.987, abs=1e-3)
    assert out['analytic_phase_std_deg'] == pytest.approx(0.04498, rel=1e-3)
    assert out['analytic_range_std_m'] == pytest.approx(9.364e-3, rel=1e-3)
    assert out['phase_std_deg'] == pytest.approx(out['analytic_phase_std_deg'], rel=0.03)
    assert out['range_std_m'] < 0.01
    assert precision_cli.main(['--snr-db', '65', '--snr-pll-db', '40', '--samples', '2000',
                               '--pll-input-bandwidth-hz', '1e5']) == 0
    text = capsys.readouterr().out
    assert '40 dB at the input = 72.99 dB in the loop' in text and 'analytic 0.04' in text
    assert precision_cli.main(['--snr-db', '65', '--pll-input-bandwidth-hz', '10']) == 2
    assert '--pll-input-bandwidth-hz: must be between the loop bandwidth' in \
        capsys.readouterr().err


def test_precision_text_and_errors(capsys):
    assert precision_cli.main(['--snr-db', '55', '--samples', '2000']) == 0
    assert 'phase precision' in capsys.readouterr().out
    assert precision_cli.main([]) == 2
    assert '--snr-db is required' in capsys.readouterr().err
    assert precision_cli.main(['--snr-db', '65', '--delta-k', '2']) == 2
    assert '--delta-k' in capsys.readouterr().err
    assert precision_cli.main(['--snr-db', '65', '--plot', 'x.png']) == 2
    assert '--sweep' in capsys.readouterr().err


def test_precision_sweep_plot(tmp_path, capsys):
    png = tmp_path / 'fig8.png'
    out = _json(capsys, precision_cli.main, ['--sweep', '--plot', str(png), '--json',
                                             '--samples', '500'])
    assert [c['snr_db'] for c in out['curves']] == [45.0, 55.0, 65.0]
    assert len(out['curves'][0]['phase_deg']) == 41          # 0..80 deg in 2 deg steps
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_coverage_json_keys_and_defaults(capsys):
    out = _json(capsys, coverage_cli.main, ['--json', '--grid-m', '0.05'])
    assert out['grid_m'] == 0.05 and out['cell_side_m'] == 3.0
    assert set(out['area_by_ci_m2']) == {'0', '1', '2', '3', '4', '5'}
    assert sum(out['area_by_ci_m2'].values()) == pytest.approx(9.0)
    assert out['threshold_db'] == 65.0
    assert out['effective_area_mm2'] == pytest.approx(31.875)


def test_coverage_flags_reproduce_section_vii(capsys):
    args = ['--json', '--grid-m', '0.02', '--cell-side-m', '2.5']
    nominal = ['--lens-focal-mm', '30', '--lens-detector-mm', '20']
    base = _json(capsys, coverage_cli.main, args + nominal)
    big = _json(capsys, coverage_cli.main, args + nominal + ['--area-mm2', '9'])
    short = _json(capsys, coverage_cli.main, args)
    strict = _json(capsys, coverage_cli.main, args + ['--threshold-db', '70'])
    ge3 = lambda o: o['area_ci_at_least_m2']['3']   # noqa: E731
    assert ge3(big) > ge3(base)          # Fig. 12(b): 9 mm^2
    assert ge3(short) > ge3(base)        # Fig. 12(c): 25 / 15 mm lens
    assert ge3(strict) < ge3(short)      # higher threshold
    prec = _json(capsys, coverage_cli.main, args + ['--precision-m', '0.01'])
    assert prec['threshold_db'] == pytest.approx(63.438, abs=1e-3)


def test_coverage_plot_and_refusals(tmp_path, capsys):
    png = tmp_path / 'cov.png'
    assert coverage_cli.main(['--grid-m', '0.05', '--plot', str(png)]) == 0
    assert png.read_bytes()[:4] == b'\x89PNG'
    capsys.readouterr()
    assert coverage_cli.main(['--lens-detector-mm', '30']) == 2
    assert 'lens_detector_distance_mm' in capsys.readouterr().err
    assert coverage_cli.main(['--area-mm2', '-1']) == 2
    assert 'detector_area_mm2: must be > 0' in capsys.readouterr().err
    assert coverage_cli.main(['--grid-m', '0']) == 2
    assert '--grid-m' in capsys.readouterr().err
    assert coverage_cli.main(['--emitter-height-m', '3.5']) == 2
    assert '--emitter-height-m' in capsys.readouterr().err


def test_coverage_noise_keys_and_lens_radius_flags(capsys):
    """The sensitivity table's corner (docs/irlps.md, item 6): R_l 40 mm, no noise folding and
    BW_N = 32 Hz put most of the Table I 3 m cell under CI >= 4 (87 % at 1 cm); our defaults 9 %."""
    out = _json(capsys, coverage_cli.main, ['--json', '--grid-m', '0.05', '--lens-radius-mm', '40',
                                            '--noise-folding-factor', '1',
                                            '--noise-bandwidth-hz', '32'])
    assert out['noise_folding_factor'] == 1.0 and out['noise_bandwidth_hz'] == 32.0
    assert out['area_ci_at_least_m2']['4'] / 9.0 == pytest.approx(0.87, abs=0.02)
    base = _json(capsys, coverage_cli.main, ['--json', '--grid-m', '0.05'])
    assert base['noise_bandwidth_hz'] == pytest.approx(50.2655, abs=1e-4)
    assert base['area_ci_at_least_m2']['4'] / 9.0 == pytest.approx(0.09, abs=0.02)
    assert coverage_cli.main(['--noise-folding-factor', '3']) == 2
    assert 'noise_folding_factor: must be in [1, 2]' in capsys.readouterr().err
