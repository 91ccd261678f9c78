"""interfaces_py.pose_history: the one time-indexed pose store (storage, lookup, interpolation,
pruning) and its extrapolation policies (none, the twist arc; the odometry's is in test_fusion)."""

import math

import numpy as np
import pytest

from interfaces_py.pose_history import PoseHistory, TwistPoseHistory


def test_positions_interpolate_and_refuse_old_samples():
    tr = PoseHistory(10.0, angle=None)
    assert tr.at(0.0) is None and tr.last_time == -math.inf and len(tr) == 0
    assert tr.add(0.0, [0.0, 0.0, 0.5])
    assert tr.add(1.0, [1.0, 0.0, 0.5])
    assert not tr.add(1.0, [5.0, 5.0, 5.0])         # same stamp: refused
    assert not tr.add(0.5, [5.0, 5.0, 5.0])         # backwards: refused
    np.testing.assert_allclose(tr.at(0.25), [0.25, 0.0, 0.5])
    assert tr.at(1.0) == (1.0, 0.0, 0.5)             # at a sample: the sample itself
    assert tr.at(1.5) is None and tr.at(-0.1) is None
    t, p = tr.between(0.0, 1.0)                     # strictly inside: none
    assert t.size == 0 and p.shape == (0, 3)
    tr.add(2.0, [1.0, 2.0, 0.5])
    t, p = tr.between(0.5, 2.5)
    np.testing.assert_allclose(t, [1.0, 2.0])
    np.testing.assert_allclose(p[1], [1.0, 2.0, 0.5])
    assert tr.last_time == 2.0 and tr.first_time == 0.0 and len(tr) == 3
    with pytest.raises(ValueError, match='finite'):
        tr.add(3.0, [math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match='2 values, the history holds 3'):
        tr.add(3.0, [1.0, 2.0])
    with pytest.raises(ValueError, match='max_age_s'):
        PoseHistory(0.0)


def test_pruning_keeps_the_last_sample_before_the_horizon():
    tr = PoseHistory(1.0, angle=None)
    for k in range(31):                             # 0.0 .. 3.0 s every 0.1 s
        tr.add(0.1 * k, [0.1 * k, 0.0, 0.5])
    # One sample before (newest - max_age) is kept so that interpolation there works.
    assert tr.at(1.95) is not None and tr.at(1.5) is None
    assert len(tr) == 12
    explicit = PoseHistory(angle=None)              # no max_age: only prune() forgets
    for k in range(31):
        explicit.add(0.1 * k, [0.1 * k])
    explicit.prune(2.05)
    assert explicit.times()[:2] == [2.0, 2.1] and explicit.at(2.05) is not None


def test_continuous_angle_is_unwrapped_and_interpolated_as_np_interp():
    rng = np.random.default_rng(1)
    h = PoseHistory()
    ts = np.cumsum(rng.uniform(0.01, 0.05, 40))
    raw = np.column_stack([rng.uniform(-1, 1, (40, 2)),
                           np.remainder(np.cumsum(rng.uniform(-0.5, 1.5, 40)), 2 * np.pi) - np.pi])
    for t, row in zip(ts, raw):
        h.add(t, row)
    yaw = np.array([r[2] for _, r in h.samples()])
    assert np.all(np.abs(np.diff(yaw)) < math.pi)            # no jump of 2π left
    np.testing.assert_allclose(np.cos(yaw), np.cos(raw[:, 2]), atol=1e-12)
    q = np.concatenate([rng.uniform(ts[0], ts[-1], 200), ts])
    for k, col in enumerate((raw[:, 0], raw[:, 1], yaw)):
        ref = np.interp(q, ts, col)                 # the turret's rounding, kept to the bit
        assert [h.at(t)[k] for t in q.tolist()] == ref.tolist()


def test_wrapped_angle_takes_the_short_arc():
    h = PoseHistory(wrapped=True)
    h.add(0.0, (0.0, 0.0, math.pi - 0.1))
    h.add(1.0, (1.0, 2.0, -math.pi + 0.1))
    mid = h.at(0.5)
    assert mid[:2] == pytest.approx((0.5, 1.0))
    assert abs(math.remainder(mid[2] - math.pi, 2 * math.pi)) < 1e-12
    # along the arc: the heading of the unit vector turned by u times the short arc
    for u in np.linspace(0.0, 1.0, 21).tolist():
        th = h.at(u)[2]
        turned = complex(math.cos(math.pi - 0.1), math.sin(math.pi - 0.1)) * complex(
            math.cos(0.2 * u), math.sin(0.2 * u))
        assert -math.pi < th <= math.pi
        assert abs(complex(math.cos(th), math.sin(th)) - turned) < 1e-12


@pytest.mark.parametrize('wrapped', [False, True])
def test_vectorised_and_scalar_queries_agree_to_the_bit(wrapped):
    rng = np.random.default_rng(2)
    h = PoseHistory(wrapped=wrapped)
    ts = np.cumsum(rng.uniform(0.01, 0.05, 30))
    for t in ts.tolist():
        h.add(t, (*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi)))
    q = np.concatenate([rng.uniform(ts[0] - 0.2, ts[-1] + 0.2, 100), ts]).reshape(2, -1)
    got = h.evaluate(q)
    assert got.shape == (2, q.shape[1], 3)
    want = np.array([[h.state(t)[:3] for t in row] for row in q.tolist()])
    assert np.array_equal(got, want)
    inside = (q >= ts[0]) & (q <= ts[-1])
    assert np.array_equal(got[inside], np.array([h.at(t) for t in q[inside].tolist()]))


def test_state_rate_is_the_slope_and_the_ends_continue_straight():
    h = PoseHistory(angle=None)
    h.add(0.0, (0.0, 1.0))
    assert h.state(5.0) == (0.0, 1.0, 0.0, 0.0)     # one sample: held, at rate zero
    h.add(2.0, (4.0, 1.0))
    h.add(3.0, (4.0, 0.0))
    assert h.state(1.0) == (2.0, 1.0, 2.0, 0.0)
    assert h.state(2.0) == (4.0, 1.0, 0.0, -1.0)    # at a sample: the segment it starts
    assert h.state(3.0) == (4.0, 0.0, 0.0, -1.0)    # the newest: the last segment
    assert h.state(-1.0) == (-2.0, 1.0, 2.0, 0.0)   # outside: straight on
    assert h.state(4.0) == (4.0, -1.0, 0.0, -1.0)
    with pytest.raises(ValueError, match='empty'):
        PoseHistory().state(0.0)


def test_twist_history_interpolates_and_extrapolates_with_the_twist():
    h = TwistPoseHistory()
    h.add(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2))
    # Quarter circle of radius 2/pi after 1 s at 1 m/s and pi/2 rad/s.
    x, y, yaw = h(np.array([1.0]))
    assert (x[0], y[0], yaw[0]) == pytest.approx((2 / math.pi, 2 / math.pi, math.pi / 2))
    assert h.state(1.0)[3:] == pytest.approx((0.0, 1.0, math.pi / 2))   # the arc's velocity
    h.add(1.0, (1.0, 1.0, 3.1))
    h.add(2.0, (2.0, 3.0, -3.1))               # yaw unwrapped: +0.083 rad, not -6.2
    x, y, yaw = h(np.array([0.5, 1.5]))
    assert x.tolist() == pytest.approx([0.5, 1.5]) and y.tolist() == pytest.approx([0.5, 2.0])
    assert yaw[1] == pytest.approx(3.1 + (2 * math.pi - 6.2) / 2)
    x, _, _ = h(np.array([-1.0]))               # before the first sample: held
    assert x[0] == 0.0 and h.state(-1.0) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not h.add(1.5, (9.0, 9.0, 0.0))     # older than the newest: ignored
    assert len(h) == 3 and h.twist == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='finite'):
        h.add(3.0, (float('nan'), 0.0, 0.0))
    with pytest.raises(ValueError, match='finite'):
        h.add(3.0, (0.0, 0.0, 0.0), (0.0, math.inf, 0.0))
    with pytest.raises(ValueError, match='empty'):
        TwistPoseHistory()(np.array([0.0]))
