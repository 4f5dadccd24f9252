"""Evaluating pyceres cost functions as the solver does, and their Jacobians by central
differences, for the tests of the calibration's costs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def evaluate(cost, params: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Residuals (R,) and Jacobian blocks (R, size) through the pyceres entry point
    ``Evaluate``."""
    residuals = np.zeros(cost.num_residuals())
    sizes = cost.parameter_block_sizes()
    jacobians = [np.zeros(cost.num_residuals() * s) for s in sizes]
    assert cost.Evaluate(params, residuals, jacobians)
    return residuals, [j.reshape(-1, s) for j, s in zip(jacobians, sizes, strict=True)]


def numeric_jacobian(f: Callable[[list[np.ndarray]], np.ndarray], params: list[np.ndarray],
                     block: int) -> np.ndarray:
    """Central differences (R, size) of ``f`` over parameter block ``block``, each step
    1e-6 of the parameter (at least 1e-6)."""
    cols = []
    for k in range(len(params[block])):
        step = 1e-6 * max(1.0, abs(params[block][k]))
        hi = [p.copy() for p in params]
        lo = [p.copy() for p in params]
        hi[block][k] += step
        lo[block][k] -= step
        cols.append((f(hi) - f(lo)) / (2 * step))
    return np.stack(cols, axis=1)
