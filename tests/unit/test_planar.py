"""interfaces_py.planar: the one angle convention and the SE(2) algebra every package uses."""

import math

import numpy as np
import pytest

from interfaces_py.planar import compose, inverse, relative, wrap_angle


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
