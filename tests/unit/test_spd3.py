"""The 3 × 3 symmetric positive definite helpers (bearing least squares, TDOA start, bound):
factor, solve and inverse against numpy; the condition bound never claims an ill-conditioned
matrix; refusals of matrices without a factor."""

import numpy as np
import pytest

from localization.spd3 import (cholesky, cholesky_if_well_conditioned, cholesky_inverse,
                               cholesky_solve, symmetric)

RNG = np.random.default_rng(3)


def _upper(A):
    return (A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2])


def _random_spd(log_cond):
    Q, _ = np.linalg.qr(RNG.normal(size=(3, 3)))
    w = 10.0 ** np.array([0.0, RNG.uniform(0, log_cond), log_cond]) * RNG.uniform(1e-3, 1e3)
    return (Q * w) @ Q.T


@pytest.mark.parametrize('log_cond', [0.0, 2.0, 6.0, 10.0])
def test_factor_solve_inverse_against_numpy(log_cond):
    for _ in range(20):
        A = _random_spd(log_cond)
        a = _upper(A)
        L = cholesky(a)
        l00, l10, l11, l20, l21, l22 = L
        Lm = np.array([[l00, 0, 0], [l10, l11, 0], [l20, l21, l22]])
        np.testing.assert_allclose(Lm, np.linalg.cholesky(A), rtol=1e-9 * 10 ** log_cond,
                                   atol=1e-12 * np.abs(A).max())
        g = RNG.normal(size=3)
        x = np.array(cholesky_solve(L, g.tolist()))
        np.testing.assert_allclose(A @ x, g, rtol=0, atol=1e-9 * 10 ** log_cond * np.abs(g).max())
        inv = symmetric(cholesky_inverse(L))
        np.testing.assert_allclose(inv @ A, np.eye(3), rtol=0, atol=1e-10 * 10 ** log_cond)


def test_the_condition_bound_only_vouches_for_well_conditioned_matrices():
    for log_cond in np.linspace(0, 16, 80):
        A = _random_spd(log_cond)
        if cholesky_if_well_conditioned(_upper(A), 1e12) is not None:
            assert np.linalg.cond(A) <= 1e12
    well = _random_spd(3.0)
    assert cholesky_if_well_conditioned(_upper(well), 1e12) is not None


def test_matrices_without_a_factor():
    assert cholesky((0.0, 0.0, 0.0, 1.0, 0.0, 1.0)) is None                 # singular
    assert cholesky((1.0, 2.0, 0.0, 1.0, 0.0, 1.0)) is None                 # indefinite
    assert cholesky((1.0, 0.0, 0.0, 1.0, 0.0, float('nan'))) is None        # not finite
    assert cholesky_if_well_conditioned((-1.0, 0.0, 0.0, -1.0, 0.0, 1.0), 1e12) is None
