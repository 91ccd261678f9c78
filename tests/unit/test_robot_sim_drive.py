"""Ground-truth motion and wheel odometry of robot_sim (pure)."""

import math

import numpy as np
import pytest

from robot_sim.drive import (WheelOdometryErrors, PurePursuit, State, WheelOdometry, integrate)


def test_integrate_straight_and_arc():
    s = integrate(State(0.0, 0.0, 0.0), 0.5, 0.0, 2.0)
    assert (s.x, s.y, s.yaw) == pytest.approx((1.0, 0.0, 0.0))
    # Quarter circle of radius 1 m: v = 1, omega = 1, t = pi/2 ends at (1, 1) facing +y.
    s = integrate(State(0.0, 0.0, 0.0), 1.0, 1.0, math.pi / 2)
    assert (s.x, s.y, s.yaw) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-12)


def test_pure_pursuit_follows_the_loop_at_speed():
    wps = [(0.5, 0.5), (2.5, 0.5), (2.5, 1.5), (0.5, 1.5)]
    pp = PurePursuit(wps, 0.5, loop=True)
    st = State(0.5, 0.5, 0.0)
    dt = 0.02
    max_dev = 0.0
    path = []
    for _ in range(int(13.0 / dt)):        # one lap is 6 m: 12 s at 0.5 m/s
        v, w = pp.command(st)
        st = integrate(st, v, w, dt)
        path.append((st.x, st.y))
        # distance to the rectangle outline
        dx = min(abs(st.x - 0.5), abs(st.x - 2.5))
        dy = min(abs(st.y - 0.5), abs(st.y - 1.5))
        max_dev = max(max_dev, min(dx, dy))
    assert max_dev < 0.12                  # corners are rounded, sides are followed
    assert pp.progress > pp.length         # a full lap was completed
    assert np.ptp(np.array(path)[:, 0]) > 1.8


def test_odometry_noise_is_motion_proportional_and_systematic_error_scales():
    ds, steps = 0.01, 100                  # 1 m in 1 cm steps
    finals = []
    for seed in range(300):
        odo = WheelOdometry(WheelOdometryErrors(linear_std_per_m=0.02, angular_std_per_rad=0.0,
                                          angular_std_per_m=0.0), np.random.default_rng(seed))
        for _ in range(steps):
            odo.step(ds, 0.0)
        finals.append(odo.x)
    # After 1 m the random-walk std is linear_std_per_m = 2 cm (300 runs: +-10 % sampling).
    assert np.std(finals) == pytest.approx(0.02, rel=0.15)
    assert np.mean(finals) == pytest.approx(1.0, abs=0.005)
    odo = WheelOdometry(WheelOdometryErrors(0.0, 0.0, 0.0, wheel_radius_error=0.02),
                        np.random.default_rng(0))
    for _ in range(steps):
        odo.step(ds, 0.0)
    assert odo.x == pytest.approx(1.02)


def test_standing_still_adds_no_noise():
    odo = WheelOdometry(WheelOdometryErrors(), np.random.default_rng(1))
    for _ in range(50):
        odo.step(0.0, 0.0)
    assert (odo.x, odo.y, odo.yaw) == (0.0, 0.0, 0.0)
