"""Emitter position from range differences (IR-LPS DPOA → TDOA), 2-D with a known height.

IR-LPS (Martín-Gorostiza et al., "Coverage-Mapping Method Based on a Hardware Model for
Mobile-Robot Positioning in Intelligent Spaces") measures, for each receiver i and the main
(reference) receiver, the differential phase of arrival, i.e. the range difference
d_i = |p − r_i| − |p − r_ref| (Δd = Δφ·c/(360·f0)); the paper positions the emitter "by
nonlinear least squares (Gauss–Newton)". Here:

- closed-form start, Chan & Ho stage 1 specialised to 2-D with the emitter height z known: from
  r_i = d_i + r_ref, squaring and subtracting the reference equation gives one equation linear in
  (x, y, r_ref) per pair,
      −2(X_i − X_ref)·x − 2(Y_i − Y_ref)·y − 2·d_i·r_ref
          = d_i² − |r_i|² + |r_ref|² + 2(Z_i − Z_ref)·z,
  solved by weighted least squares with Chan's weighting (B·Q·B)⁻¹, B = diag(|p − r_i|), refined
  once from the first (Q⁻¹-weighted) solution;
- weighted Gauss–Newton on h_i(p) = |p − r_i| − |p − r_ref| with W = Q⁻¹, Q the covariance of the
  range differences. With a common reference, Q = diag(σ_i²) + σ_ref²·11ᵀ (σ²(I + 11ᵀ) for equal
  noise), not diagonal: the reference's noise is in every difference.
- covariance of the solution (JᵀWJ)⁻¹ (the CRLB at the solution for Gaussian noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .line_search import backtrack
from .range_differences import EmitterAtReceiverError, range_differences
from .spd3 import cholesky_if_well_conditioned, cholesky_solve, symmetric

__all__ = ['TdoaFix', 'SingularGeometryError', 'range_difference_covariance', 'chan_start',
           'solve', 'solve_full', 'crlb']


class SingularGeometryError(ValueError):
    """The receiver geometry does not determine the position (singular normal matrix)."""


@dataclass(frozen=True)
class TdoaFix:
    """Result of solve_full: xy [m] (2,), cov [m²] (2, 2), chi2 (rᵀWr), dof (pairs − 2),
    iterations, used (indices of the receivers whose range difference was used)."""

    xy: np.ndarray
    cov: np.ndarray
    chi2: float
    dof: int
    iterations: int
    used: np.ndarray


def range_difference_covariance(range_variances, ref: int) -> np.ndarray:
    """Covariance (N, N) of d_i = ρ_i − ρ_ref from independent per-receiver range variances.

    range_variances: (N,) σ_i² [m²] of each receiver's range (the ref entry is σ_ref²).
    Q_ij = σ_i²·δ_ij + σ_ref² (the ref row/column is meaningless and set to zero)."""
    v = np.asarray(range_variances, dtype=float).reshape(-1)
    q = np.diag(v) + v[ref]
    q[ref, :] = 0.0
    q[:, ref] = 0.0
    return q


def _check(receivers, ref, range_diffs, z):
    r = np.asarray(receivers, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3:
        raise ValueError(f'receivers must have shape (N, 3) [m], got {r.shape}')
    n = r.shape[0]
    if not np.all(np.isfinite(r)):
        raise ValueError('receivers must be finite')
    if not (isinstance(ref, (int, np.integer)) and 0 <= int(ref) < n):
        raise ValueError(f'ref must be an integer index in [0, {n}), got {ref!r}')
    d = np.asarray(range_diffs, dtype=float).reshape(-1)
    if d.shape != (n,):
        raise ValueError(f'range_diffs must have shape ({n},) [m], got {d.shape}')
    if not np.isfinite(float(z)):
        raise ValueError(f'z must be finite [m], got {z!r}')
    used = np.array([i for i in range(n) if i != int(ref) and np.isfinite(d[i])], dtype=int)
    if used.size < 3:
        raise ValueError(f'range_diffs: need at least 3 usable receiver pairs (finite entries '
                         f'other than ref), got {used.size}')
    return r, int(ref), d, float(z), used


def _pair_covariance(cov, n: int, ref: int, used: np.ndarray) -> np.ndarray | None:
    """Covariance of the used range differences, or None (unit σ, unknown scale)."""
    if cov is None:
        return None
    c = np.asarray(cov, dtype=float)
    if c.ndim == 0:
        s2 = float(c)
        if not (np.isfinite(s2) and s2 > 0):
            raise ValueError(f'cov: a scalar must be a range variance > 0 [m²], got {s2!r}')
        m = used.size
        return s2 * (np.eye(m) + np.ones((m, m)))
    if c.shape == (n,):
        if not (np.all(np.isfinite(c[used])) and np.all(c[used] > 0) and np.isfinite(c[ref])
                and c[ref] >= 0):
            raise ValueError('cov: per-receiver range variances must be finite and > 0 [m²]')
        q = range_difference_covariance(c, ref)
        return q[np.ix_(used, used)]
    if c.shape == (n, n):
        q = c[np.ix_(used, used)]
        if not np.all(np.isfinite(q)):
            raise ValueError('cov: the covariance of the usable range differences must be finite')
        q = 0.5 * (q + q.T)
        if np.min(np.linalg.eigvalsh(q)) <= 0.0:
            raise ValueError('cov: the covariance of the usable range differences is not '
                             'positive definite')
        return q
    raise ValueError(f'cov must be None, a scalar, ({n},) or ({n}, {n}), got shape {c.shape}')


def chan_start(receivers, ref: int, range_diffs, z: float, cov=None) -> np.ndarray:
    """Closed-form 2-D start (Chan stage 1 with known height z). Returns xy (2,) [m].

    Raises SingularGeometryError if the linear system is rank deficient."""
    r, ref, d, z, used = _check(receivers, ref, range_diffs, z)
    q = _pair_covariance(cov, r.shape[0], ref, used)
    if q is None:
        q = np.eye(used.size) + np.ones((used.size, used.size))
    return _chan_start(r, ref, d, z, q, used)


def _chan_start(r: np.ndarray, ref: int, d: np.ndarray, z: float, q: np.ndarray,
                used: np.ndarray) -> np.ndarray:
    """chan_start on the checked arguments (q: the used pairs' covariance), on Python floats
    (a few pairs: numpy's per-call cost was most of its ~100 µs); Chan's weight (B·Q·B)⁻¹ as
    B⁻¹·Q⁻¹·B⁻¹ (B diagonal)."""
    r0x, r0y, r0z = r[ref].tolist()
    rows, dl = r[used].tolist(), d[used].tolist()
    A = [(-2.0 * (x - r0x), -2.0 * (y - r0y), -2.0 * di) for (x, y, _), di in zip(rows, dl)]
    rr0 = r0x * r0x + r0y * r0y + r0z * r0z
    b = [di * di - (x * x + y * y + zi * zi) + rr0 + 2.0 * (zi - r0z) * z
         for (x, y, zi), di in zip(rows, dl)]
    qi = np.linalg.inv(q).tolist()
    W = qi
    theta = (0.0, 0.0, 0.0)
    for _ in range(2):  # pass 1: W = Q⁻¹; pass 2: Chan's W = (B Q B)⁻¹ with B from pass 1
        WA = [[sum([w * a[c] for w, a in zip(row, A)]) for c in range(3)] for row in W]
        N = [sum([a[i] * u[j] for a, u in zip(A, WA)]) for i, j in _UPPER3]   # Aᵀ·W·A
        Wb = [sum([w * bi for w, bi in zip(row, b)]) for row in W]
        g = [sum([a[i] * u for a, u in zip(A, Wb)]) for i in range(3)]        # Aᵀ·W·b
        theta = _solve_normal3(N, g, 'TDOA closed-form start: singular receiver geometry '
                                     '(receivers collinear in the plane?)')
        B = [max(math.sqrt((theta[0] - x) ** 2 + (theta[1] - y) ** 2 + (z - zi) ** 2), 1e-9)
             for x, y, zi in rows]
        W = [[w / (bi * bj) for w, bj in zip(row, B)] for row, bi in zip(qi, B)]
    return np.array(theta[:2])


_UPPER3 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
# Below this bound on cond₂(N) (spd3's trace / determinant bound) numpy's test cannot fail.
_COND_LIMIT = 1e12


def _solve_normal3(n6: list, g: list, message: str) -> tuple[float, float, float]:
    """N⁻¹·g for the normal matrix N (its upper triangle a00, a01, a02, a11, a12, a22): by
    Cholesky where the bound proves cond₂(N) ≤ 1e12, else numpy decides (cond > 1e12 or not
    finite: SingularGeometryError(message)) and solves."""
    L = cholesky_if_well_conditioned(n6, _COND_LIMIT)
    if L is not None:
        return cholesky_solve(L, g)
    N = symmetric(n6)
    if not np.all(np.isfinite(N)) or np.linalg.cond(N) > _COND_LIMIT:
        raise SingularGeometryError(message)
    x0, x1, x2 = np.linalg.solve(N, np.array(g)).tolist()
    return x0, x1, x2


def _model(xy, z, r, ref, used):
    h, J = _model_floats(float(xy[0]), float(xy[1]), float(z), r[used].tolist(),
                         r[ref].tolist())
    return np.array(h), np.array(J).reshape(-1, 2)


def _model_floats(x: float, y: float, z: float, receivers: list, ref_xyz: list
                  ) -> tuple[list, list]:
    """h_i(p) = |p − r_i| − |p − r_ref| and its Jacobian rows (∂/∂x, ∂/∂y) at p = (x, y, z)
    (``range_differences``); an emitter at a receiver is a SingularGeometryError here."""
    try:
        return range_differences(x, y, z, receivers, ref_xyz)
    except EmitterAtReceiverError as exc:
        raise SingularGeometryError(f'TDOA: {exc}') from None


def _normal_matrix(J: list, Wl: list) -> tuple[float, float, float]:
    """(a, b, c) of the 2 × 2 normal matrix Jᵀ·W·J = [[a, b], [b, c]] (W symmetric)."""
    wj = [(sum([w * j[0] for w, j in zip(row, J)]), sum([w * j[1] for w, j in zip(row, J)]))
          for row in Wl]
    return (sum([j[0] * u[0] for j, u in zip(J, wj)]), sum([j[0] * u[1] for j, u in zip(J, wj)]),
            sum([j[1] * u[1] for j, u in zip(J, wj)]))


def _cond2(a: float, b: float, c: float) -> float:
    """2-norm condition number of the symmetric positive semi-definite [[a, b], [b, c]] (its
    eigenvalue ratio λ₊² / det, closed form: np.linalg.cond's SVD cost ~10 µs); inf when
    singular, NaN when not finite."""
    lam = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)
    det = a * c - b * b
    return lam * lam / det if det > 0.0 else (math.inf if math.isfinite(lam) else math.nan)


def solve_full(receivers, ref: int, range_diffs, z: float, x0=None, cov=None,
               max_iter: int = 30, tol: float = 1e-10) -> TdoaFix:
    """Weighted Gauss–Newton TDOA fix with diagnostics (see solve for the arguments)."""
    r, ref, d, z, used = _check(receivers, ref, range_diffs, z)
    q = _pair_covariance(cov, r.shape[0], ref, used)
    m = used.size
    known_scale = q is not None
    if q is None:
        q = np.eye(m) + np.ones((m, m))
    W = np.linalg.inv(q)
    if x0 is None:
        try:
            xy = _chan_start(r, ref, d, z, q, used)
        except SingularGeometryError:
            xy = np.mean(r[np.append(used, ref), :2], axis=0)  # let Gauss–Newton decide
    else:
        xy = np.asarray(x0, dtype=float).reshape(-1)[:2].copy()
        if not np.all(np.isfinite(xy)):
            raise ValueError('x0 must be finite [m]')
    # The iterations on Python floats (a few pairs, a 2 × 2 normal matrix: numpy's per-call
    # cost on them was most of a fix's ~500 µs); the same equations, summed in another order.
    dm = d[used].tolist()
    Wl = W.tolist()
    rows, r0 = r[used].tolist(), r[ref].tolist()

    def cost_at(p):
        h, J = _model_floats(float(p[0]), float(p[1]), z, rows, r0)
        res = [a - b for a, b in zip(dm, h)]
        wr = [sum([w * e for w, e in zip(row, res)]) for row in Wl]
        return sum([e * u for e, u in zip(res, wr)]), wr, J

    cost, wr, J = cost_at(xy)
    it = 0
    for it in range(1, max_iter + 1):
        a, b, c = _normal_matrix(J, Wl)
        if not _cond2(a, b, c) <= 1e12:
            raise SingularGeometryError('TDOA: singular geometry (normal matrix not invertible)')
        g0 = sum([j[0] * u for j, u in zip(J, wr)])            # Jᵀ·W·res
        g1 = sum([j[1] * u for j, u in zip(J, wr)])
        det = a * c - b * b
        step_v = np.array([(c * g0 - b * g1) / det, (a * g1 - b * g0) / det])
        xy, cost, wr, J, step = backtrack(cost_at, xy, step_v, cost)
        if float(np.max(np.abs(step * step_v))) < tol or step < 1e-9:
            break
    a, b, c = _normal_matrix(J, Wl)
    if _cond2(a, b, c) > 1e12:
        raise SingularGeometryError('TDOA: singular geometry at the solution')
    det = a * c - b * b
    C = np.array([[c / det, -b / det], [-b / det, a / det]])       # (Jᵀ·W·J)⁻¹
    dof = m - 2
    if not known_scale:
        # no covariance given: unit-weight σ² estimated from the residuals (a-posteriori factor)
        C = C * (cost / dof if dof > 0 else 0.0)
    return TdoaFix(xy=xy, cov=C, chi2=cost, dof=dof, iterations=it, used=used)


def solve(receivers, ref: int, range_diffs, z: float, x0=None, cov=None) -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """2-D emitter position from range differences by weighted Gauss–Newton NLLS.

    receivers: (N, 3) receiver positions [m, map]; ref: index of the main receiver;
    range_diffs: (N,) [m] |p − r_i| − |p − r_ref| (the ref entry is ignored, NaN = unusable);
    z: known emitter height [m, map]; x0: optional start (x, y) [m] (else Chan stage-1);
    cov: covariance of range_diffs — None (equal, unknown σ: the returned covariance uses the
    residual-estimated σ²), a scalar σ² of each range [m²] (→ σ²(I + 11ᵀ)), (N,) per-receiver
    range variances (the ref entry is σ_ref²) or a full (N, N) matrix of the range differences.
    Returns (xy (2,) [m], cov (2, 2) [m²]). Raises ValueError for fewer than 3 usable pairs and
    SingularGeometryError (a ValueError) when the geometry does not determine the position.
    """
    fix = solve_full(receivers, ref, range_diffs, z, x0=x0, cov=cov)
    return fix.xy, fix.cov


def crlb(receivers, ref: int, xy, z: float, cov) -> np.ndarray:
    """Cramér–Rao bound (2, 2) [m²] of the 2-D position at xy for range-difference covariance cov
    (same forms as solve, except None). All receivers other than ref are used."""
    r = np.asarray(receivers, dtype=float)
    n = r.shape[0]
    used = np.array([i for i in range(n) if i != ref], dtype=int)
    q = _pair_covariance(cov, n, ref, used)
    if q is None:
        raise ValueError('crlb: cov is required')
    _, J = _model(np.asarray(xy, dtype=float), float(z), r, ref, used)
    return np.linalg.inv(J.T @ np.linalg.inv(q) @ J)
