"""interfaces_py.planar: the one angle convention and the SE(2) algebra every package uses."""

import math

import numpy as np
import pytest

from interfaces_py.planar import compose, inverse, mount_point, relative, wrap_angle


def test_wrap_angle_is_minus_pi_exclusive_pi_inclusive_for_scalars_and_arrays():
    for a, w in ((math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi),
                 (0.0, 0.0), (2 * math.pi + 0.1, 0.1), (-0.1, -0.1)):
        assert wrap_angle(a) == pytest.approx(w, abs=1e-12)
    a = np.linspace(-20.0, 20.0, 4001)
    w = wrap_angle(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert np.array_equal(w, [wrap_angle(float(x)) for x in a])     # one convention, both paths


def test_compose_inverse_relative_agree_for_one_pose_and_for_arrays():
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-4, 4, 50)])
    q = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-4, 4, 50)])
    d = relative(p, q)
    assert np.allclose(compose(p, d)[:, :2], q[:, :2])
    assert np.allclose(np.cos(compose(p, d)[:, 2] - q[:, 2]), 1.0)
    assert np.allclose(compose(p, inverse(p)), 0.0, atol=1e-12)
    for k in range(5):          # the float fast path gives the array path's numbers
        assert np.allclose(relative(p[k], q[k]), d[k], atol=1e-12)
        assert np.allclose(compose(p[k], d[k]), compose(p, d)[k], atol=1e-12)


def test_mount_point_is_the_rotated_offset_and_its_heading_derivative():
    # A turret 10 cm ahead and 2 cm left of base_link, base_link at (1, 2) facing +y: the
    # turret is at (1 - 0.02, 2 + 0.1); turning left moves it towards -x.
    px, py, dx, dy = mount_point(1.0, 2.0, math.pi / 2, 0.1, 0.02)
    assert (px, py) == pytest.approx((0.98, 2.1)) and (dx, dy) == pytest.approx((-0.1, -0.02))
    rng = np.random.default_rng(5)
    for x, y, th, ox, oy in rng.uniform(-3, 3, (20, 5)).tolist():
        p = mount_point(x, y, th, ox, oy)
        # a point mounted on the body, seen through a rotation of the frame by θ (complex form)
        e = complex(x, y) + complex(math.cos(th), math.sin(th)) * complex(ox, oy)
        assert p[:2] == pytest.approx((e.real, e.imag), abs=1e-12)
        h = 1e-6                                     # the derivative: a central difference
        a, b = mount_point(x, y, th + h, ox, oy), mount_point(x, y, th - h, ox, oy)
        assert p[2:] == pytest.approx(((a[0] - b[0]) / (2 * h), (a[1] - b[1]) / (2 * h)),
                                      abs=1e-8)
    # arrays broadcast, with the scalar path's numbers
    th = rng.uniform(-3, 3, 7)
    arr = mount_point(np.zeros(7), 1.0, th, 0.3, -0.2)
    for k in range(7):
        assert np.allclose([v[k] for v in arr], mount_point(0.0, 1.0, float(th[k]), 0.3, -0.2),
                           atol=1e-15)
