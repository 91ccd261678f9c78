"""BeAMS turret physics: timer, power curve and window, code AND window, AND hypothesis, jitter,
drifting beacon clocks, robot motion, mounting offset, continuity of the capture stream."""

import math

import numpy as np
import pytest

from beams_beacons.codes import beams_code
from beams_sensor.decoder import decode_edges
from beams_sensor.turret import (BeaconEmitter, ReceiverModel, Trajectory, TurretTiming,
                                 code_runs, find_windows, gate_code, receiver_response,
                                 simulate_counts, simulate_revolution, simulate_static_turns)

TIMING = TurretTiming()
TICK_DEG = 360 / 62_400


def test_timer_and_turret_constants():
    assert TIMING.turn_period_s == pytest.approx(0.09984, abs=1e-12)      # 62400 / 625000
    assert TIMING.omega / (2 * math.pi) == pytest.approx(10.016025641, rel=1e-9)
    # OFF angle phi0 = omega T0 = 0.11106 deg; one bit = 19.25 ticks; 4 bits = 77 ticks.
    assert math.degrees(TIMING.omega * 30.8e-6) == pytest.approx(0.1110577, rel=1e-6)
    assert 30.8e-6 * TIMING.timer_hz == pytest.approx(19.25)
    assert TICK_DEG == pytest.approx(0.0057692, rel=1e-4)


def test_power_curve_is_symmetric_with_its_maximum_on_the_bearing():
    rx = ReceiverModel()
    d = np.radians(np.linspace(0.0, 5.0, 51))
    g = rx.relative_power(d)
    np.testing.assert_array_equal(g, rx.relative_power(-d))            # eq. 3
    assert g[0] == 1.0 and np.all(np.diff(g) < 0)                       # eq. 2
    assert rx.received_power(0.04, 2.0, 0.0) == pytest.approx(0.01)     # I / d^2


def test_window_grows_with_emitted_power_over_distance_squared():
    rx = ReceiverModel()
    # Hand-computed: 2 sigma sqrt(2 ln(I / (d^2 P_th))) with sigma = 1 deg, P_th = 5.9e-4 W/m^2.
    assert math.degrees(2 * rx.half_window(0.04, 6.0)) == pytest.approx(2.25032, rel=1e-5)
    assert math.degrees(2 * rx.half_window(0.04, 1.0)) == pytest.approx(5.80793, rel=1e-5)
    # 20 bits at the maximum range of 6 m (Section V-A): 2.25 deg / 0.11106 deg = 20.26 bits.
    assert 2 * rx.half_window(0.04, 6.0) / (TIMING.omega * 30.8e-6) == pytest.approx(20.26,
                                                                                      abs=0.01)
    # Only I / d^2 matters: four times the power at twice the distance is the same window.
    assert rx.half_window(0.16, 4.0) == pytest.approx(rx.half_window(0.04, 2.0), rel=1e-12)
    assert math.isnan(rx.half_window(0.04, 9.0))                        # below threshold
    w = rx.intensity_for_window(math.radians(3.0), 2.0)
    assert math.degrees(2 * rx.half_window(w, 2.0)) == pytest.approx(3.0, rel=1e-12)


def test_receiver_output_is_code_and_window():
    # Code '110' (runs [0,2) per 3 bits), window u = 0.5 .. 5.2 bits mapped on counts 100 .. 147
    # (10 counts per bit): bursts [0.5, 2) and [3, 5) bits -> counts [100, 115) and [125, 145).
    s, e = gate_code([100.0], [147.0], [0.5], [5.2], code_runs('110'))
    np.testing.assert_allclose(s[0], [100.0, 125.0])
    np.testing.assert_allclose(e[0], [115.0, 145.0])
    # Window starting in an OFF bit: u = 2.5 .. 7.0 on counts 0 .. 45: [3,5) and [6,7].
    s, e = gate_code([0.0], [45.0], [2.5], [7.0], code_runs('110'))
    np.testing.assert_allclose(s[0], [5.0, 35.0])
    np.testing.assert_allclose(e[0], [25.0, 45.0])
    # A constant carrier (C_k) is the window itself (R_0).
    s, e = gate_code([3.0], [99.0], [0.2], [8.0], code_runs('1'))
    assert s.tolist() == [[3.0]] and e.tolist() == [[99.0]]


def test_and_hypothesis_drops_bursts_shorter_than_56_percent_of_t0():
    bit = 19.25
    # The window opens 0.3 bit before the end of a burst: that sliver does not trigger.
    start = np.array([[0.0, 1.3 * bit, 7.3 * bit]])
    end = np.array([[0.3 * bit, 6.3 * bit, 12.3 * bit]])
    ideal = receiver_response(start, end, receiver=ReceiverModel.ideal(), timer_hz=625_000)
    assert ideal.rise[0, 0] == 0.0
    real = receiver_response(start, end, receiver=ReceiverModel.ideal(and_hypothesis=True),
                             timer_hz=625_000)
    assert real.rise[0, 0] == pytest.approx(1.3 * bit)       # delayed by 0.3 + 1 bit
    assert real.n_bursts.tolist() == [2]
    # 0.56 T0 = 17.248 us = 10.78 counts: a 0.6-bit sliver (11.55 counts) does trigger.
    end2 = end.copy()
    end2[0, 0] = 0.6 * bit
    real2 = receiver_response(start, end2, receiver=ReceiverModel.ideal(and_hypothesis=True),
                              timer_hz=625_000)
    assert real2.rise[0, 0] == 0.0


def test_first_edge_is_noisier_than_the_others():
    rx = ReceiverModel(and_hypothesis=False, first_edge_sigma_s=25e-6, edge_sigma_s=1.5e-6)
    beacon = BeaconEmitter(1, 1.0, 0.0, code='1')                        # window edges only
    rng = np.random.default_rng(4)
    n = 4000
    out = simulate_static_turns(beacon, math.radians(3.0), 0.7, np.arange(n), timing=TIMING,
                                receiver=rx, rng=rng)
    turn = np.arange(n) * 62_400
    rise = out.rise[:, 0] - turn
    fall = out.fall[:, 0] - turn
    # sigma in counts: 25 us x 625 kHz = 15.625, 1.5 us -> 0.9375 (std estimate +-1.1 %).
    assert np.std(rise) == pytest.approx(15.625, rel=0.05)
    assert np.std(fall) == pytest.approx(0.9375, rel=0.05)


def test_beacon_clock_drift_and_phase():
    b = BeaconEmitter(1, 0.0, 0.0, code='110', bit_period_s=1e-3, phase_s=0.5e-3,
                      drift_ppm=100.0)
    # After 1 s its clock has run 1.0001 s: (0.5e-3 + 1.0001) / 1e-3 bits.
    assert b.bit_position(1.0) == pytest.approx(1000.6, abs=1e-9)
    assert b.emitting(np.array([0.0, 0.6e-3, 1.6e-3])).tolist() == [True, True, False]
    # Consecutive turns see the emission shifted by T_rev (1 + drift) modulo the code period.
    c = BeaconEmitter(2, 0.0, 0.0, code=beams_code(5, 5), drift_ppm=-40.0)
    du = c.bit_position(TIMING.turn_period_s) - c.bit_position(0.0)
    assert du == pytest.approx(0.09984 * (1 - 40e-6) / 30.8e-6, rel=1e-12)
    assert du % 12 == pytest.approx(1.5584 - 0.1297, abs=1e-3)


def test_batch_path_and_per_turn_path_agree():
    """Table II's vectorised path and the node's per-revolution path are the same model: same
    window, same phases -> the very same latched ticks (noise-free receiver, with and without
    the AND hypothesis), including windows straddling the zero reference."""
    w = math.radians(3.1)
    for bearing in (1.0, 0.01):
        for and_h in (False, True):
            rx = ReceiverModel.ideal(and_hypothesis=and_h)
            power = rx.intensity_for_window(w, 2.0)
            beacon = BeaconEmitter(3, 2 * math.cos(bearing), 2 * math.sin(bearing), 0.0,
                                   beams_code(3, 5), power_w_sr=power, phase_s=1.234e-4,
                                   drift_ppm=17.0)
            batch = simulate_static_turns(beacon, w, bearing, np.arange(40), timing=TIMING,
                                          receiver=rx)
            r, f = batch.ticks()
            expect = [e for row_r, row_f in zip(r, f) for rr, ff in zip(row_r, row_f) if rr >= 0
                      for e in ((int(rr), 1), (int(ff), 0))]
            got = []
            for k in range(-1, 41):
                got += simulate_revolution([beacon], (0.0, 0.0, 0.0), k, timing=TIMING,
                                           receiver=rx).edges()
            # the per-turn stream also holds the tail of turn -1 / head of 40 when straddling
            lo, hi = expect[0][0], expect[-1][0]
            got = [e for e in got if lo <= e[0] <= hi]
            assert got == expect, (bearing, and_h)


def test_consecutive_intervals_form_one_stream():
    rx = ReceiverModel.ideal(and_hypothesis=True)
    beacons = [BeaconEmitter(i, x, y, 0.35, beams_code(i, 5), phase_s=1e-5 * i)
               for i, (x, y) in {1: (2.0, 0.02), 2: (-1.0, 1.5), 3: (0.5, -1.8)}.items()]
    traj = Trajectory([0.0, 1.0], [0.0, 0.3], [0.0, -0.2], [0.0, 0.2])
    c0 = TIMING.revolution_start_count(0)
    T = TIMING.ticks_per_turn
    whole = simulate_counts(beacons, traj, c0, c0 + 3 * T, timing=TIMING, receiver=rx)
    parts = [simulate_counts(beacons, traj, c0 + k * T, c0 + (k + 1) * T, timing=TIMING,
                             receiver=rx) for k in range(3)]
    assert whole.edges() == [e for p in parts for e in p.edges()]
    # Beacon 1 lies almost straight ahead: its window straddles a zero reference.
    straddle = [w for w in whole.windows if w.beacon_id == 1]
    assert any(math.floor((w.rise_count - c0) / T) != math.floor((w.fall_count - c0) / T)
               for w in straddle)
    assert [p.zero_ticks.tolist() for p in parts] == [[0], [62_400], [124_800]]


def test_robot_rotation_and_translation_during_the_revolution():
    """Spinning at 3 rad/s, the beacons' directions change by 17 deg during one revolution; each
    window is measured at its own instant and matches the true bearing at that instant."""
    rx = ReceiverModel.ideal()
    beacons = [BeaconEmitter(i, x, y, 0.0, '1') for i, (x, y) in
               enumerate([(2.0, 0.5), (-1.0, 2.0), (0.3, -2.5), (-2.0, -1.0)], start=1)]
    t = np.linspace(-1.0, 2.0, 301)
    traj = Trajectory(t, 0.5 * t, 0.2 * t, 3.0 * t)                   # 0.54 m/s, 3 rad/s
    mount = (0.08, -0.03, 0.0)
    errors, spread = [], []
    for k in range(8):
        cap = simulate_revolution(beacons, traj, k, timing=TIMING, receiver=rx, mount=mount)
        dets = decode_edges(cap.edges(), {0: '1'})       # constant carrier: no OOK error
        for w in cap.windows:
            x, y, yaw = traj(np.array([w.time_s]))
            tx = x[0] + math.cos(yaw[0]) * mount[0] - math.sin(yaw[0]) * mount[1]
            ty = y[0] + math.sin(yaw[0]) * mount[0] + math.cos(yaw[0]) * mount[1]
            b = beacons[w.beacon_id - 1]
            truth = (math.atan2(b.y - ty, b.x - tx) - yaw[0]) % (2 * math.pi)
            assert w.bearing == pytest.approx(truth, abs=1e-9)
            spread.append(truth)
            mid = 0.5 * (w.rise_count + w.fall_count)
            d = min(dets, key=lambda d: abs(d.mid_tick - mid))
            if d.status == 'ok':
                errors.append((d.bearing - truth + math.pi) % (2 * math.pi) - math.pi)
    assert len(errors) >= 28
    # Only the latch quantisation and the curvature of the motion remain: < 0.02 deg.
    assert np.max(np.abs(np.degrees(errors))) < 0.02


def test_mounting_offset_is_where_the_bearing_is_measured_from():
    rx = ReceiverModel.ideal()
    beacon = BeaconEmitter(1, 0.1, 1.0, 0.0, '1')
    # Turret 10 cm ahead of base_link: the beacon is exactly at 90 deg (from base_link: 84.3).
    windows = find_windows([beacon], (0.0, 0.0, 0.0), 0.0, 62_400.0, timing=TIMING, receiver=rx,
                           mount=(0.1, 0.0, 0.0))
    assert len(windows) == 1
    assert math.degrees(windows[0].bearing) == pytest.approx(90.0, abs=1e-9)
    mid = 0.5 * (windows[0].rise_count + windows[0].fall_count) - TIMING.zero_count
    assert mid * TICK_DEG == pytest.approx(90.0, abs=1e-6)
    assert windows[0].distance_m == pytest.approx(1.0)


def test_trajectory_and_model_validation():
    tr = Trajectory([0.0, 1.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.5])
    x, y, yaw = tr(np.array([2.0, -1.0]))
    assert x.tolist() == [2.0, -1.0] and yaw.tolist() == [1.0, -0.5]
    with pytest.raises(ValueError, match='strictly increasing'):
        Trajectory([0.0, 0.0], [0, 0], [0, 0], [0, 0])
    with pytest.raises(ValueError, match='threshold_w_m2'):
        ReceiverModel(threshold_w_m2=0.0)
    with pytest.raises(ValueError, match='edge_sigma_s'):
        ReceiverModel(edge_sigma_s=-1.0)
    with pytest.raises(ValueError, match='code'):
        BeaconEmitter(1, 0.0, 0.0, code='12')
    with pytest.raises(ValueError, match='ticks_per_turn'):
        TurretTiming(ticks_per_turn=100.5)
