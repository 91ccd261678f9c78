"""Cramér–Rao bounds (localization.bounds): the information of each measurement is that of the
filter's own models, the posterior bound is the recursion of Tichavský et al. and the EKF reaches
it on data drawn from those models (Monte Carlo), the bound's odometry noise is the simulator's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.bounds import (BearingRecord, PosteriorBound, RangeDifferenceRecord,
                                 bearing_information, bearing_information_grid, bound_along_run,
                                 position_std, position_std_known_heading,
                                 range_difference_covariance, range_difference_information,
                                 range_difference_information_grid, true_odometry_noise)
from localization.bearing_ls import bearing_model
from localization.ekf import PoseEKF, range_difference_model
from interfaces_py.planar import compose, compose_jacobians, relative
from robot_sim.drive import WheelOdometryErrors as WheelNoise
from robot_sim.drive import WheelOdometry

BEACONS = np.array([[-0.062, -0.062], [-0.062, 2.062], [3.062, 2.062], [3.062, -0.062]])
RECEIVERS = np.array([[0, -0.5, 3], [3, -0.5, 3], [3, 2.5, 3], [0, 2.5, 3], [1.5, 1, 3.0]])
TURRET = (0.05, 0.02, 0.0)
EMITTER = (0.03, -0.04, 0.5)


def test_range_difference_information_is_that_of_the_filter_model():
    pose = (1.2, 0.7, 0.4)
    own = np.array([1e-4, 2e-4, 1.5e-4, 3e-4])
    ref = 0.7e-4
    J = range_difference_information(pose, RECEIVERS[:4], RECEIVERS[4], own, ref, EMITTER)
    _, H = range_difference_model(pose, RECEIVERS[:4], RECEIVERS[4], EMITTER)
    R = np.diag(own) + ref * np.ones((4, 4))
    np.testing.assert_allclose(range_difference_covariance(own, ref), R)
    np.testing.assert_allclose(J, H.T @ np.linalg.inv(R) @ H, rtol=1e-10)
    # The shared reference term matters: independent differences would misstate the bound.
    J_diag = H.T @ np.diag(1 / (own + ref)) @ H
    ratio = np.trace(np.linalg.inv(J_diag[:2, :2])) / np.trace(np.linalg.inv(J[:2, :2]))
    assert abs(ratio - 1.0) > 0.1


def test_grid_forms_equal_the_per_pose_information():
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.2, 0.2], [2.8, 1.8], size=(25, 2))
    heading = 0.7
    var = rng.uniform(5e-7, 2e-6, size=4)
    seen = rng.random((25, 4)) < 0.8
    Jg = bearing_information_grid(pts, heading, BEACONS, np.where(seen, 1 / var, 0.0), TURRET)
    own = rng.uniform(5e-5, 3e-4, size=(25, 5))
    in_batch = rng.random((25, 5)) < 0.8
    main = rng.integers(0, 5, size=25)
    in_batch[np.arange(25), main] = True
    ref_var = rng.uniform(1e-5, 1e-4, size=25)
    w = np.where(in_batch, 1 / own, 0.0)
    w[np.arange(25), main] = 1 / ref_var
    c, s = math.cos(heading), math.sin(heading)
    em = np.column_stack([pts[:, 0] + c * EMITTER[0] - s * EMITTER[1],
                          pts[:, 1] + s * EMITTER[0] + c * EMITTER[1], np.full(25, EMITTER[2])])
    Jr = range_difference_information_grid(em, heading, RECEIVERS, w, EMITTER)
    for m in range(25):
        pose = (pts[m, 0], pts[m, 1], heading)
        np.testing.assert_allclose(
            Jg[m], bearing_information(pose, BEACONS[seen[m]], var[seen[m]], TURRET),
            rtol=1e-9, atol=1e-6)
        others = [i for i in np.flatnonzero(in_batch[m]) if i != main[m]]
        Jm = range_difference_information(pose, RECEIVERS[others], RECEIVERS[main[m]],
                                          own[m, others], ref_var[m], EMITTER)
        np.testing.assert_allclose(Jr[m], Jm, rtol=1e-8, atol=1e-6)


def test_known_heading_std_of_a_centred_emitter():
    own = np.full(4, 1e-4)
    J = range_difference_information((1.5, 0.9, 0.0), RECEIVERS[:4], RECEIVERS[4], own, 5e-5,
                                     (0, 0, 0.5))
    assert math.isinf(position_std(J))              # one batch: no heading at all
    assert 0.005 < position_std_known_heading(J) < 0.05


def test_static_bound_is_the_inverse_of_the_summed_information():
    noise = true_odometry_noise(0.01, 0.01, 0.005)
    pose = np.array([1.0, 0.8, 0.3])
    b = PosteriorBound(noise, pose)
    var = np.full(4, 1e-6)
    J = np.zeros((3, 3))
    for _ in range(10):
        b.predict(np.zeros(3), 0.1)                 # standing still: no process noise
        b.add_bearings(pose, BEACONS, var, TURRET)
        J += bearing_information(pose, BEACONS, var, TURRET)
    np.testing.assert_allclose(b.covariance, np.linalg.inv(J), rtol=1e-6)
    # Ten revolutions: the single-revolution bound over sqrt(10).
    assert b.std()[0] == pytest.approx(position_std(J / 10) / math.sqrt(10), rel=1e-6)


def test_prediction_is_the_motion_model_propagation():
    noise = true_odometry_noise(0.01, 0.02, 0.005)
    P0 = np.diag([1e-4, 2e-4, 3e-4])
    pose, inc = np.array([0.5, 0.2, 1.0]), np.array([0.1, 0.01, 0.2])
    b = PosteriorBound(noise, pose, P0)
    b.predict(inc, 0.2)
    F, G = compose_jacobians(pose, inc)
    np.testing.assert_allclose(b.covariance, F @ P0 @ F.T
                               + G @ noise.increment_covariance(inc, 0.2) @ G.T, rtol=1e-12)
    np.testing.assert_allclose(b.pose, compose(pose, inc))


def test_bound_noise_is_what_the_simulated_base_draws():
    """robot_sim's wheel odometry (variance per metre / per radian) is the noise the bound takes
    from the scenario: no margin, no lateral term."""
    wheel = WheelNoise(linear_std_per_m=0.02, angular_std_per_rad=0.03, angular_std_per_m=0.01)
    rng = np.random.default_rng(0)
    ds, dyaw, n = 0.01, 0.02, 40000
    draws = []
    for _ in range(n):
        odo = WheelOdometry(wheel, rng)
        draws.append(odo.step(ds, dyaw))
    d = np.array(draws)
    C = true_odometry_noise(0.02, 0.03, 0.01).increment_covariance((ds, 0.0, dyaw))
    assert np.var(d[:, 0]) == pytest.approx(C[0, 0], rel=0.04)
    assert np.var(d[:, 1]) == pytest.approx(C[2, 2], rel=0.04)
    assert C[1, 1] == 0.0


def _monte_carlo(scales=(1.0,), runs: int = 60, steps: int = 60,
                 seed: int = 0) -> list[tuple[float, float]]:
    """RMSE of the EKF over the bound, (position, heading) for each of ``scales``, on a turning
    robot whose odometry, bearings and range differences are drawn from the models; the bound is
    computed with the measurement variances times each scale (1: the true bound)."""
    noise = true_odometry_noise(0.01, 0.01, 0.005)
    dt, var = 0.02, 2.5e-5        # bearings 0.29 deg: odometry and IR-LPS both matter
    own, ref = np.array([1e-4, 1.5e-4, 2e-4, 1.2e-4]), 5e-5
    truth = [np.array([1.5, 0.5, 0.0])]
    for _ in range(steps):
        truth.append(compose(truth[-1], np.array([0.5 * dt, 0.0, 0.6 * dt])))
    P0 = np.diag([1e-4, 1e-4, 1e-4])
    rng = np.random.default_rng(seed)
    R = range_difference_covariance(own, ref)
    sq = np.zeros((steps, 3))
    for _ in range(runs):
        ekf = PoseEKF(noise)
        ekf.initialise(truth[0] + rng.multivariate_normal(np.zeros(3), P0), P0)
        for k in range(1, steps + 1):
            ekf.predict(noise.sample(relative(truth[k - 1], truth[k]), dt, rng), dt)
            h, _ = bearing_model(truth[k], BEACONS[k % 4:k % 4 + 1], np.array(TURRET))
            ekf.update_bearing(BEACONS[k % 4], h[0] + rng.normal(0, math.sqrt(var)), var,
                               TURRET, gate=1e12)
            if k % 5 == 0:
                h, _ = range_difference_model(truth[k], RECEIVERS[:4], RECEIVERS[4], EMITTER)
                ekf.update_range_differences(RECEIVERS[:4], RECEIVERS[4],
                                             h + rng.multivariate_normal(np.zeros(4), R), R,
                                             EMITTER, gate=1e12)
            e = ekf.x - truth[k]
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
            sq[k - 1] += e ** 2 / runs
    out = []
    for scale in scales:
        bound = PosteriorBound(noise, truth[0], P0)
        P = []
        for k in range(1, steps + 1):
            bound.predict_to(truth[k], dt)
            bound.add_bearings(truth[k], BEACONS[k % 4:k % 4 + 1], [var * scale], TURRET)
            if k % 5 == 0:
                bound.add_range_differences(truth[k], RECEIVERS[:4], RECEIVERS[4], own * scale,
                                            ref * scale, EMITTER)
            P.append(bound.covariance)
        P = np.array(P)
        out.append((math.sqrt(np.mean(sq[:, 0] + sq[:, 1]) / np.mean(P[:, 0, 0] + P[:, 1, 1])),
                    math.sqrt(np.mean(sq[:, 2]) / np.mean(P[:, 2, 2]))))
    return out


def test_the_ekf_reaches_the_posterior_bound_on_the_models_own_data():
    """60 runs: the ratio is 1 within ±5 % (seeds 0-7 give 0.98-1.05); a ratio below ~0.9 over a
    long run means the bound is wrong, the issue says."""
    (pos, head), (pos_wrong, head_wrong) = _monte_carlo(scales=(1.0, 2.5))
    assert 0.9 <= pos <= 1.1 and 0.9 <= head <= 1.1, (pos, head)
    # The tolerance sees a wrong bound: measurement variances 2.5x too large (a bound ~20 %
    # too high) fall below it.
    assert pos_wrong < 0.9 and head_wrong < 0.9, (pos_wrong, head_wrong)


def test_bound_along_run_steps_the_recursion_at_each_record():
    noise = true_odometry_noise(0.01, 0.01, 0.005)
    t = np.arange(0.0, 1.01, 0.02)
    truth = np.column_stack([t, 0.5 + 0.4 * t, 0.6 + 0.1 * t, 0.2 * t])
    bearings = [BearingRecord(0.1 + 0.025 * k, tuple(BEACONS[k % 4]), 1e-6) for k in range(30)]
    dpoa = [RangeDifferenceRecord(0.15 + 0.1 * k, RECEIVERS[:4], RECEIVERS[4], np.full(4, 1e-4),
                                  5e-5) for k in range(8)]
    queries = [0.05, 0.5, 0.9]
    pos, head = bound_along_run(truth, noise, queries, bearings, dpoa, TURRET, EMITTER)
    assert math.isnan(pos[0]) and math.isnan(head[0])          # before any measurement

    def at(tq):
        return np.array([np.interp(tq, t, truth[:, i]) for i in (1, 2, 3)])
    events = sorted([(b.t, b) for b in bearings] + [(r.t, r) for r in dpoa]
                    + [(q, None) for q in queries[1:]], key=lambda e: e[0])
    b = None
    t_prev = None
    expect = []
    for te, item in events:
        if b is None:
            b = PosteriorBound(noise, at(te))
        else:
            b.predict_to(at(te), te - t_prev)
        t_prev = te
        if item is None:
            expect.append(b.std())
        elif isinstance(item, BearingRecord):
            b.add_bearings(at(te), [item.beacon_xy], [item.variance], TURRET)
        else:
            b.add_range_differences(at(te), item.receivers_xyz, item.ref_xyz, item.variances,
                                    item.reference_variance, EMITTER)
    np.testing.assert_allclose(np.column_stack([pos[1:], head[1:]]), np.array(expect),
                               rtol=1e-9)
