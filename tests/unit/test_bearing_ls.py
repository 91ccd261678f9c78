"""Bearing least squares (localization.bearing_ls): Gauss–Newton on wrapped residuals."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from localization import bearing_ls as bl
from localization.motion import compose
from localization.triangulation import UndeterminedPoseError, total

TABLE_BEACONS = np.array([[-0.05, -0.05], [-0.05, 2.05], [3.05, 1.0], [1.5, 2.05], [1.5, -0.05],
                          [3.05, 2.05]])


def true_bearings(pose, beacons, offsets):
    """Bearings [0, 2π) measured by a sensor at pose ⊕ offset (noise-free)."""
    o = np.broadcast_to(np.asarray(offsets, dtype=float), (len(beacons), 3))
    s = compose(np.asarray(pose, dtype=float)[None, :], o)
    return np.remainder(np.arctan2(beacons[:, 1] - s[:, 1], beacons[:, 0] - s[:, 0]) - s[:, 2],
                        2 * math.pi)


def ang_err(a, b):
    return abs(math.remainder(a - b, 2 * math.pi))


@pytest.mark.parametrize('n', [3, 4, 5, 6])
def test_noise_free_exact_with_turret_offset(n):
    rng = np.random.default_rng(n)
    off = np.array([0.06, -0.03, 0.05])
    for _ in range(50):
        pose = np.array([rng.uniform(0.3, 2.7), rng.uniform(0.3, 1.7), rng.uniform(-3, 3)])
        b = TABLE_BEACONS[:n]
        z = true_bearings(pose, b, off)
        fix = bl.solve(b, z, 1e-6, off)
        assert np.hypot(*(fix.pose[:2] - pose[:2])) < 1e-9
        assert ang_err(fix.pose[2], pose[2]) < 1e-9
        assert fix.dof == n - 3
        assert fix.chi2 < 1e-12


def test_three_bearings_without_offset_equal_total():
    b = TABLE_BEACONS[:3]
    rng = np.random.default_rng(7)
    pose = np.array([1.2, 0.8, 0.4])
    z = true_bearings(pose, b, np.zeros(3)) + rng.normal(0, 1e-3, 3)
    fix = bl.solve(b, z, 1e-6)
    x, y, th = total(b, z)
    # 3 bearings, 3 unknowns: the least-squares solution solves the equations exactly, like ToTal
    assert np.allclose(fix.pose[:2], [x, y], atol=1e-10)
    assert ang_err(fix.pose[2], th) < 1e-10
    assert fix.chi2 < 1e-16


def test_start_is_best_conditioned_triple():
    b = TABLE_BEACONS[:5]
    pose = np.array([1.0, 1.0, 0.2])
    z = true_bearings(pose, b, np.zeros(3))
    start, triple, inv_d = bl.best_triple_start(b, z)
    from localization.triangulation import total_with_reliability
    import itertools
    all_inv = [abs(total_with_reliability(b[list(t)], z[list(t)]).inv_d)
               for t in itertools.combinations(range(5), 3)]
    assert abs(inv_d) == pytest.approx(min(all_inv))
    assert np.allclose(start[:2], pose[:2], atol=1e-9)
    assert len(set(triple)) == 3


def test_motion_compensation_from_odometry_is_exact():
    """The robot drives at 0.5 m/s and turns at 2 rad/s during a 100 ms revolution; each bearing
    is measured at its own instant. With exact odometry (any odom frame) the compensated LS
    returns the exact pose at the reference instant; ignoring the motion costs centimetres."""
    b = TABLE_BEACONS[:5]
    turret = np.array([0.04, 0.02, -0.03])
    v, w = 0.5, 2.0
    start = np.array([1.0, 0.7, 0.3])

    def pose_at(t):  # exact arc
        th = start[2] + w * t
        return np.array([start[0] + v / w * (math.sin(th) - math.sin(start[2])),
                         start[1] - v / w * (math.cos(th) - math.cos(start[2])), th])

    times = np.array([0.012, 0.031, 0.055, 0.074, 0.093])
    z = np.array([true_bearings(pose_at(t), b[i:i + 1], turret)[0] for i, t in enumerate(times)])
    odom_frame = np.array([-3.0, 5.0, 1.1])  # odom = T ⊕ map-motion: arbitrary origin
    odom = np.array([compose(odom_frame, pose_at(t)) for t in times])
    t_ref = times[-1]
    offsets = bl.sensor_offsets(odom, compose(odom_frame, pose_at(t_ref)), turret)
    fix = bl.solve(b, z, (1e-4) ** 2, offsets)
    truth = pose_at(t_ref)
    assert np.hypot(*(fix.pose[:2] - truth[:2])) < 1e-9
    assert ang_err(fix.pose[2], truth[2]) < 1e-9
    naive = bl.solve(b, z, (1e-4) ** 2, turret)
    assert np.hypot(*(naive.pose[:2] - truth[:2])) > 5e-3


def test_sensor_offsets_of_a_static_robot_are_the_turret_offset():
    od = np.tile([0.3, -0.2, 0.5], (4, 1))
    off = bl.sensor_offsets(od, od[0], (0.1, 0.0, 0.2))
    np.testing.assert_allclose(off, np.tile([0.1, 0.0, 0.2], (4, 1)), atol=1e-15)


def test_covariance_is_consistent_monte_carlo():
    """NEES of 2000 independent noisy fixes: mean within the 99 % band of χ²(3·2000)/2000."""
    rng = np.random.default_rng(11)
    b = TABLE_BEACONS[:5]
    off = np.array([0.03, 0.0, 0.0])
    pose = np.array([2.0, 0.6, -1.0])
    sig = np.radians([0.05, 0.1, 0.05, 0.2, 0.08])
    z0 = true_bearings(pose, b, off)
    m = 2000
    nees = np.empty(m)
    chis = np.empty(m)
    for k in range(m):
        fix = bl.solve(b, z0 + rng.normal(0, sig), sig ** 2, off)
        e = fix.pose - pose
        e[2] = math.remainder(e[2], 2 * math.pi)
        nees[k] = e @ np.linalg.solve(fix.cov, e)
        chis[k] = fix.chi2
    lo, hi = chi2.ppf([0.005, 0.995], 3 * m) / m
    assert lo < nees.mean() < hi
    lo2, hi2 = chi2.ppf([0.005, 0.995], 2 * m) / m  # residual χ² has N − 3 = 2 dof
    assert lo2 < chis.mean() < hi2


def test_bearings_across_zero_are_wrapped():
    b = np.array([[3.0, 1.0], [0.0, 2.0], [0.0, 0.0], [3.0, 1.2]])
    pose = np.array([1.5, 1.1, 0.0])  # beacons at ±small bearings either side of 0 / 2π
    z = true_bearings(pose, b, np.zeros(3))
    assert z[0] > 6.0 and z[3] < 0.3
    z = z + np.array([2e-4, -1e-4, 1e-4, -2e-4])
    fix = bl.solve(b, z, 1e-8)
    assert np.all(np.abs(fix.residuals) < 1e-3)
    assert np.hypot(*(fix.pose[:2] - pose[:2])) < 1e-3


def test_weights_follow_the_variances():
    """A bearing with a huge variance barely influences the solution."""
    b = TABLE_BEACONS[:5]
    pose = np.array([1.4, 1.2, 0.7])
    z = true_bearings(pose, b, np.zeros(3))
    zb = z.copy()
    zb[4] += 0.05  # a 3° error on beacon 5
    var = np.full(5, 1e-8)
    good = bl.solve(b, zb, np.where(np.arange(5) == 4, 1.0, var))
    bad = bl.solve(b, zb, var)
    assert np.hypot(*(good.pose[:2] - pose[:2])) < 1e-5
    assert np.hypot(*(bad.pose[:2] - pose[:2])) > 1e-3


def test_errors():
    b = TABLE_BEACONS[:3]
    with pytest.raises(ValueError, match='at least 3'):
        bl.solve(b[:2], [0.1, 0.2], 1e-6)
    with pytest.raises(ValueError, match='variances'):
        bl.solve(b, [0.1, 0.2, 0.3], [1e-6, 0.0, 1e-6])
    with pytest.raises(ValueError, match='bearings'):
        bl.solve(b, [0.1, 0.2], 1e-6)
    with pytest.raises(ValueError, match='offsets'):
        bl.solve(b, [0.1, 0.2, 0.3], 1e-6, np.zeros((2, 3)))
    # robot on the circle through the three beacons: undetermined
    c = np.array([[0.0, 1.0], [-math.sqrt(3) / 2, -0.5], [math.sqrt(3) / 2, -0.5]])
    z = true_bearings(np.array([math.cos(0.3), math.sin(0.3), 0.0]), c, np.zeros(3))
    with pytest.raises(UndeterminedPoseError):
        bl.solve(c, z, 1e-6)
