"""ToTal three-object triangulation (localization.triangulation).

Reference vectors: /work/shared/REFERENCE.md (authors' C library run on B1 (0, 1), B2 (−0.866,
−0.5), B3 (0.866, −0.5)); cross-check: PyGeodesy's MIT-licensed `pierlotx` (test-only).
"""

import math

import numpy as np
import pytest

from localization import triangulation
from localization.triangulation import (UndeterminedPoseError, total, total_batch,
                                        total_with_reliability)

SQ3_2 = math.sqrt(3.0) / 2.0
REF_BEACONS = np.array([[0.0, 1.0], [-0.866, -0.5], [0.866, -0.5]])
EXACT_BEACONS = np.array([[0.0, 1.0], [-SQ3_2, -0.5], [SQ3_2, -0.5]])


def bearings_of(beacons, x, y, theta):
    """Noise-free bearings (rad, CCW from the heading) of each beacon seen from (x, y, θ)."""
    b = np.asarray(beacons, dtype=float)
    return np.arctan2(b[..., 1] - y, b[..., 0] - x) - theta


def circumcircle(b):
    (ax, ay), (bx, by), (cx, cy) = b
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    ux = ((ax * ax + ay * ay) * (by - cy) + (bx * bx + by * by) * (cy - ay)
          + (cx * cx + cy * cy) * (ay - by)) / d
    uy = ((ax * ax + ay * ay) * (cx - bx) + (bx * bx + by * by) * (ax - cx)
          + (cx * cx + cy * cy) * (bx - ax)) / d
    return np.array([ux, uy]), math.hypot(ax - ux, ay - uy)


def ang_err(a, b):
    return abs(math.remainder(a - b, 2.0 * math.pi))


# ------------------------------------------------------------------ REFERENCE.md vectors
# (robot x, y, θ°), (α1, α2, α3 °), 1/D [1/m²] from the authors' C library
REFERENCE_ROWS = [
    ((0.0, 0.0, 0.0), (90.0, -150.0, -30.0), 0.096225),
    ((0.5, 0.3, 20.0), (105.537678, -169.645026, -85.414401), -0.091895),
    ((1.5, -1.2, -135.0), (259.286877, 298.518895, 267.166444), 0.035559),
    ((0.0, -0.5, 0.0), (90.0, 180.0, 0.0), 0.0),  # on line B2–B3: pseudo-singularity
]


@pytest.mark.parametrize('pose, angles_deg, inv_d', REFERENCE_ROWS)
def test_reference_vectors(pose, angles_deg, inv_d):
    r = total_with_reliability(REF_BEACONS, np.radians(angles_deg))
    # beacons to 3 decimals and angles to 6: agreement to ~1e-4 m / 1e-3° (REFERENCE.md). The
    # heading of row 2 is off by 1.02e-3°: 0.866 for √3/2 moves B2 and B3 by 2.5e-5 m, which
    # subtends ~1e-3° from 1.4 m; 1.5e-3° bounds it.
    assert abs(r.x - pose[0]) < 1e-4
    assert abs(r.y - pose[1]) < 1e-4
    assert math.degrees(ang_err(r.theta, math.radians(pose[2]))) < 1.5e-3
    assert abs(r.inv_d - inv_d) < 1e-5
    assert r.reliability == abs(r.inv_d)


def test_centre_reliability_hand_computed():
    # Robot at the centre of the unit circle through exact beacons, θ = 0: T12 = T23 = T31 =
    # cot(120°) = −1/√3; x'12 = 0, y'12 = 2, x'23 = √3, y'23 = −1, x'31 = 2√3, y'31 = 2, so
    # D = (0 − √3)(−1 − 2) − (2 + 1)(√3 − 2√3) = 6√3 and 1/D = 0.0962250...
    r = total_with_reliability(EXACT_BEACONS, bearings_of(EXACT_BEACONS, 0.0, 0.0, 0.0))
    assert r.inv_d == pytest.approx(1.0 / (6.0 * math.sqrt(3.0)), rel=1e-12)
    assert abs(r.x) < 1e-15 and abs(r.y) < 1e-15 and abs(r.theta) < 1e-15


def test_total_returns_tuple_of_pose():
    x, y, th = total(EXACT_BEACONS, bearings_of(EXACT_BEACONS, 0.2, -0.1, 0.7))
    assert (x, y) == pytest.approx((0.2, -0.1), abs=1e-14)
    assert ang_err(th, 0.7) < 1e-14


# ------------------------------------------------------------------ exactness
@pytest.mark.parametrize('beacons', [EXACT_BEACONS,
                                     np.array([[0.0, 0.0], [0.0, 2.0], [3.0, 1.0]]),
                                     np.array([[-0.062, -0.062], [-0.062, 2.062], [3.062, 1.0]])])
def test_dense_grid_noise_free_exact(beacons):
    rng = np.random.default_rng(1)
    g = np.linspace(-2.0, 4.0, 241)
    X, Y = np.meshgrid(g, g)
    p = np.column_stack([X.ravel(), Y.ravel()])
    th = rng.uniform(-math.pi, math.pi, len(p))
    c, R = circumcircle(beacons)
    on_circle = np.abs(np.hypot(*(p - c).T) - R) < 1e-6 * R
    p, th = p[~on_circle], th[~on_circle]
    a = bearings_of(beacons[None, :, :], p[:, :1], p[:, 1:], th[:, None])
    res = total_batch(beacons, a)
    assert res.valid.all()
    assert np.max(np.hypot(res.x - p[:, 0], res.y - p[:, 1])) < 1e-9
    assert np.max(np.abs(np.remainder(res.theta - th + np.pi, 2 * np.pi) - np.pi)) < 1e-9


def test_random_layouts_noise_free_exact():
    rng = np.random.default_rng(2)
    n = 20000
    b = rng.uniform(-5.0, 5.0, (n, 3, 2))
    p = rng.uniform(-6.0, 6.0, (n, 2))
    th = rng.uniform(-math.pi, math.pi, n)
    keep = np.ones(n, dtype=bool)
    for i in range(n):  # exclude robots within 1e-3·R of the circumcircle (undetermined there)
        c, R = circumcircle(b[i])
        keep[i] = abs(math.hypot(*(p[i] - c)) - R) > 1e-3 * R
    b, p, th = b[keep], p[keep], th[keep]
    a = bearings_of(b, p[:, :1], p[:, 1:], th[:, None])
    res = total_batch(b, a)
    assert res.valid.all()
    assert np.max(np.hypot(res.x - p[:, 0], res.y - p[:, 1])) < 1e-9
    assert np.max(np.abs(np.remainder(res.theta - th + np.pi, 2 * np.pi) - np.pi)) < 1e-9


# ------------------------------------------------------------------ special cases
@pytest.mark.parametrize('pair', [(0, 1), (1, 2), (2, 0)])
@pytest.mark.parametrize('where', ['between', 'outside'])
def test_robot_on_line_through_two_beacons(pair, where):
    """Bearing difference π (between the two beacons) or exactly 0 (beyond one of them)."""
    b = EXACT_BEACONS
    i, j = pair
    u = 0.4 if where == 'between' else 1.7  # fraction along B_i -> B_j
    p = b[i] + u * (b[j] - b[i])
    th = 0.3
    a = bearings_of(b, p[0], p[1], th)
    if where == 'outside':
        a[i] = a[j]  # both beacons straight ahead on the same ray: difference exactly 0
    else:
        a[i] = a[j] + math.pi  # exactly opposite
    r = total_with_reliability(b, a)
    assert math.hypot(r.x - p[0], r.y - p[1]) < 1e-12
    assert ang_err(r.theta, th) < 1e-12
    assert abs(r.inv_d) < 1e-12  # the paper's pseudo-singularity: 1/D = 0 on such a line
    rb = total_batch(b, a[None, :])
    assert rb.valid[0] and abs(rb.x[0] - r.x) < 1e-12 and abs(rb.y[0] - r.y) < 1e-12


def test_collinear_beacons_robot_off_the_line():
    b = np.array([[0.0, 0.0], [1.0, 0.0], [2.5, 0.0]])
    for p in [(0.7, 1.3), (-1.0, -0.5), (3.0, 2.0)]:
        r = total_with_reliability(b, bearings_of(b, p[0], p[1], -0.4))
        assert math.hypot(r.x - p[0], r.y - p[1]) < 1e-12
        assert ang_err(r.theta, -0.4) < 1e-12


def test_collinear_beacons_robot_on_their_line_is_undetermined():
    b = np.array([[0.0, 0.0], [1.0, 0.0], [2.5, 0.0]])
    with pytest.raises(UndeterminedPoseError, match='undetermined'):
        total(b, bearings_of(b, -1.0, 0.0, 0.2))


@pytest.mark.parametrize('phi', [0.3, 1.9, -2.4])
def test_robot_on_circumcircle_raises(phi):
    b = EXACT_BEACONS  # unit circle at the origin
    a = bearings_of(b, math.cos(phi), math.sin(phi), 0.1)
    with pytest.raises(ValueError, match='circle through the three beacons'):
        total(b, a)
    assert not total_batch(b, a[None, :]).valid[0]
    assert np.isnan(total_batch(b, a[None, :]).x[0])


def test_reliability_grows_towards_the_circle():
    """|1/D| grows as 1/δ² at a distance δ from the circumcircle (away from the beacons); at
    1 cm from a 1 m circle it is of the order of the REFERENCE's 943 (which depends on where)."""
    b = EXACT_BEACONS
    inv = {}
    for delta in (0.1, 0.01, 0.001):
        for side in (-1.0, 1.0):
            rho = 1.0 + side * delta
            inv[delta, side] = abs(total_with_reliability(
                b, bearings_of(b, rho * math.cos(0.4), rho * math.sin(0.4), 0.0)).inv_d)
    for side in (-1.0, 1.0):
        assert inv[0.1, side] < inv[0.01, side] < inv[0.001, side]
        assert inv[0.01, side] / inv[0.001, side] == pytest.approx(0.01, rel=0.1)
        assert 100.0 < inv[0.01, side] < 1500.0
    assert abs(total_with_reliability(b, bearings_of(b, 0.0, 0.0, 0.0)).inv_d) < 0.1


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match='beacons'):
        total(np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(ValueError, match='angles'):
        total(EXACT_BEACONS, np.zeros(4))
    with pytest.raises(ValueError, match='angles'):
        total(EXACT_BEACONS, [0.0, np.nan, 1.0])
    with pytest.raises(ValueError, match='angles'):
        total_batch(EXACT_BEACONS, np.zeros((5, 2)))
    with pytest.raises(ValueError, match='beacons'):
        total_batch(np.zeros((4, 3, 2)), np.zeros((5, 3)))


# ------------------------------------------------------------------ independent cross-check
def test_cross_check_against_pygeodesy_pierlotx():
    from pygeodesy import Vector3d
    from pygeodesy.resections import pierlotx
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(300):
        b = rng.uniform(-4.0, 4.0, (3, 2))
        p = rng.uniform(-5.0, 5.0, 2)
        c, R = circumcircle(b)
        if abs(math.hypot(*(p - c)) - R) < 1e-2 * R:
            continue
        th = rng.uniform(-math.pi, math.pi)
        a = bearings_of(b, p[0], p[1], th)
        ours = total_with_reliability(b, a)
        theirs = pierlotx(*(Vector3d(bx, by, 0.0) for bx, by in b), *np.degrees(a))
        assert math.hypot(ours.x - theirs.x, ours.y - theirs.y) < 1e-9
        checked += 1
    assert checked > 250


# ------------------------------------------------------------------ batch == scalar
def test_batch_equals_scalar_including_special_rows():
    rng = np.random.default_rng(4)
    n = 600
    b = rng.uniform(-3.0, 3.0, (n, 3, 2))
    p = rng.uniform(-4.0, 4.0, (n, 2))
    th = rng.uniform(-math.pi, math.pi, n)
    a = bearings_of(b, p[:, :1], p[:, 1:], th[:, None])
    # special rows: robot between two beacons (Δα = π), on a beacon line beyond them (Δα = 0),
    # on the circumcircle (undetermined)
    for k in range(0, 60, 3):
        i, j = k % 3, (k + 1) % 3
        q = b[k, i] + 0.3 * (b[k, j] - b[k, i])
        a[k] = bearings_of(b[k], q[0], q[1], th[k])
        a[k, i] = a[k, j] + math.pi
        q = b[k + 1, i] + 1.6 * (b[k + 1, j] - b[k + 1, i])
        a[k + 1] = bearings_of(b[k + 1], q[0], q[1], th[k + 1])
        a[k + 1, i] = a[k + 1, j]
        c, R = circumcircle(b[k + 2])
        a[k + 2] = bearings_of(b[k + 2], c[0] + R * math.cos(k), c[1] + R * math.sin(k), 0.2)
    res = total_batch(b, a)
    n_invalid = 0
    for k in range(n):
        try:
            r = total_with_reliability(b[k], a[k])
        except UndeterminedPoseError:
            assert not res.valid[k]
            n_invalid += 1
            continue
        assert res.valid[k]
        scale = 1.0 + abs(r.x) + abs(r.y)
        assert abs(res.x[k] - r.x) <= 1e-12 * scale
        assert abs(res.y[k] - r.y) <= 1e-12 * scale
        assert ang_err(res.theta[k], r.theta) <= 1e-12
        assert abs(res.inv_d[k] - r.inv_d) <= 1e-12 * (1.0 + abs(r.inv_d))
    assert n_invalid >= 20  # the circumcircle rows


def test_batch_blocks_equal_scalar():
    """total_batch works in blocks of _BLOCK rows: rows on either side of a block boundary, the
    last short block and near-degenerate rows (permuted) in several blocks give the scalar
    path's numbers (same arithmetic; numpy's arctan2 may differ from math.atan2 by an ulp)."""
    rng = np.random.default_rng(11)
    n = 2 * triangulation._BLOCK + 37
    b = rng.uniform(-3.0, 3.0, (n, 3, 2))
    p = rng.uniform(-4.0, 4.0, (n, 2))
    th = rng.uniform(-math.pi, math.pi, n)
    a = bearings_of(b, p[:, :1], p[:, 1:], th[:, None])
    special = [0, 1, triangulation._BLOCK - 1, triangulation._BLOCK, triangulation._BLOCK + 1,
               n - 2, n - 1]
    for k in special:  # Δα = π between two beacons: the permuted path
        i, j = k % 3, (k + 1) % 3
        a[k, i] = a[k, j] + math.pi
    a[5, 0] = np.nan  # a non-finite row is invalid, its neighbours are not affected
    res = total_batch(b, a)
    shared = total_batch(EXACT_BEACONS, a)
    for k in list(range(0, n, 97)) + special + [4, 5, 6]:
        for bk, rk in ((b[k], res), (EXACT_BEACONS, shared)):
            try:
                r = total_with_reliability(bk, a[k])
            except (UndeterminedPoseError, ValueError):
                assert not rk.valid[k] and math.isnan(rk.x[k])
                continue
            assert rk.valid[k]
            scale = 1.0 + abs(r.x) + abs(r.y)
            assert abs(rk.x[k] - r.x) <= 1e-12 * scale and abs(rk.y[k] - r.y) <= 1e-12 * scale
            assert ang_err(rk.theta[k], r.theta) <= 1e-12
            assert abs(rk.inv_d[k] - r.inv_d) <= 1e-12 * (1.0 + abs(r.inv_d))
    assert not res.valid[5] and res.valid[4] and res.valid[6]


@pytest.mark.parametrize('pose, angles_deg, inv_d', REFERENCE_ROWS)
def test_reference_vectors_batch(pose, angles_deg, inv_d):
    res = total_batch(REF_BEACONS, np.radians([angles_deg, angles_deg]))
    assert res.valid.all()
    assert np.all(np.abs(res.x - pose[0]) < 1e-4) and np.all(np.abs(res.y - pose[1]) < 1e-4)
    assert math.degrees(ang_err(float(res.theta[0]), math.radians(pose[2]))) < 1.5e-3
    assert np.all(np.abs(res.inv_d - inv_d) < 1e-5)


def test_batch_heading_wrap_equals_numpy_remainder():
    """The batch wraps θ with fmod and a sign fix-up; that is np.remainder's result exactly,
    including headings at ±π and angles of many turns."""
    th = np.concatenate([np.linspace(-40.0, 40.0, 10001), [math.pi, -math.pi, 0.0, -0.0,
                                                           3 * math.pi, -3 * math.pi]])
    a = bearings_of(EXACT_BEACONS[None], 0.1, 0.2, th[:, None])
    res = total_batch(EXACT_BEACONS, a)
    raw = np.arctan2(EXACT_BEACONS[0, 1] - res.y, EXACT_BEACONS[0, 0] - res.x) - a[:, 0]
    np.testing.assert_array_equal(res.theta, np.pi - np.remainder(np.pi - raw, 2.0 * np.pi))
    assert np.all(res.theta > -math.pi) and np.all(res.theta <= math.pi)


def test_batch_shared_beacons_equals_per_row():
    rng = np.random.default_rng(5)
    p = rng.uniform(-1.0, 1.0, (1000, 2))
    th = rng.uniform(-math.pi, math.pi, 1000)
    a = bearings_of(EXACT_BEACONS[None], p[:, :1], p[:, 1:], th[:, None])
    shared = total_batch(EXACT_BEACONS, a)
    per_row = total_batch(np.broadcast_to(EXACT_BEACONS, (1000, 3, 2)), a)
    np.testing.assert_array_equal(shared.valid, per_row.valid)
    np.testing.assert_allclose(shared.x, per_row.x, atol=1e-14)
    np.testing.assert_allclose(shared.y, per_row.y, atol=1e-14)


# ------------------------------------------------------------------ noise (REFERENCE.md)
def test_noise_at_table_centre_matches_reference():
    """σ = 0.1° on the angles gives ≈ 4.5 mm RMS at the centre of a 3 × 2 m table with beacons
    on its border (REFERENCE.md). Layout: two beacons at the corners of one short side, one at
    the middle of the other. The first-order prediction sqrt(trace(J⁻¹ΣJ⁻ᵀ)) for this layout
    is 4.44 mm; 200 000 draws estimate the RMS to ±0.2 % (1σ)."""
    b = np.array([[0.0, 0.0], [0.0, 2.0], [3.0, 1.0]])
    x, y, th = 1.5, 1.0, 0.3
    sigma = math.radians(0.1)
    # first-order prediction: bearing Jacobian w.r.t. (x, y, θ)
    d = b - [x, y]
    q = np.sum(d * d, axis=1)
    J = np.column_stack([d[:, 1] / q, -d[:, 0] / q, -np.ones(3)])
    Ji = np.linalg.inv(J)
    pred = math.sqrt(np.trace(Ji[:2] @ Ji[:2].T) * sigma ** 2)
    rng = np.random.default_rng(6)
    a = bearings_of(b, x, y, th)[None, :] + rng.normal(0.0, sigma, (200000, 3))
    res = total_batch(b, a)
    rms = math.sqrt(np.mean((res.x - x) ** 2 + (res.y - y) ** 2))
    assert pred == pytest.approx(4.44e-3, abs=0.01e-3)
    assert rms == pytest.approx(pred, rel=0.02)
    assert rms == pytest.approx(4.5e-3, abs=0.15e-3)
