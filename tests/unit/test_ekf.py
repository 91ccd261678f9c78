"""EKF on (x, y, θ) (localization.ekf, filterpy 2.0.0) and the odometry model (motion)."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from localization.ekf import PoseEKF, chi2_threshold, range_difference_model
from localization.bearing_ls import bearing_model
from interfaces_py.planar import compose, inverse, relative
from localization.motion import OdometryNoise

BEACONS = np.array([[-0.05, -0.05], [-0.05, 2.05], [3.05, 1.0], [1.5, 2.05]])
RECEIVERS = np.array([[0.0, 0.0, 2.5], [3.0, 0.0, 2.5], [3.0, 2.0, 2.5], [0.0, 2.0, 2.5],
                      [1.5, 1.0, 2.5]])  # the last one is the main (reference) receiver
TURRET = np.array([0.05, 0.02, 0.01])
EMITTER = np.array([-0.05, 0.0, 0.4])
NOISE = OdometryNoise(alpha1=2e-4, alpha2=1e-4, alpha3=1e-4, alpha4=1e-5, alpha5=1e-5,
                      q_xy=1e-8, q_theta=1e-8)


def bearing_of(pose, beacon, offset):
    s = compose(pose, offset)
    return math.atan2(beacon[1] - s[1], beacon[0] - s[0]) - s[2]


# ------------------------------------------------------------------ motion model
def test_relative_and_compose_are_inverse():
    rng = np.random.default_rng(0)
    for _ in range(100):
        a = rng.uniform(-3, 3, 3)
        b = rng.uniform(-3, 3, 3)
        np.testing.assert_allclose(compose(a, relative(a, b)), b, atol=1e-12)
        np.testing.assert_allclose(compose(a, inverse(a)), 0.0, atol=1e-12)


def test_noise_is_motion_proportional_and_split_invariant():
    inc = np.array([0.2, 0.01, 0.1])
    C = NOISE.increment_covariance(inc, 0.0)
    C2 = NOISE.increment_covariance(inc / 2, 0.0) * 2  # same motion in two halves
    np.testing.assert_allclose(C, C2, rtol=1e-12)
    # hand-computed heading variance: α1·|Δθ| + α2·|Δs|
    assert C[2, 2] == pytest.approx(2e-4 * 0.1 + 1e-4 * math.hypot(0.2, 0.01), rel=1e-12)
    # along-track + cross-track = trace of the xy block
    ds = math.hypot(0.2, 0.01)
    assert C[0, 0] + C[1, 1] == pytest.approx((1e-4 + 1e-5) * ds + 1e-5 * 0.1, rel=1e-12)
    assert np.all(NOISE.increment_covariance(np.zeros(3), 1.0) == np.diag([1e-8, 1e-8, 1e-8]))
    with pytest.raises(ValueError, match='alpha3'):
        OdometryNoise(alpha3=-1.0)


# ------------------------------------------------------------------ Jacobians
def test_measurement_jacobians_match_finite_differences():
    pose = np.array([1.1, 0.7, 2.9])
    _, J = bearing_model(pose, BEACONS, TURRET)
    _, Jr = range_difference_model(pose, RECEIVERS[:4], RECEIVERS[4], EMITTER)
    eps = 1e-7
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = eps
        hp, _ = bearing_model(pose + dp, BEACONS, TURRET)
        hm, _ = bearing_model(pose - dp, BEACONS, TURRET)
        dh = np.remainder(hp - hm + math.pi, 2 * math.pi) - math.pi
        np.testing.assert_allclose(dh / (2 * eps), J[:, k], atol=1e-6)
        rp, _ = range_difference_model(pose + dp, RECEIVERS[:4], RECEIVERS[4], EMITTER)
        rm, _ = range_difference_model(pose - dp, RECEIVERS[:4], RECEIVERS[4], EMITTER)
        np.testing.assert_allclose((rp - rm) / (2 * eps), Jr[:, k], atol=1e-6)


# ------------------------------------------------------------------ predict / update
def test_predict_composes_and_propagates_covariance():
    ekf = PoseEKF(NOISE)
    ekf.initialise([1.0, 2.0, 0.5], np.diag([1e-4, 2e-4, 1e-3]))
    inc = np.array([0.1, 0.0, 0.05])
    ekf.predict(inc, 0.1)
    np.testing.assert_allclose(ekf.x, compose([1.0, 2.0, 0.5], inc), atol=1e-15)
    # F P Fᵀ + G Σ Gᵀ by hand: F = [[1,0,−s·dx],[0,1,c·dx],[0,0,1]], G = R(θ) ⊕ 1
    c, s = math.cos(0.5), math.sin(0.5)
    F = np.array([[1, 0, -s * 0.1], [0, 1, c * 0.1], [0, 0, 1]])
    G = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    P = F @ np.diag([1e-4, 2e-4, 1e-3]) @ F.T + G @ NOISE.increment_covariance(inc, 0.1) @ G.T
    np.testing.assert_allclose(ekf.P, P, rtol=1e-12)


def test_bearing_update_wraps_the_residual():
    ekf = PoseEKF(NOISE)
    pose = np.array([1.5, 1.1, math.pi - 1e-3])  # heading across ±π
    ekf.initialise(pose, np.diag([1e-4, 1e-4, 1e-4]))
    beacon = np.array([-0.05, 1.1 + 0.003])  # straight behind the heading flip: bearing ≈ 0/2π
    z = bearing_of(pose, beacon, np.zeros(3)) % (2 * math.pi)
    res = ekf.update_bearing(beacon, z + 1e-4, 1e-6)
    assert res.accepted and abs(res.innovation[0]) < 1e-3
    assert abs(math.remainder(ekf.x[2] - pose[2], 2 * math.pi)) < 1e-3
    assert -math.pi < ekf.x[2] <= math.pi


def test_predict_equals_filterpy_predict():
    """predict's float path gives filterpy's predict (x ⊕ u, F·P·Fᵀ + G·Σ·Gᵀ) to 1e-12."""
    from localization.ekf import _SE2ExtendedKalmanFilter
    from interfaces_py.planar import compose_jacobians

    rng = np.random.default_rng(15)
    for _ in range(300):
        pose = np.array([rng.uniform(-1, 4), rng.uniform(-1, 3), rng.uniform(-math.pi, math.pi)])
        A = rng.normal(0.0, 1.0, (3, 3)) * rng.uniform(1e-3, 0.3, 3)
        P = A @ A.T + 1e-8 * np.eye(3)
        inc = rng.normal(0.0, [0.05, 0.01, 0.2]) * (rng.uniform() < 0.9)
        dt = rng.uniform(0.0, 0.1)
        ekf = PoseEKF(NOISE)
        ekf.initialise(pose, P)
        ekf.predict(inc, dt)
        ref = _SE2ExtendedKalmanFilter(dim_x=3, dim_z=1)
        ref.x = ekf.kf.x.copy()
        ref.x[:, 0] = [pose[0], pose[1], math.remainder(pose[2], 2 * math.pi)]
        ref.P = P.copy()
        F, G = compose_jacobians(ref.x.reshape(3), inc)
        ref.F = F
        ref.Q = G @ NOISE.increment_covariance(inc, dt) @ G.T
        ref.predict(u=inc)
        np.testing.assert_allclose(ekf.x[:2], ref.x[:2, 0], rtol=0, atol=1e-12)
        assert abs(math.remainder(ekf.x[2] - ref.x[2, 0], 2 * math.pi)) <= 1e-12
        assert np.all(np.abs(ekf.P - ref.P) <= 1e-12 * np.max(np.abs(ref.P)))
        assert np.all(np.abs(ekf.P - ekf.P.T) <= 1e-14 * np.max(np.abs(ekf.P)))


def test_bearing_update_equals_filterpy_update():
    """update_bearing's hand-written scalar path gives filterpy's ExtendedKalmanFilter.update
    (Joseph form, wrapped residual), as the module used before, to 1e-12 on random cases."""
    from filterpy.kalman import ExtendedKalmanFilter

    rng = np.random.default_rng(14)
    checked = 0
    for _ in range(300):
        pose = np.array([rng.uniform(-1, 4), rng.uniform(-1, 3), rng.uniform(-math.pi, math.pi)])
        A = rng.normal(0.0, 1.0, (3, 3)) * rng.uniform(1e-3, 0.3, 3)
        P = A @ A.T + 1e-8 * np.eye(3)
        beacon = rng.uniform(-1, 4, 2)
        offset = rng.uniform(-0.1, 0.1, 3) if rng.uniform() < 0.8 else np.zeros(3)
        var = 10.0 ** rng.uniform(-8, -2)
        h, J = bearing_model(pose, beacon[None, :], offset)
        z = float(h[0]) + rng.normal(0.0, 3.0 * math.sqrt(var + (J @ P @ J.T).item()))
        if rng.uniform() < 0.3:
            z += 2.0 * math.pi * rng.integers(-2, 3)  # the residual must be wrapped
        ekf = PoseEKF(NOISE)
        ekf.initialise(pose, P)
        res = ekf.update_bearing(beacon, z, var, offset, gate=math.inf)
        ref = ExtendedKalmanFilter(dim_x=3, dim_z=1)
        ref.x = pose.reshape(3, 1).copy()
        ref.x[2, 0] = math.remainder(pose[2], 2 * math.pi)
        ref.P = P.copy()
        ref.update(np.array([[z]]), HJacobian=lambda _x: J, Hx=lambda _x: h.reshape(1, 1),
                   R=np.array([[var]]),
                   residual=lambda a, b: np.remainder(a - b + math.pi, 2 * math.pi) - math.pi)
        assert res.accepted
        assert abs(res.innovation[0] - float(ref.y[0, 0])) <= 1e-12
        assert res.d2 == pytest.approx(float(ref.y[0, 0]) ** 2 / float(ref.S[0, 0]), rel=1e-12)
        np.testing.assert_allclose(ekf.x[:2], ref.x[:2, 0], rtol=0, atol=1e-12)
        assert abs(math.remainder(ekf.x[2] - ref.x[2, 0], 2 * math.pi)) <= 1e-12
        assert -math.pi < ekf.x[2] <= math.pi
        scale = np.sqrt(np.outer(np.diag(ref.P), np.diag(ref.P)))
        assert np.all(np.abs(ekf.P - ref.P) <= 1e-12 * (scale + np.max(np.abs(P))))
        checked += 1
    assert checked == 300


def test_range_difference_update_equals_filterpy_update():
    """update_range_differences' float path gives filterpy's ExtendedKalmanFilter.update
    (Joseph form, K through S⁻¹), as the module used before, to 1e-12 on random cases (random
    poses, covariances, 2-4 pairs, common-reference and general R)."""
    from filterpy.kalman import ExtendedKalmanFilter

    rng = np.random.default_rng(15)
    for _ in range(200):
        pose = np.array([rng.uniform(-1, 4), rng.uniform(-1, 3), rng.uniform(-math.pi, math.pi)])
        A = rng.normal(0.0, 1.0, (3, 3)) * rng.uniform(1e-3, 0.3, 3)
        P = A @ A.T + 1e-8 * np.eye(3)
        n = int(rng.integers(2, 5))
        rx = RECEIVERS[rng.permutation(4)[:n]] + rng.uniform(-0.2, 0.2, (n, 3))
        offset = rng.uniform(-0.1, 0.1, 3) + [0.0, 0.0, 0.3]
        if rng.uniform() < 0.5:
            R = np.diag(10.0 ** rng.uniform(-6, -3, n)) + 10.0 ** rng.uniform(-6, -3)
        else:
            B = rng.normal(0.0, 1e-2, (n, n))
            R = B @ B.T + 1e-6 * np.eye(n)
        h, J = range_difference_model(pose, rx, RECEIVERS[4], offset)
        z = h + rng.multivariate_normal(np.zeros(n), R + J @ P @ J.T)
        ekf = PoseEKF(NOISE)
        ekf.initialise(pose, P)
        res = ekf.update_range_differences(rx, RECEIVERS[4], z, R, offset, gate=math.inf)
        ref = ExtendedKalmanFilter(dim_x=3, dim_z=n)
        ref.x = pose.reshape(3, 1).copy()
        ref.x[2, 0] = math.remainder(pose[2], 2 * math.pi)
        ref.P = P.copy()
        ref.update(z.reshape(-1, 1), HJacobian=lambda _x: J, Hx=lambda _x: h.reshape(-1, 1),
                   R=R)
        assert res.accepted and res.dof == n
        np.testing.assert_allclose(res.innovation, ref.y[:, 0], rtol=0, atol=1e-12)
        nu = ref.y[:, 0]
        assert res.d2 == pytest.approx(float(nu @ np.linalg.solve(ref.S, nu)), rel=1e-12)
        np.testing.assert_allclose(ekf.x[:2], ref.x[:2, 0], rtol=0, atol=1e-12)
        assert abs(math.remainder(ekf.x[2] - ref.x[2, 0], 2 * math.pi)) <= 1e-12
        scale = np.sqrt(np.outer(np.diag(ref.P), np.diag(ref.P)))
        assert np.all(np.abs(ekf.P - ref.P) <= 1e-12 * (scale + np.max(np.abs(P))))


def test_gating_rejects_outliers_and_reports_d2():
    ekf = PoseEKF(NOISE, gate_probability=0.999)
    pose = np.array([1.0, 1.0, 0.2])
    P = np.diag([1e-4, 1e-4, 1e-4])
    ekf.initialise(pose, P)
    h, J = bearing_model(pose, BEACONS[2:3], TURRET)
    S = float((J @ P @ J.T)[0, 0]) + 1e-6
    x_before, P_before = ekf.x, ekf.P
    res = ekf.update_bearing(BEACONS[2], h[0] + 0.2, 1e-6, TURRET)  # a reflection: 0.2 rad off
    assert not res.accepted
    assert res.d2 == pytest.approx(0.2 ** 2 / S, rel=1e-9)
    assert res.threshold == pytest.approx(10.8276, rel=1e-4)  # χ²₁ at 0.999
    np.testing.assert_array_equal(ekf.x, x_before)  # untouched
    np.testing.assert_array_equal(ekf.P, P_before)
    ok = ekf.update_bearing(BEACONS[2], h[0] + 2e-3, 1e-6, TURRET)
    assert ok.accepted and ok.d2 == pytest.approx(4e-6 / S, rel=1e-9)
    # explicit gate overrides the probability
    assert not ekf.update_bearing(BEACONS[2], h[0] + 2e-3, 1e-6, TURRET, gate=1e-6).accepted
    assert chi2_threshold(0.999, 4) == pytest.approx(chi2.ppf(0.999, 4))


def test_range_difference_update_is_joint_with_full_covariance():
    ekf = PoseEKF(NOISE)
    pose = np.array([1.2, 0.9, 0.4])
    P = np.diag([4e-4, 4e-4, 1e-4])
    ekf.initialise(pose, P)
    h, J = range_difference_model(pose, RECEIVERS[:4], RECEIVERS[4], EMITTER)
    R = 1e-4 * (np.eye(4) + np.ones((4, 4)))
    nu = np.array([0.01, -0.005, 0.0, 0.004])
    res = ekf.update_range_differences(RECEIVERS[:4], RECEIVERS[4], h + nu, R, EMITTER)
    S = J @ P @ J.T + R
    assert res.accepted and res.dof == 4
    assert res.d2 == pytest.approx(float(nu @ np.linalg.solve(S, nu)), rel=1e-9)
    K = P @ J.T @ np.linalg.inv(S)
    np.testing.assert_allclose(ekf.x, pose + K @ nu, atol=1e-12)
    # NaN entries are dropped together with their rows/columns of R
    ekf.initialise(pose, P)
    d = h + nu
    d[1] = np.nan
    res = ekf.update_range_differences(RECEIVERS[:4], RECEIVERS[4], d, R, EMITTER)
    assert res.dof == 3
    with pytest.raises(ValueError, match='R'):
        ekf.update_range_differences(RECEIVERS[:4], RECEIVERS[4], h, np.eye(3), EMITTER)
    # a gross outlier (multipath: 30 cm) is gated out
    ekf.initialise(pose, P)
    bad = ekf.update_range_differences(RECEIVERS[:4], RECEIVERS[4], h + [0.3, 0, 0, 0], R,
                                       EMITTER)
    assert not bad.accepted and bad.d2 > bad.threshold


# ------------------------------------------------------------------ consistency
def test_nees_monte_carlo_within_95_percent_band():
    """Monte Carlo (M = 30 runs, 6 s each): a robot on a circle, noisy odometry at 50 Hz drawn
    from the filter's own noise model, one bearing (σ = 1 mrad) per step cycling through the
    beacons and a range-difference batch (σ = 1 cm per range, common reference) every 5th step.
    The per-step average NEES over the runs must lie in the two-sided 95 % band of χ²(3M)/M; at
    5 % false alarms per step (if independent) ≥ 90 % of the steps inside is ~4σ of a binomial
    (300 steps: expected 285 ± 3.8), and the overall mean must be inside the band too."""
    rng = np.random.default_rng(42)
    m, steps, dt = 30, 300, 0.02
    sb, sr = 1e-3, 0.01
    v, w = 0.5, 1.0
    nees = np.empty((m, steps))
    R = sr ** 2 * (np.eye(4) + np.ones((4, 4)))
    P0 = np.diag([1e-4, 1e-4, 1e-4])
    for run in range(m):
        truth = np.array([1.5, 0.5, 0.0])
        ekf = PoseEKF(NOISE)
        ekf.initialise(truth + rng.multivariate_normal(np.zeros(3), P0), P0)
        for k in range(steps):
            inc = np.array([v * dt, 0.0, w * dt])
            truth = compose(truth, inc)
            ekf.predict(NOISE.sample(inc, dt, rng), dt)
            j = k % len(BEACONS)
            z = bearing_of(truth, BEACONS[j], TURRET) + rng.normal(0, sb)
            ekf.update_bearing(BEACONS[j], z, sb ** 2, TURRET, gate=1e9)
            if k % 5 == 0:
                e = compose(truth, [EMITTER[0], EMITTER[1], 0.0])
                rho = np.linalg.norm(RECEIVERS - [e[0], e[1], EMITTER[2]], axis=1)
                rho = rho + rng.normal(0, sr, 5)
                ekf.update_range_differences(RECEIVERS[:4], RECEIVERS[4], rho[:4] - rho[4], R,
                                             EMITTER, gate=1e9)
            err = ekf.x - truth
            err[2] = math.remainder(err[2], 2 * math.pi)
            nees[run, k] = err @ np.linalg.solve(ekf.P, err)
    anees = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * m) / m
    inside = np.mean((anees > lo) & (anees < hi))
    print(f"NEES: {inside:.3f} of steps inside [{lo:.2f}, {hi:.2f}], mean {anees.mean():.3f}")
    assert inside >= 0.90, (inside, anees.mean())
    assert lo < anees.mean() < hi
