"""3 × 3 symmetric positive definite systems on floats: the normal equations of the bearing least
squares and of the TDOA start, solved in a few microseconds where numpy's calls would cost tens.

A symmetric positive semi-definite A with trace T and determinant det > 0 has
cond₂(A) = λmax/λmin ≤ T·(T²/4)/det (λmax ≤ T, λmax·λmid ≤ T²/4). Where that bound is below a
caller's limit, A is well conditioned and its Cholesky factor is used (backward stable also for
a badly scaled A, unlike the adjugate); elsewhere the caller lets numpy decide, as before these
fast paths.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['cholesky', 'cholesky_if_well_conditioned', 'cholesky_solve', 'cholesky_inverse',
           'symmetric']


def symmetric(a: tuple) -> np.ndarray:
    """The 3 × 3 array of the upper triangle (a00, a01, a02, a11, a12, a22)."""
    a00, a01, a02, a11, a12, a22 = a
    return np.array([[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]])


def cholesky(a) -> tuple | None:
    """A = L·Lᵀ's (l00, l10, l11, l20, l21, l22) for A's upper triangle ``a``; None when A is
    not positive definite (or not finite) to working precision."""
    a00, a01, a02, a11, a12, a22 = a
    if not a00 > 0.0:
        return None
    l00 = math.sqrt(a00)
    l10, l20 = a01 / l00, a02 / l00
    d11 = a11 - l10 * l10
    if not d11 > 0.0:
        return None
    l11 = math.sqrt(d11)
    l21 = (a12 - l20 * l10) / l11
    d22 = a22 - l20 * l20 - l21 * l21
    if not (d22 > 0.0 and math.isfinite(d22)):
        return None
    return l00, l10, l11, l20, l21, math.sqrt(d22)


def cholesky_if_well_conditioned(a, cond_limit: float) -> tuple | None:
    """``cholesky(a)`` where the trace / determinant bound proves cond₂(A) ≤ ``cond_limit``;
    None where it cannot (ill conditioned, not finite, or the bound too loose): the caller's
    numpy test decides then."""
    a00, a01, a02, a11, a12, a22 = a
    det = (a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
           + a02 * (a01 * a12 - a11 * a02))
    tr = a00 + a11 + a22
    if det > 0.0 and math.isfinite(tr) and tr * tr * tr <= 4.0 * cond_limit * det:
        return cholesky(a)
    return None


def cholesky_solve(L: tuple, g) -> tuple[float, float, float]:
    """A⁻¹·g from A = L·Lᵀ (forward, then back substitution)."""
    l00, l10, l11, l20, l21, l22 = L
    y0 = g[0] / l00
    y1 = (g[1] - l10 * y0) / l11
    y2 = (g[2] - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return x0, x1, x2


def cholesky_inverse(L: tuple) -> tuple:
    """A⁻¹ = L⁻ᵀ·L⁻¹ from A = L·Lᵀ, as its upper triangle (symmetric by construction)."""
    l00, l10, l11, l20, l21, l22 = L
    m00, m11, m22 = 1.0 / l00, 1.0 / l11, 1.0 / l22       # M = L⁻¹ (lower triangular)
    m10 = -l10 * m00 / l11
    m21 = -l21 * m11 / l22
    m20 = -(l20 * m00 + l21 * m10) / l22
    return (m00 * m00 + m10 * m10 + m20 * m20, m10 * m11 + m20 * m21, m20 * m22,
            m11 * m11 + m21 * m21, m21 * m22, m22 * m22)
