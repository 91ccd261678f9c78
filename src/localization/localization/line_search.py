"""Backtracking step control shared by the Gauss–Newton solvers (bearing LS, TDOA)."""

from __future__ import annotations

from typing import Callable

import numpy as np


def backtrack(cost_at: Callable, x: np.ndarray, dx: np.ndarray, cost: float,
              project: Callable[[np.ndarray], np.ndarray] | None = None, max_halvings: int = 30):
    """Halve the Gauss–Newton step ``dx`` until the cost does not increase.

    ``cost_at(x) -> (cost, residuals, jacobian)``; ``project`` maps a candidate back onto the
    parameter space (e.g. wraps a heading). Returns ``(x, cost, residuals, jacobian, step)`` of
    the accepted candidate (the last one tried if none is accepted).
    """
    step = 1.0
    for _ in range(max_halvings):
        xn = x + step * dx
        if project is not None:
            xn = project(xn)
        cn, rn, jn = cost_at(xn)
        if cn <= cost * (1.0 + 1e-12) + 1e-300:
            break
        step *= 0.5
    return xn, cn, rn, jn, step
