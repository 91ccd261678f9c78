"""Run-time consistency checks: quiet on a consistent filter, an ERROR with the figures on a
systematic mismatch."""

from __future__ import annotations

import numpy as np
import pytest

from localization.consistency import ERROR, WARN, ConsistencyConfig, ConsistencyMonitor
from localization.motion import OdometryNoise


def _feed_nis(mon, sensor, d2, dof, t0=0.0, rate=40.0):
    for k, (v, n) in enumerate(zip(d2, dof)):
        mon.add_nis(sensor, t0 + k / rate, float(v), int(n))


def test_chi2_distributed_innovations_raise_nothing():
    rng = np.random.default_rng(1)
    mon = ConsistencyMonitor()
    _feed_nis(mon, 'bearing', rng.chisquare(1, 1200), [1] * 1200, rate=400.0)  # 1200 in window
    dof = rng.integers(2, 6, 300)
    _feed_nis(mon, 'range_difference', rng.chisquare(dof), dof, rate=100.0)   # the same 3 s
    values, findings = mon.evaluate(map_ids=[])
    assert not [f for f in findings if f.key.startswith('nis')]
    assert values['nis.bearing.mean'] == pytest.approx(1.0, rel=0.3)
    assert values['nis.bearing.share_above_q95'] < 0.12
    assert values['nis.range_difference.expected_mean'] == pytest.approx(np.mean(dof), rel=0.1)
    assert values['nis.range_difference.mean'] == pytest.approx(np.mean(dof), rel=0.2)


def test_a_model_mismatch_is_an_error_with_the_figures():
    rng = np.random.default_rng(2)
    mon = ConsistencyMonitor()
    # A 3-sigma bias on every bearing (a wrong mounting offset), plus a few gated outliers.
    d2 = (rng.normal(3.0, 1.0, 200)) ** 2
    _feed_nis(mon, 'bearing', d2, [1] * 200)
    _, findings = mon.evaluate(map_ids=[])
    (f,) = [f for f in findings if f.key == 'nis.bearing']
    assert f.level == ERROR and 'mean NIS' in f.message and '5 % expected' in f.message


def test_too_few_samples_say_nothing_and_old_ones_leave_the_window():
    mon = ConsistencyMonitor(ConsistencyConfig(window_s=1.0, min_nis_samples=20))
    _feed_nis(mon, 'bearing', [100.0] * 10, [1] * 10)
    assert not mon.evaluate(map_ids=[])[1]
    _feed_nis(mon, 'bearing', [100.0] * 50, [1] * 50, t0=0.3)
    assert mon.evaluate(map_ids=[])[1]
    _feed_nis(mon, 'bearing', [0.5] * 100, [1] * 100, t0=5.0)     # fixed: the window forgets
    assert not [f for f in mon.evaluate(map_ids=[])[1] if f.key.startswith('nis')]


def test_a_receiver_never_in_the_layout_is_an_error_naming_ids():
    mon = ConsistencyMonitor()
    for k in range(10):
        mon.add_receivers(k * 0.1, [1, 2, 7, 5], [True, True, False, True])
    values, findings = mon.evaluate(map_ids=[], receivers_expected=[1, 2, 3, 4, 5])
    (f,) = findings
    assert f.level == ERROR and f.key == 'receivers.unknown'
    assert 'receiver(s) 7 ' in f.message and 'expected ids 1 2 3 4 5' in f.message
    assert values['receivers_unknown'] == '7'
    # A receiver dropped only sometimes (a glitch) is not systematic.
    mon = ConsistencyMonitor()
    for k in range(10):
        mon.add_receivers(k * 0.1, [1, 7], [True, k != 3])
    assert not mon.evaluate(map_ids=[], receivers_expected=[1, 7])[1]


def test_bearings_of_a_beacon_not_in_the_map_and_unseen_beacons():
    mon = ConsistencyMonitor()
    for k in range(20):
        mon.add_bearings(k * 0.1, [1, 2, 9], [True, True, False])
    values, findings = mon.evaluate(map_ids=[1, 2, 3, 4])
    keys = {f.key: f for f in findings}
    assert keys['beacons.unknown'].level == ERROR and 'id(s) 9 ' in keys['beacons.unknown'].message
    assert keys['beacons.fewer_than_3'].level == WARN
    assert values['beacons_unseen'] == '3 4' and values['beacons_seen'] == '1 2'
    # An id missing from the map for a moment (its beacon node not yet discovered at start-up)
    # is a race: no finding until its bearings span min_unknown_span_s.
    mon = ConsistencyMonitor()
    for k in range(10):
        mon.add_bearings(k * 0.1, [1, 2, 9], [True, True, False])
    assert 'beacons.unknown' not in {f.key for f in mon.evaluate(map_ids=[1, 2, 4])[1]}
    for k in range(10, 16):
        mon.add_bearings(k * 0.1, [1, 2, 9], [True, True, False])
    assert 'beacons.unknown' in {f.key for f in mon.evaluate(map_ids=[1, 2, 4])[1]}


def test_weak_revolution_geometry_is_reported():
    mon = ConsistencyMonitor()
    for k in range(10):
        mon.add_bearings(k * 0.1, [1, 2, 3], [True] * 3)
        mon.add_revolution_fix(k * 0.1, 0.03)
    (f,) = mon.evaluate(map_ids=[1, 2, 3])[1]
    assert f.key == 'beacons.weak_geometry' and f.level == WARN and '30 mm' in f.message
    mon = ConsistencyMonitor()
    for k in range(10):
        mon.add_bearings(k * 0.1, [1, 2, 3], [True] * 3)
        mon.add_revolution_fix(k * 0.1, 0.002)
    assert not mon.evaluate(map_ids=[1, 2, 3])[1]


def test_process_noise_from_the_default_scenario_is_the_former_default():
    n = OdometryNoise.from_wheel_odometry(0.01, 0.01, 0.005)
    assert (n.alpha1, n.alpha2, n.alpha3, n.alpha4, n.alpha5) == pytest.approx(
        (1.5e-4, 3.75e-5, 1.5e-4, 1e-6, 1.5e-6))
    worse = OdometryNoise.from_wheel_odometry(0.03, 0.02, 0.01, wheel_radius_error=-0.01)
    assert worse.alpha3 == pytest.approx(1.5 * (0.03 ** 2 + 0.01 ** 2))
    with pytest.raises(ValueError):
        OdometryNoise.from_wheel_odometry(0.01, 0.01, 0.005, margin=0.5)
