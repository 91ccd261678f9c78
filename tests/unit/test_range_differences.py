"""The one IR-LPS range-difference model (filter, TDOA fix, bound): values against the distances
written out with numpy, gradients against central differences, the mount's chain rule against
the pose's finite differences, and the emitter-at-a-receiver refusal."""

import math

import numpy as np
import pytest

from interfaces_py.planar import mount_point
from localization.range_differences import (EmitterAtReceiverError,
                                            mounted_range_differences, range_differences)

RNG = np.random.default_rng(20261215)


def _case():
    receivers = RNG.uniform([-1, -1, 2.5], [4, 3, 3.2], (5, 3))
    ref = RNG.uniform([-1, -1, 2.5], [4, 3, 3.2], 3)
    e = RNG.uniform([0, 0, 0.3], [3, 2, 0.6], 3)
    return receivers, ref, e


@pytest.mark.parametrize('case', range(20))
def test_values_and_gradient(case):
    receivers, ref, e = _case()
    h, grad = range_differences(*e.tolist(), receivers.tolist(), ref.tolist())
    expected = np.linalg.norm(e - receivers, axis=1) - np.linalg.norm(e - ref)
    np.testing.assert_allclose(h, expected, rtol=0, atol=1e-12)
    step = 1e-6
    for axis in (0, 1):
        d = np.zeros(3)
        d[axis] = step
        hp, _ = range_differences(*(e + d).tolist(), receivers.tolist(), ref.tolist())
        hm, _ = range_differences(*(e - d).tolist(), receivers.tolist(), ref.tolist())
        numeric = (np.array(hp) - np.array(hm)) / (2 * step)
        np.testing.assert_allclose([g[axis] for g in grad], numeric, rtol=0, atol=1e-8)


@pytest.mark.parametrize('case', range(10))
def test_mounted_rows_are_the_pose_jacobian(case):
    receivers, ref, _ = _case()
    pose = RNG.uniform([0, 0, -math.pi], [3, 2, math.pi])
    ox, oy, oz = RNG.uniform(-0.2, 0.2), RNG.uniform(-0.2, 0.2), 0.5

    def h_at(p):
        ex, ey, dex, dey = mount_point(*p.tolist(), ox, oy)
        return np.array(mounted_range_differences(ex, ey, dex, dey, oz, receivers.tolist(),
                                                  ref.tolist())[0])

    ex, ey, dex, dey = mount_point(*pose.tolist(), ox, oy)
    _, J = mounted_range_differences(ex, ey, dex, dey, oz, receivers.tolist(), ref.tolist())
    step = 1e-6
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = step
        numeric = (h_at(pose + d) - h_at(pose - d)) / (2 * step)
        np.testing.assert_allclose([row[axis] for row in J], numeric, rtol=0, atol=1e-8)


def test_an_emitter_at_a_receiver_is_refused():
    receivers, ref, _ = _case()
    with pytest.raises(EmitterAtReceiverError):
        range_differences(*ref.tolist(), receivers.tolist(), ref.tolist())
    with pytest.raises(EmitterAtReceiverError):
        range_differences(*receivers[2].tolist(), receivers.tolist(), ref.tolist())
    assert issubclass(EmitterAtReceiverError, ValueError)
