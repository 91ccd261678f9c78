"""TDOA / DPOA positioning (localization.tdoa): Chan start + weighted Gauss–Newton."""

import math

import numpy as np
import pytest

from localization import tdoa

# REFERENCE.md geometry: 5 ceiling receivers, a 4 m square + its centre (main receiver = centre),
# the emitter 2.7 m below the ceiling.
CEIL = 2.7
CELL = np.array([[0.0, 0.0, CEIL], [2.0, 2.0, CEIL], [-2.0, 2.0, CEIL], [-2.0, -2.0, CEIL],
                 [2.0, -2.0, CEIL]])


def range_diffs(receivers, ref, p):
    rho = np.linalg.norm(np.asarray(p)[None, :] - receivers, axis=1)
    return rho - rho[ref], rho


def test_random_geometries_noise_free_exact():
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(4, 8))
        rec = np.column_stack([rng.uniform(0, 4, n), rng.uniform(0, 4, n),
                               rng.uniform(2.4, 3.0, n)])
        ref = int(rng.integers(0, n))
        z = rng.uniform(0.0, 1.0)
        p = np.array([rng.uniform(0.5, 3.5), rng.uniform(0.5, 3.5), z])
        d, _ = range_diffs(rec, ref, p)
        d[ref] = 123.0  # the ref entry is ignored
        for cov in (None, 1e-4, np.full(n, 2e-4)):
            xy, c = tdoa.solve(rec, ref, d, z, cov=cov)
            assert np.hypot(*(xy - p[:2])) < 1e-9
            assert c.shape == (2, 2)


def test_chan_start_is_exact_with_three_pairs():
    rec = CELL[:4]
    p = np.array([0.4, -0.7, 0.3])
    d, _ = range_diffs(rec, 0, p)
    xy = tdoa.chan_start(rec, 0, d, 0.3, cov=1e-4)
    assert np.hypot(*(xy - p[:2])) < 1e-9


def test_crlb_at_centre_hand_computed():
    """At the centre, u_ref has no horizontal component and each corner contributes a row
    (±a, ±a) with a = 2/√(8 + 2.7²); Σ rows = 0, so with W = (I − 11ᵀ/5)/σ² the information is
    JᵀJ/σ² = diag(4a², 4a²)/σ² and the CRLB RMS is σ·√(2/(4a²)) = 1.3825 σ (REFERENCE: 1.38 cm
    for σ = 1 cm)."""
    a = 2.0 / math.sqrt(8.0 + CEIL ** 2)
    expected = 0.01 * math.sqrt(2.0 / (4 * a * a))
    C = tdoa.crlb(CELL, 0, (0.0, 0.0), 0.0, 1e-4)
    assert math.sqrt(np.trace(C)) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(0.0138, abs=0.00005)


@pytest.mark.parametrize('p, ref_rms', [((0.0, 0.0), 0.0137), ((1.75, 1.75), 0.0176)])
def test_gauss_newton_reaches_the_crlb(p, ref_rms):
    """REFERENCE.md: RMS 1.37 cm vs CRLB 1.38 cm at the centre, 1.76 vs 1.75 near an edge, σ = 1
    cm per range (the 'edge' point is not given; (1.75, 1.75) has CRLB 1.747 cm). 1500 runs give
    the RMS to ±1.3 % (1σ: the squared 2-D error is ≈ χ²₂, relative sd of its mean 1/√M, half
    that for the root), so 5 % is a 4σ tolerance."""
    rng = np.random.default_rng(2)
    p3 = np.array([p[0], p[1], 0.0])
    _, rho = range_diffs(CELL, 0, p3)
    crlb = math.sqrt(np.trace(tdoa.crlb(CELL, 0, p, 0.0, 1e-4)))
    m = 1500
    err2 = np.empty(m)
    for k in range(m):
        r = rho + rng.normal(0.0, 0.01, len(rho))
        xy, _ = tdoa.solve(CELL, 0, r - r[0], 0.0, cov=1e-4)
        err2[k] = np.sum((xy - p3[:2]) ** 2)
    rms = math.sqrt(err2.mean())
    assert rms == pytest.approx(crlb, rel=0.05)
    assert rms == pytest.approx(ref_rms, rel=0.05)


def test_covariance_forms_agree_and_equal_crlb():
    p = np.array([0.8, -0.4, 0.2])
    d, _ = range_diffs(CELL, 0, p)
    s2 = 1e-4
    full = s2 * (np.eye(5) + np.ones((5, 5)))
    full[0, :] = full[:, 0] = 0.0  # ref row/column ignored
    outs = [tdoa.solve(CELL, 0, d, 0.2, cov=c) for c in (s2, np.full(5, s2), full)]
    for xy, c in outs:
        np.testing.assert_allclose(xy, p[:2], atol=1e-9)
        np.testing.assert_allclose(c, outs[0][1], rtol=1e-9)
    np.testing.assert_allclose(outs[0][1], tdoa.crlb(CELL, 0, p[:2], 0.2, s2), rtol=1e-9)
    # the common reference: σ²(I + 11ᵀ) is what range_difference_covariance builds
    np.testing.assert_allclose(tdoa.range_difference_covariance(np.full(5, s2), 0), full)


def test_unknown_scale_uses_residuals():
    rng = np.random.default_rng(3)
    p = np.array([0.3, 0.5, 0.0])
    _, rho = range_diffs(CELL, 0, p)
    r = rho + rng.normal(0, 0.01, 5)
    fix = tdoa.solve_full(CELL, 0, r - r[0], 0.0)
    known = tdoa.solve_full(CELL, 0, r - r[0], 0.0, cov=1.0)
    np.testing.assert_allclose(fix.xy, known.xy, atol=1e-12)
    np.testing.assert_allclose(fix.cov, known.cov * known.chi2 / known.dof, rtol=1e-9)


def test_nan_entries_are_unusable():
    p = np.array([0.3, 0.5, 0.0])
    d, _ = range_diffs(CELL, 0, p)
    d1 = d.copy()
    d1[2] = np.nan
    xy, _ = tdoa.solve(CELL, 0, d1, 0.0, cov=1e-4)
    assert np.hypot(*(xy - p[:2])) < 1e-9
    d1[3] = np.nan
    with pytest.raises(ValueError, match='at least 3 usable receiver pairs'):
        tdoa.solve(CELL, 0, d1, 0.0, cov=1e-4)


def test_singular_geometry_raises():
    line = np.array([[0.0, 0.0, 2.5], [1.0, 0.0, 2.5], [2.0, 0.0, 2.5], [3.0, 0.0, 2.5],
                     [4.0, 0.0, 2.5]])
    d, _ = range_diffs(line, 0, np.array([1.5, 0.0, 0.0]))
    with pytest.raises(tdoa.SingularGeometryError, match='singular'):
        tdoa.solve(line, 0, d, 0.0, cov=1e-4)
    assert issubclass(tdoa.SingularGeometryError, ValueError)


def test_bad_arguments_are_named():
    d, _ = range_diffs(CELL, 0, np.zeros(3))
    with pytest.raises(ValueError, match='receivers'):
        tdoa.solve(CELL[:, :2], 0, d, 0.0)
    with pytest.raises(ValueError, match='ref'):
        tdoa.solve(CELL, 7, d, 0.0)
    with pytest.raises(ValueError, match='range_diffs'):
        tdoa.solve(CELL, 0, d[:4], 0.0)
    with pytest.raises(ValueError, match='cov'):
        tdoa.solve(CELL, 0, d, 0.0, cov=-1.0)
    with pytest.raises(ValueError, match='cov'):
        tdoa.solve(CELL, 0, d, 0.0, cov=-np.eye(5))
    with pytest.raises(ValueError, match='z'):
        tdoa.solve(CELL, 0, d, float('nan'))
