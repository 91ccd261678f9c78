"""BeAMS error model (eq. 22, 24, AND hypothesis, natural noise) and the beams-table2 CLI."""

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest

from beams_beacons.codes import TABLE2_CODES
from beams_sensor import table2
from beams_sensor.turret import BeaconEmitter, ReceiverModel, TurretTiming, simulate_static_turns
from beams_sensor.variance import (bearing_variance, code_statistics, effective_statistics,
                                   latched_variance_ratio, natural_bearing_variance)

D = math.degrees
TIMING = TurretTiming()
BIT_RAD = TIMING.omega * 30.8e-6


@pytest.mark.parametrize('name, p0, phi0_deg, bias_deg, var_deg2', [
    ('C_k', 0.0, 0.0, 0.0, 0.0),
    ('C5', 1 / 6, 0.11106, -1.851e-2, 3.426e-4),
    ('C5b', 2 / 7, 0.22212, -6.346e-2, 2.349e-3),
    ('C5c', 3 / 8, 0.33317, -1.249e-1, 6.938e-3),
])
def test_code_statistics_are_table2_theory(name, p0, phi0_deg, bias_deg, var_deg2):
    st = code_statistics(TABLE2_CODES[name])
    assert st.p0 == pytest.approx(p0, abs=1e-12)
    assert D(st.phi0) == pytest.approx(phi0_deg, rel=1e-4, abs=1e-12)
    assert D(st.window_bias) == pytest.approx(bias_deg, rel=1e-3, abs=1e-12)        # eq. 24
    assert D(D(st.max_bearing_variance)) == pytest.approx(var_deg2, rel=1e-3, abs=1e-15)  # eq. 22


def test_and_hypothesis_and_natural_noise_in_the_model():
    rx = ReceiverModel()           # AND on, 25 us first edge, 1.5 us others
    st = effective_statistics(TABLE2_CODES['C5'], rx)
    # Each OFF period grows by 0.56 T0 = 17.248 us: p0' = 2 x 48.048 / 369.6, phi0' = 1.56 phi0.
    assert st.p0 == pytest.approx(0.26, rel=1e-9)
    assert D(st.phi0) == pytest.approx(1.56 * 0.1110577, rel=1e-6)
    # Natural: ((25 us w)^2 + (1.5 us w)^2) / 4 with w = 3605.77 deg/s.
    assert D(D(natural_bearing_variance(rx))) == pytest.approx(2.03881e-3, rel=1e-4)
    total = bearing_variance(TABLE2_CODES['C5'], rx)
    assert total == pytest.approx(natural_bearing_variance(rx) + st.max_bearing_variance)
    assert bearing_variance('1', ReceiverModel.ideal()) == 0.0


def _exact_phase_sweep(code: str, window_bits: float, bearing: float):
    """Φ_b and Φ_w over a uniform grid of 6000 emission phases (no sampling noise)."""
    n = 6000
    period = len(code) * 30.8e-6
    beacon = BeaconEmitter(0, 1.0, 0.0, 0.0, code)
    out = simulate_static_turns(beacon, window_bits * BIT_RAD, bearing, np.zeros(n),
                                timing=TIMING, receiver=ReceiverModel.ideal(),
                                phase_offsets_s=(np.arange(n) + 0.5) / n * period)
    last = out.n_bursts - 1
    r = out.rise[:, 0]
    f = np.take_along_axis(out.fall, last[:, None], axis=1)[:, 0]
    ticks_r, ticks_f = out.ticks()
    tf = np.take_along_axis(ticks_f, last[:, None], axis=1)[:, 0]
    k = 2 * math.pi / TIMING.ticks_per_turn
    return (0.5 * (r + f) * k, (f - r) * k, 0.5 * (ticks_r[:, 0] + tf) * k)


def test_simulator_reaches_the_variance_bound_and_the_window_bias():
    """Section VI-D: when an error on Φ_r and one on Φ_f cannot happen together (C5, W mod 6 bits
    in [1, 5]), var Φ_b = p0 φ0²/6 exactly; when they can (W = 0 mod 6) they compensate."""
    st = code_statistics(TABLE2_CODES['C5'])
    phi_b, phi_w, phi_b_latched = _exact_phase_sweep(TABLE2_CODES['C5'], 27.3, 1.234)
    assert np.var(phi_b) == pytest.approx(st.max_bearing_variance, rel=2e-3)
    assert np.mean(phi_w) - 27.3 * BIT_RAD == pytest.approx(st.window_bias, rel=2e-3)
    # The capture latch (integer ticks) moves it by where the window limits fall inside a tick:
    # counts 11992.9228 and 12518.4478 (a = 0.9228, b = 0.4478), so
    # 1 + 1.5 (a - b) / 19.25 + (1.5 (0.4228² + 0.0522²) + 0.25 - 0.25 (0.3706)²) / 19.25² = 1.0383.
    assert np.var(phi_b_latched) / st.max_bearing_variance == pytest.approx(1.0383, abs=2e-3)
    # W = 24 bits = 0 mod 6: the window starts in a zero iff it ends in one; then
    # e_r + e_f = (11 - 2 s) phi0 with s uniform in [5, 6): Φ_b error ~ U(-φ0/2, φ0/2) with
    # probability p0, so var Φ_b = p0 φ0²/12, half the bound.
    phi_b0, _, _ = _exact_phase_sweep(TABLE2_CODES['C5'], 24.0, 1.234)
    assert np.var(phi_b0) == pytest.approx(0.5 * st.max_bearing_variance, rel=2e-3)



def _window_at_subtick(code: str, frac_rise: float, frac_fall: float, latched: bool) -> float:
    """var Φ_b [tick²] over a uniform grid of 60 000 phases for a C5-family window of 520 ticks
    (27.01 bits: 3 mod 6, no simultaneous errors) whose limits are at counts 1000 + frac_rise and
    1520 + frac_fall."""
    n = 60_000
    c_r, c_f = 1000.0 + frac_rise, 1520.0 + frac_fall
    k = 2 * math.pi / TIMING.ticks_per_turn
    bearing = (0.5 * (c_r + c_f) - TIMING.zero_count) * k
    out = simulate_static_turns(BeaconEmitter(0, 1.0, 0.0, 0.0, code), (c_f - c_r) * k, bearing,
                                np.zeros(n), timing=TIMING, receiver=ReceiverModel.ideal(),
                                phase_offsets_s=(np.arange(n) + 0.5) / n * len(code) * 30.8e-6)
    assert np.min(out.rise[:, 0]) == pytest.approx(c_r, abs=1e-6)   # the window is where we say
    last = (out.n_bursts - 1)[:, None]
    if latched:
        r, f = out.ticks()
    else:
        r, f = out.rise, out.fall
    return float(np.var(0.5 * (r[:, 0] + np.take_along_axis(f, last, axis=1)[:, 0])))


@pytest.mark.parametrize('frac_rise, frac_fall, ratio', [
    # 1 + 1.5 (a - b)/19.25 + (1.5 (α² + β²) + 0.25 - 0.25 (α + β)²)/19.25², α = a - ½, β = b - ½
    (0.95, 0.05, 1.07244),     # 1 + 0.070130 + 0.857500/370.5625
    (0.05, 0.95, 0.93218),     # 1 - 0.070130 + 0.857500/370.5625
    (0.50, 0.50, 1.00067),     # 1 + 0.25/370.5625
])
def test_capture_latch_moves_var_by_the_subtick_position_of_the_window_limits(
        frac_rise, frac_fall, ratio):
    """Why the Table II maximum overshoots eq. 22 with a noise-free receiver: an edge at a window
    limit (beacon ON) is latched early by the same fraction of a tick every turn, an edge delayed
    by an OFF period by ½ tick on average. Unlatched counts meet the bound; latched ticks move it
    by 3(a - b)/(2·19.25) to first order, up to +8 % for C5 when a → 1, b → 0."""
    code = TABLE2_CODES['C5']
    bound = (1 / 6) * 19.25 ** 2 / 6                          # p0 φ0²/6 in tick² (eq. 22)
    assert _window_at_subtick(code, frac_rise, frac_fall, False) / bound == \
        pytest.approx(1.0, abs=1e-3)
    assert _window_at_subtick(code, frac_rise, frac_fall, True) / bound == \
        pytest.approx(ratio, abs=1e-3)
    assert latched_variance_ratio(code, frac_rise, frac_fall) == pytest.approx(ratio, abs=1e-5)


def test_latch_envelope_per_code_and_errors():
    # a = 1, b = 0: 1 + 1.5/φ0 + 1/φ0², φ0 = 19.25, 38.5, 57.75 ticks
    for name, hi in (('C5', 1.080621), ('C5b', 1.039636), ('C5c', 1.026274)):
        assert latched_variance_ratio(TABLE2_CODES[name], 1.0, 0.0) == pytest.approx(hi, abs=1e-6)
    with pytest.raises(ValueError, match='frac_fall'):
        latched_variance_ratio(TABLE2_CODES['C5'], 0.5, 1.5)
    with pytest.raises(ValueError, match='no OFF symbol'):
        latched_variance_ratio('1', 0.5, 0.5)


def test_continuous_capture_mode_feeds_the_decoder_unlatched_counts():
    windows = np.radians([2.5, 4.0])
    kw = dict(receiver=ReceiverModel.ideal(), timing=TIMING)
    cont = table2.simulate_code('1', windows, 50, rng=np.random.default_rng(3),
                                capture='continuous', **kw)
    latched = table2.simulate_code('1', windows, 50, rng=np.random.default_rng(3),
                                   capture='latched', **kw)
    # C_k: no OFF symbol. Unlatched, Φ_w is the true window (to float rounding of ~1e9 counts);
    # latched, the same integer ticks every turn: zero variance, Φ_w within one tick.
    assert np.allclose(cont.mean_window, windows, rtol=0, atol=1e-9)
    assert np.all(cont.var_bearing < 1e-18)
    assert np.all(latched.var_bearing == 0.0)
    assert np.all(np.abs(latched.mean_window - windows) <= 2 * math.pi / 62_400)
    assert not np.allclose(latched.mean_window, windows, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match='capture'):
        table2.simulate_code('1', windows, 10, rng=np.random.default_rng(0), capture='rounded',
                             **kw)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert table2.main(['--turns', '200', '--windows', '2', '--capture', 'continuous']) == 0
    assert 'continuous counts' in buf.getvalue()
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert table2.main(['--turns', '200', '--windows', '2', '--capture', 'latched']) == 0
    assert 'latched integer ticks' in buf.getvalue() and 'timer latch alone' in buf.getvalue()


def test_cli_json_has_the_issue_shape():
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert table2.main(['--json', '--turns', '4000', '--windows', '4', '--seed', '1']) == 0
    out = json.loads(buf.getvalue())
    assert list(out) == ['C_k', 'C5', 'C5b', 'C5c']
    for name, v in out.items():
        assert set(v) == {'window_bias_deg', 'max_variance_deg2', 'capture'}
        assert v['capture'] == 'continuous'   # the paper's simulator works in continuous angle
        assert set(v['window_bias_deg']) == set(v['max_variance_deg2']) == {'theory', 'simulated',
                                                                           'exact'}
        st = code_statistics(TABLE2_CODES[name])
        assert v['window_bias_deg']['theory'] == pytest.approx(D(st.window_bias))
        assert v['max_variance_deg2']['theory'] == pytest.approx(D(D(st.max_bearing_variance)))
    # C_k: no OFF symbol, no error but float rounding of the counts.
    assert out['C_k']['max_variance_deg2']['simulated'] < 1e-15
    assert abs(out['C_k']['window_bias_deg']['simulated']) < 1e-9
    # 16 000 turns per code: the bias estimate has a ~1.5 % relative sd for C5, less for others.
    for name in ('C5', 'C5b', 'C5c'):
        b = out[name]['window_bias_deg']
        assert b['simulated'] == pytest.approx(b['theory'], rel=0.06)


def test_cli_json_latched_capture_quantises_c_k_to_the_timer():
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert table2.main(['--json', '--turns', '500', '--windows', '3', '--capture',
                            'latched']) == 0
    out = json.loads(buf.getvalue())
    # C_k: the same integer ticks every turn -> zero variance, bias within one tick (0.00577 deg).
    assert out['C_k']['max_variance_deg2']['simulated'] == 0.0
    assert abs(out['C_k']['window_bias_deg']['simulated']) < 360 / 62_400
    assert out['C5']['capture'] == 'latched'


def test_one_default_capture_everywhere():
    """Continuous counts (what eq. 22 assumes) in the CLI and in every function."""
    import inspect
    assert table2.DEFAULT_CAPTURE == 'continuous'
    for fn in (table2.simulate_code, table2.run, table2.format_table, table2.to_json,
               table2.exact_window_statistics):
        assert inspect.signature(fn).parameters['capture'].default == table2.DEFAULT_CAPTURE
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert table2.main(['--turns', '50', '--windows', '2']) == 0
    assert 'continuous counts' in buf.getvalue()


@pytest.mark.parametrize('name', ['C5', 'C5b', 'C5c'])
def test_exact_phase_integral_meets_eq22_and_eq24(name):
    """The noise-free simulator integrated exactly over the emission phase: with continuous
    counts every window's var(Φ_b) is at most p0 φ0²/6 and the maximum over the sweep reaches it,
    and Φ_w is biased by exactly −p0 φ0 — so what the Monte Carlo maximum adds is sampling noise
    (the issue's 0.1 %; here to rounding)."""
    res = table2.simulate_code(TABLE2_CODES[name], np.linspace(*table2.default_window_range(), 12),
                               2, receiver=ReceiverModel.ideal(), timing=TIMING,
                               rng=np.random.default_rng(4))
    st = code_statistics(TABLE2_CODES[name])
    assert np.all(res.exact_var_bearing <= st.max_bearing_variance * (1 + 1e-9))
    assert res.exact_max_var == pytest.approx(st.max_bearing_variance, rel=1e-9)
    assert res.exact_mean_window - res.windows == pytest.approx(
        np.full(12, st.window_bias), rel=1e-9)
    out = table2.to_json({name: res})[name]
    assert out['max_variance_deg2']['exact'] == pytest.approx(D(D(st.max_bearing_variance)),
                                                              rel=1e-3)


@pytest.mark.parametrize('receiver, capture, code', [
    (ReceiverModel.ideal(), 'latched', 'C5'),
    (ReceiverModel(first_edge_sigma_s=0.0, edge_sigma_s=0.0), 'continuous', 'C5'),   # AND
    (ReceiverModel(first_edge_sigma_s=0.0, edge_sigma_s=0.0), 'latched', 'C5c'),
], ids=['ideal-latched', 'and-continuous', 'and-latched'])
def test_exact_phase_nodes_agree_with_a_dense_phase_grid(receiver, capture, code):
    """The piecewise Gauss rule against 200 000 evenly spaced phases (error O(1e-5) from the
    jumps the grid straddles; a missing family of jump phases costs ~4e-4)."""
    code = TABLE2_CODES[code]
    w, bearing, n = math.radians(2.6), 2.0, 200_000
    mean_w, var_b = table2.exact_window_statistics(code, w, bearing, receiver=receiver,
                                                   timing=TIMING, capture=capture)
    offsets = (np.arange(n) + 0.5) / n * len(code) * 30.8e-6
    edges = simulate_static_turns(BeaconEmitter(0, 1.0, 0.0, 0.0, code), w, bearing,
                                  np.zeros(n), timing=TIMING, receiver=receiver,
                                  phase_offsets_s=offsets)
    rise, fall = edges.ticks() if capture == 'latched' else (
        np.nan_to_num(edges.rise, nan=-1.0), np.nan_to_num(edges.fall, nan=-1.0))
    res, phi_b, phi_w = table2.decode_batch(rise, fall, edges.n_bursts, {0: code},
                                            timer_hz=TIMING.timer_hz,
                                            ticks_per_turn=TIMING.ticks_per_turn,
                                            bit_period_s=30.8e-6)
    assert np.all(res.status == 0)
    err = (phi_b - bearing + math.pi) % (2 * math.pi) - math.pi
    assert var_b == pytest.approx(np.var(err), rel=1e-4)
    assert mean_w == pytest.approx(np.mean(phi_w), rel=1e-5)


def test_exact_column_needs_a_noise_free_receiver():
    noisy = ReceiverModel()
    with pytest.raises(ValueError, match='noise-free'):
        table2.exact_phase_nodes('10', 0.05, 1.0, receiver=noisy, timing=TIMING)
    res = table2.simulate_code(TABLE2_CODES['C5'], np.array([0.05]), 20, receiver=noisy,
                               timing=TIMING, rng=np.random.default_rng(0))
    assert res.exact_max_var is None and res.exact_bias is None
    assert table2.to_json({'C5': res})['C5']['max_variance_deg2']['exact'] is None
    nodes, weights = table2.exact_phase_nodes(TABLE2_CODES['C5'], 0.05, 1.0,
                                              receiver=ReceiverModel.ideal(), timing=TIMING)
    assert weights.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all((nodes > 0) & (nodes < 12 * 30.8e-6))


def test_natural_noise_mode_and_plot(tmp_path):
    res = table2.run(3000, 3, natural_noise=True, seed=2)
    # C_k's variance is then the natural variance measured in the paper, 3.93e-3 deg².
    ck = np.degrees(np.degrees(res['C_k'].var_bearing))
    assert np.mean(ck) == pytest.approx(3.93e-3, rel=0.06)
    assert res['C_k'].theory_max_var == pytest.approx(math.radians(math.radians(3.93e-3)))
    # and every code adds its own (AND-enlarged) share on top: C5 < C5b < C5c.
    means = [np.mean(res[n].var_bearing) for n in ('C_k', 'C5', 'C5b', 'C5c')]
    assert means == sorted(means)
    path = tmp_path / 'fig17.png'
    table2.plot(res, str(path), natural_noise=True)
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_default_sweep_and_errors():
    lo, hi = table2.default_window_range()
    assert D(lo) == pytest.approx(2.2503, rel=1e-4) and D(hi) == pytest.approx(5.8079, rel=1e-4)
    with pytest.raises(ValueError, match='phase_model'):
        table2.simulate_code('10', np.array([0.05]), 10, receiver=ReceiverModel.ideal(),
                             timing=TIMING, rng=np.random.default_rng(0), phase_model='sync')
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert table2.main(['--turns', '1']) == 2
