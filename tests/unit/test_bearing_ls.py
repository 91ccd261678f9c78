"""Bearing least squares (localization.bearing_ls): Gauss–Newton on wrapped residuals."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from localization import bearing_ls as bl
from interfaces_py.planar import compose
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


def _reference_solve(b, z, v, o, max_iter=30, tol=1e-12):
    """The solver as it was on numpy arrays (bearing_model, np.linalg): the float fast path must
    give its numbers."""
    w = 1.0 / v
    x, _, _ = bl.best_triple_start(b, z, o)

    def cost_at(p):
        h, J = bl.bearing_model(p, b, o)
        r = np.remainder(z - h + math.pi, 2 * math.pi) - math.pi
        return float(np.sum(w * r * r)), r, J

    def normal(J):
        A = J.T @ (w[:, None] * J)
        if np.linalg.cond(A) > 1e14:
            raise UndeterminedPoseError('singular')
        return A

    cost, r, J = cost_at(x)
    for _ in range(max_iter):
        dx = np.linalg.solve(normal(J), J.T @ (w * r))
        step = 1.0
        for _ in range(30):
            xn = x + step * dx
            xn[2] = math.remainder(xn[2], 2 * math.pi)
            cn, rn, jn = cost_at(xn)
            if cn <= cost * (1.0 + 1e-12) + 1e-300:
                break
            step *= 0.5
        x, cost, r, J = xn, cn, rn, jn
        if np.max(np.abs(step * dx)) < tol or step < 1e-9:
            break
    return x, np.linalg.inv(normal(J)), cost


def test_float_solver_equals_the_numpy_formulation():
    """solve runs on Python floats (Cholesky of the 3 × 3 normal matrix); on well-posed random
    cases (3-15 bearings, per-bearing offsets, noise) it gives the numpy Gauss–Newton's pose,
    covariance and χ² to the precision the cost's flatness allows the stopping rule: the cost
    sees a pose change δ only above δ²/σ² ~ 1e-16·χ², so both stop within ~1e-8·σ·√χ²."""
    rng = np.random.default_rng(21)
    for trial in range(300):
        n = int(rng.integers(3, 16))
        b = rng.uniform(-1.0, 4.0, (n, 2))
        pose = np.array([rng.uniform(0, 3), rng.uniform(0, 2), rng.uniform(-3.1, 3.1)])
        o = rng.uniform(-0.05, 0.05, (n, 3))
        if np.min(np.hypot(*(b - compose(pose, o[0])[:2]).T)) < 0.2:
            continue  # keep the geometry well posed
        sig = 10 ** rng.uniform(-4, -2)
        z = bl.bearing_model(pose, b, o)[0] + rng.normal(0, sig, n)
        v = sig ** 2 * rng.uniform(0.5, 2.0, n)
        try:
            x_ref, cov_ref, chi2_ref = _reference_solve(b, z, v, o)
        except (UndeterminedPoseError, np.linalg.LinAlgError):
            with pytest.raises(UndeterminedPoseError):
                bl.solve(b, z, v, o)
            continue
        fix = bl.solve(b, z, v, o)
        tol = 1e-6 * np.sqrt(np.diag(cov_ref)) * max(1.0, math.sqrt(chi2_ref))
        assert np.all(np.abs(fix.pose[:2] - x_ref[:2]) < tol[:2])
        assert ang_err(fix.pose[2], x_ref[2]) < tol[2]
        sd = np.sqrt(np.outer(np.diag(cov_ref), np.diag(cov_ref)))
        assert np.max(np.abs(fix.cov - cov_ref) / sd) < 1e-8
        assert fix.chi2 == pytest.approx(chi2_ref, rel=1e-8, abs=1e-12)
        assert np.all(np.linalg.eigvalsh(fix.cov) > 0)


def test_badly_scaled_normal_matrix_falls_back_to_numpy():
    """A sensor a few µm from a beacon makes the normal matrix badly scaled (cond ~1e12): the
    cheap bound does not prove it well conditioned, numpy's SVD and LU decide and solve, and
    the covariance stays positive definite."""
    b = TABLE_BEACONS[:5].copy()
    pose = np.array([1.2, 0.8, 0.3])
    b[4] = pose[:2] + [4e-6, -2e-6]
    z = true_bearings(pose, b, np.zeros(3))
    fix = bl.solve(b, z, 1e-6, x0=pose + [1e-7, 0.0, 0.0])
    assert np.hypot(*(fix.pose[:2] - pose[:2])) < 1e-9
    assert np.all(np.linalg.eigvalsh(fix.cov) > 0)


@pytest.mark.parametrize('n', [5, 6, 7])
def test_best_triple_scalar_and_batch_paths_agree(n, monkeypatch):
    """Up to _SCALAR_TRIPLES triples the start loops over the scalar ToTal, above it the batch:
    both choose the same triple and pose."""
    rng = np.random.default_rng(n)
    b = np.vstack([TABLE_BEACONS, [[0.7, 2.05]]])[:n]
    z = true_bearings(np.array([1.3, 0.9, 0.6]), b, np.zeros(3)) + rng.normal(0, 1e-3, n)
    scalar = bl.best_triple_start(b, z)
    monkeypatch.setattr(bl, '_SCALAR_TRIPLES', -1)
    batch = bl.best_triple_start(b, z)
    monkeypatch.setattr(bl, '_SCALAR_TRIPLES', 10 ** 6)
    scalar_all = bl.best_triple_start(b, z)
    for r in (scalar, scalar_all):
        assert r[1] == batch[1]
        np.testing.assert_allclose(r[0][:2], batch[0][:2], rtol=0, atol=1e-12)
        assert ang_err(r[0][2], batch[0][2]) < 1e-12
        assert r[2] == pytest.approx(batch[2], rel=1e-12)
