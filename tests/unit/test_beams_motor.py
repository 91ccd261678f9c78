"""Motor slip (turret speed error) and its correction from the optical-switch period."""

import math

import numpy as np
import pytest

from beams_sensor.decoder import EdgeStreamDecoder
from beams_sensor.motor import SlippingTurretTiming, TurnRateEstimator
from beams_sensor.turret import BeaconEmitter, ReceiverModel, TurretTiming, simulate_counts
from beams_beacons.codes import beams_code


def test_without_slip_the_timing_is_the_nominal_one():
    a = TurretTiming(zero_tick=1234, t0_s=5.0)
    b = SlippingTurretTiming(zero_tick=1234, t0_s=5.0, speed_error=0.0)
    assert b.true_ticks_per_turn == 62_400 and b.turn_period_s == a.turn_period_s
    np.testing.assert_array_equal(a.zero_references(0.0, 500_000.0),
                                  b.zero_references(0.0, 500_000.0))
    c = np.array([0.0, 1234.5, 40_000.25, 300_000.0])
    np.testing.assert_allclose(a.turret_angle(c), b.turret_angle(c))
    assert a.revolution_start_count(7) == b.revolution_start_count(7)


def test_a_one_percent_fast_turret_trips_the_switch_every_61782_ticks():
    tm = SlippingTurretTiming(zero_tick=100, speed_error=0.01)
    # 62 400 / 1.01 = 61 782.178 ticks per true turn; latched (integer part) references.
    assert tm.true_ticks_per_turn == pytest.approx(61_782.178, abs=1e-3)
    z = tm.zero_references(0.0, 20 * 62_400.0)
    assert set(np.diff(z).tolist()) <= {61_782, 61_783}
    assert z[0] == 100 and tm.turret_angle(tm.revolution_start_count(3)) == \
        pytest.approx(6 * math.pi)
    assert tm.turn_period_s == pytest.approx(0.0988515, abs=1e-6)   # 61 782.178 / 625 kHz
    with pytest.raises(ValueError, match='speed_error'):
        SlippingTurretTiming(speed_error=0.7)


def test_estimator_measures_the_period_and_corrects_the_angle():
    tm = SlippingTurretTiming(zero_tick=100, speed_error=0.01)
    est = TurnRateEstimator(62_400, 625_000.0, window=8)
    assert not est.measured and est.ticks_per_turn == 62_400 and math.isnan(est.turn_rate_hz)
    with pytest.raises(ValueError, match='zero reference'):
        est.angle(10.0)
    for z in tm.zero_references(0.0, 12 * 62_400.0):
        est.add(int(z))
    # 8 latched periods: the ±1 tick latching error becomes ±1/8 tick.
    assert est.ticks_per_turn == pytest.approx(61_782.178, abs=0.13)
    assert est.speed_error == pytest.approx(0.01, abs=3e-6)
    assert est.turn_rate_hz == pytest.approx(625_000 / 61_782.178, rel=3e-6)   # 10.116 turn/s
    z_last = int(tm.zero_references(0.0, 12 * 62_400.0)[-1])
    quarter = z_last + 61_782.178 / 4
    assert est.angle(quarter) == pytest.approx(math.pi / 2, abs=2e-5)
    # The nominal count is wrong by ε·θ: π/2 / 1.01 -> 0.89° short at a quarter turn.
    assert est.angle(quarter, corrected=False) == pytest.approx(math.pi / 2 / 1.01, abs=2e-5)
    assert est.span(61_782.178 / 2) == pytest.approx(math.pi, abs=2e-5)
    # Before the kept history: extrapolated back by whole measured turns.
    assert est.angle(quarter - 20 * 61_782.178) == pytest.approx(math.pi / 2, abs=5e-4)


def test_missed_reference_is_bridged_and_a_speed_jump_restarts():
    est = TurnRateEstimator(62_400, 625_000.0, window=4)
    for z in (0, 62_400, 3 * 62_400, 4 * 62_400):      # the reference of turn 2 is missing
        est.add(z)
    assert est.missed == 1 and est.ticks_per_turn == pytest.approx(62_400)
    est.add(4 * 62_400)                                 # a repeat is ignored
    est.add(4 * 62_400 + 70_000)                        # 12 % slow: no whole number of turns
    assert est.resets == 1 and not est.measured
    for bad in (dict(window=0), dict(max_speed_error=0.6)):
        with pytest.raises(ValueError):
            TurnRateEstimator(62_400, 625_000.0, **bad)


def test_simulated_slip_decoded_with_the_measured_period_gives_the_true_bearing():
    """Physics end to end: a still robot, one beacon at 250° (late in the turn, where the slip
    error ε·θ is largest), a turret 1 % fast. Decoded with the measured ticks per turn the
    bearing is right to the jitter; with the nominal 62 400 it is 2.5° off."""
    rng = np.random.default_rng(3)
    code = beams_code(2, 5)
    bearing = math.radians(250.0)
    d = 2.0
    beacon = BeaconEmitter(2, d * math.cos(bearing), d * math.sin(bearing), 0.0, code,
                           power_w_sr=0.08, phase_s=1e-5)
    tm = SlippingTurretTiming(zero_tick=500, speed_error=0.01)
    rx = ReceiverModel()
    est = TurnRateEstimator(62_400, 625_000.0)
    dec = EdgeStreamDecoder({2: code})
    corrected, nominal = [], []
    for k in range(12):
        c0 = tm.revolution_start_count(k)
        cap = simulate_counts([beacon], (0.0, 0.0, 0.0), c0, c0 + tm.true_ticks_per_turn,
                              timing=tm, receiver=rx, rng=rng)
        for z in cap.zero_ticks:
            est.add(int(z))
        for det in dec.feed(cap.edges(), now_tick=int(c0 + tm.true_ticks_per_turn)):
            assert det.ok and det.beacon_id == 2
            if k >= 2:
                corrected.append(est.angle(det.mid_tick))
                nominal.append(est.angle(det.mid_tick, corrected=False))
    assert len(corrected) >= 8
    err = np.degrees(np.array(corrected) - bearing)
    assert abs(err.mean()) < 0.03 and err.std() < 0.1
    # 250° × (1 − 1/1.01) = 2.475° short
    assert np.degrees(np.mean(nominal) - bearing) == pytest.approx(-2.475, abs=0.05)


def test_reset_forgets_the_references():
    est = TurnRateEstimator(62_400, 625_000.0)
    for z in (1_000_000, 1_062_400):
        est.add(z)
    assert est.measured and est.fits(10) and est.started
    est.reset()
    assert not est.started and not est.measured
    est.add(10)
    assert est.angle(10 + 15_600) == pytest.approx(math.pi / 2)
