"""Issue 15, numerics: the conversions, the input domain checks and the filter core on any float.

- ``odometry_to_pose2d`` / ``pose_with_covariance_to_pose2d``: any value in any field gives a finite
  planar pose or ``LayoutError`` naming the field; never an OverflowError (the issue's crash: a
  quaternion of 1e300 squared) nor a NaN yaw.
- ``checks.covariance_problem``: refuses by name what is not a covariance (asymmetric, not
  positive definite, non-finite, beyond MAX_VARIANCE) and accepts what the filter can invert.
- ``checks.beacon_record_problems``: a record it accepts is one the turret model can simulate.
- ``FusionCore``: any sequence of inputs with any values never raises (but the documented
  ValueError of set_pose / set_beacon_map) and never leaves a NaN/Inf in the state.

numpy overflow / invalid-value warnings fail these tests.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry

from interfaces_py import layouts
from interfaces_py.checks import (MAX_COORDINATE_M, MAX_VARIANCE, beacon_record_problems,
                                  covariance_problem)
from interfaces_py.conversions import odometry_to_pose2d, pose_with_covariance_to_pose2d
from interfaces_py.errors import LayoutError
from localization.fusion import FusionCore
from localization.motion import OdometryNoise

pytestmark = pytest.mark.filterwarnings('error::RuntimeWarning')
# BEAMS_FUZZ_EXAMPLES=5000 for a longer hunt by hand
N = int(os.environ.get('BEAMS_FUZZ_EXAMPLES', '300'))
SETTINGS = settings(max_examples=N, deadline=None, suppress_health_check=[HealthCheck.too_slow])
any_float = st.floats()


def _pose_msg(cls, values):
    m = cls()
    p, o = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = values[:7]
    m.pose.covariance = list(values[7:]) + [0.0] * (36 - len(values[7:]))
    return m


def test_the_issue_15_quaternion_is_refused_not_an_overflow():
    m = _pose_msg(Odometry, [0.0, 0.0, 0.0, 1e300, 0.0, 0.0, 1.0])
    with pytest.raises(LayoutError, match='norm') as info:
        odometry_to_pose2d(m)
    assert info.value.field == 'pose.pose.orientation'


@SETTINGS
@given(values=st.lists(any_float, min_size=7, max_size=7 + 36),
       cls=st.sampled_from([Odometry, PoseWithCovarianceStamped]))
def test_any_pose_converts_to_a_finite_pose_or_a_named_layout_error(values, cls):
    convert = odometry_to_pose2d if cls is Odometry else pose_with_covariance_to_pose2d
    try:
        p = convert(_pose_msg(cls, values))
    except LayoutError as exc:
        assert exc.field
        return
    assert abs(p.x) <= MAX_COORDINATE_M and abs(p.y) <= MAX_COORDINATE_M
    assert math.isfinite(p.yaw) and -math.pi <= p.yaw <= math.pi
    assert abs(math.hypot(*values[3:7]) - 1.0) <= 1e-3


@SETTINGS
@given(c=st.lists(any_float, min_size=9, max_size=9))
def test_covariance_accepted_only_when_invertible(c):
    C = np.array(c).reshape(3, 3)
    problem = covariance_problem(C)
    if problem is None:
        assert np.all(np.isfinite(C)) and np.max(np.abs(C)) <= MAX_VARIANCE
        np.linalg.cholesky(C)
        assert np.all(np.isfinite(np.linalg.inv(C)))
    else:
        assert problem in ('covariance_nonfinite', 'covariance_out_of_range',
                           'covariance_not_symmetric', 'covariance_not_positive_definite')


@pytest.mark.parametrize('cov, reason', [
    (np.diag([1e-4, 1e-4, 1e-3]), None),
    (np.array([[1e-4, 5e-5, 0], [0, 1e-4, 0], [0, 0, 1e-3]]), 'covariance_not_symmetric'),
    (-np.diag([1e-4, 1e-4, 1e-3]), 'covariance_not_positive_definite'),
    (np.diag([1e-4, -1e-4, 1e-3]), 'covariance_not_positive_definite'),
    (np.zeros((3, 3)), 'covariance_not_positive_definite'),
    (np.diag([1.0, 1.0, 5e-324]), 'covariance_not_positive_definite'),
    (np.diag([1e300, 1.0, 1.0]), 'covariance_out_of_range'),
    (np.diag([math.nan, 1.0, 1.0]), 'covariance_nonfinite'),
])
def test_covariance_reasons(cov, reason):
    assert covariance_problem(cov) == reason


_u32 = st.integers(0, 2 ** 32 - 1)


@SETTINGS
@given(rec=st.tuples(any_float, any_float, any_float, _u32, _u32, _u32, any_float, any_float,
                     any_float, any_float))
def test_an_accepted_beacon_record_is_one_the_turret_can_simulate(rec):
    from beams_beacons.codes import bits_to_code
    from beams_sensor.decoder import CodeBook
    from beams_sensor.turret import BeaconEmitter, ReceiverModel, code_runs
    from beams_sensor.variance import bearing_variance

    r = layouts.BEACONS.empty(1)
    r[0] = rec
    (problem,) = beacon_record_problems(r)
    if problem is not None:
        return
    code = bits_to_code(int(r['code_bits'][0]), int(r['code_length'][0]))
    e = BeaconEmitter(int(r['beacon_id'][0]), float(r['x'][0]), float(r['y'][0]),
                      float(r['z'][0]), code, bit_period_s=float(r['bit_period'][0]),
                      power_w_sr=float(r['power'][0]), phase_s=float(r['phase'][0]),
                      drift_ppm=float(r['drift_ppm'][0]))
    assert math.isfinite(bearing_variance(code, ReceiverModel()))
    code_runs(code)
    CodeBook({1: code}, bit_ticks=19.25)
    assert np.all(np.isfinite(e.bit_position(np.array([0.0, 1.0, 1e4]))))


# ------------------------------------------------------------------------------ FusionCore
BEACONS = {1: (-0.062, -0.062), 2: (-0.062, 2.062), 3: (3.062, 2.062), 4: (3.062, -0.062)}
RECEIVERS = np.array([[0.0, -0.5, 3.0], [3.0, -0.5, 3.0], [3.0, 2.5, 3.0], [0.0, 2.5, 3.0]])
REF = np.array([1.5, 1.0, 3.0])
T0 = 1000.0


def _core() -> FusionCore:
    core = FusionCore(emitter_offset=(0.0, 0.0, 0.5),
                      noise=OdometryNoise(1.5e-4, 3.75e-5, 1.5e-4, 1e-6, 1.5e-6))
    core.set_beacon_map(BEACONS)
    core.add_odometry(T0 - 0.02, 0.0, 0.0, 0.0)
    core.add_odometry(T0, 0.0, 0.0, 0.0)
    core.set_pose(T0, 1.0, 1.0, 0.3, np.diag([1e-4, 1e-4, 1e-3]))
    return core


# a value: mostly plausible (so the deep paths are reached), else anything
def _value(lo: float, hi: float):
    return st.one_of(st.floats(lo, hi), any_float)


_ops = st.one_of(
    st.tuples(st.just('odom'), _value(0.0, 0.2), _value(-3, 3), _value(-3, 3), _value(-4, 4)),
    st.tuples(st.just('bearings'), _value(-0.2, 0.1),
              st.lists(st.tuples(_value(0, 0.1), st.sampled_from([1, 2, 3, 4, -1, 7]),
                                 _value(0, 6.283), _value(1e-8, 1e-4)), min_size=1,
                       max_size=5)),
    st.tuples(st.just('rd'), _value(-0.2, 0.1),
              st.lists(st.tuples(st.sampled_from([0, 1, 2, 3]), _value(-2, 2), _value(0, 1e-4),
                                 any_float), min_size=1, max_size=4),
              _value(0, 1e-5), st.booleans()),
    st.tuples(st.just('pose'), _value(-0.1, 0.1), _value(0, 3), _value(0, 2), _value(-4, 4),
              st.lists(_value(-1e-3, 1e-3), min_size=9, max_size=9)),
)


def _finite_state(core: FusionCore) -> None:
    if core.initialised:
        t, x, P = core.pose()
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(P)), (x, P)
        assert np.all(np.diag(P) >= 0.0), P
        for e in core.history():
            assert np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P))


@settings(max_examples=2 * N // 3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=st.lists(_ops, min_size=1, max_size=12))
def test_fusion_core_never_raises_nor_goes_nan(ops):
    core = _core()
    clock = T0
    for op in ops:
        kind = op[0]
        if kind == 'odom':
            _, dt, x, y, yaw = op
            t = clock + dt
            if math.isfinite(t) and t > clock:
                clock = t
            core.add_odometry(t, x, y, yaw)
        elif kind == 'bearings':
            _, dt0, rows = op
            times, ids, z, v = (np.array([r[k] for r in rows]) for k in range(4))
            core.add_bearings(clock + dt0, times, ids, z, v)
        elif kind == 'rd':
            _, dt, rows, rv, moved = op
            idx = [r[0] for r in rows]
            rx = RECEIVERS[idx].copy()
            if moved:      # receiver positions from the message: anything
                rx[:, 0] = [r[3] for r in rows]
            core.add_range_differences(clock + dt, rx, REF, [r[1] for r in rows],
                                       [r[2] for r in rows], rv)
        else:
            _, dt, x, y, yaw, c = op
            try:
                core.set_pose(clock + dt, x, y, yaw, np.array(c).reshape(3, 3) + np.eye(3) * 1e-3)
            except ValueError:
                pass          # documented: a pose or covariance the filter cannot take
        _finite_state(core)
    core.diagnostics()
