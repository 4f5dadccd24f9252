"""Non-negative least squares for many small problems at once (Lawson-Hanson, batched).

Each problem is given by its normal equations: minimize ``t^T A t / 2 - b^T t`` over
``t >= 0`` with ``A`` (B, B) positive semi-definite and ``b`` (B,). Every step runs on all
unfinished problems together, with the batch as the last, contiguous axis (a B x B system
is B^3 / 6 numpy operations on vectors of the batch instead of one LAPACK call per problem);
a problem leaves when it meets the KKT conditions, so the answer is exact, not an iteration
count's approximation.
"""

from __future__ import annotations

import numpy as np

RIDGE = 1e-12  # relative to the diagonal: keeps a singular A solvable, changes no answer


def cholesky_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solutions (B, n) of symmetric positive definite systems ``A`` (B, B, n), ``b`` (B, n)."""
    size = len(b)
    L = [[None] * size for _ in range(size)]
    for j in range(size):
        s = A[j, j].copy()
        for k in range(j):
            s -= L[j][k] ** 2
        L[j][j] = np.sqrt(np.maximum(s, 1e-300))
        for i in range(j + 1, size):
            s = A[i, j].copy()
            for k in range(j):
                s -= L[i][k] * L[j][k]
            L[i][j] = s / L[j][j]
    y = []
    for i in range(size):
        s = b[i].copy()
        for k in range(i):
            s -= L[i][k] * y[k]
        y.append(s / L[i][i])
    x = [None] * size
    for i in reversed(range(size)):
        s = y[i]
        for k in range(i + 1, size):
            s = s - L[k][i] * x[k]
        x[i] = s / L[i][i]
    return np.stack(x)


def _solve_on(A: np.ndarray, b: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Solutions (B, n) of ``A[free, free] z = b[free]``, zero outside ``free`` (B, n)."""
    size = len(b)
    f = free.astype(A.dtype)
    M = A * f[:, None] * f[None, :]
    for i in range(size):
        M[i, i] = np.where(free[i], A[i, i] * (1 + RIDGE) + RIDGE, 1.0)
    return cholesky_solve(M, b * f) * f


def nnls_normal(A: np.ndarray, b: np.ndarray, tolerance: float = 1e-10,
                max_iterations: int | None = None) -> np.ndarray:
    """Exact NNLS solutions (B, n) of the normal equations ``A`` (B, B, n), ``b`` (B, n)
    (the batch last).

    ``tolerance`` is relative to each problem's scale (the largest of ``|b|``): a gradient
    component below it counts as zero.
    """
    size, n = b.shape
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    # Warm start: the unconstrained solution, its non-positive coordinates dropped until the
    # rest is positive, is feasible; most problems then already meet the KKT conditions.
    free = np.ones((size, n), dtype=bool)
    t = _solve_on(A, b, free)
    redo = np.nonzero((t <= 0).any(axis=0))[0]
    for _ in range(size):
        if len(redo) == 0:
            break
        fr = free[:, redo] & (t[:, redo] > 0)
        z = _solve_on(A[:, :, redo], b[:, redo], fr)
        free[:, redo], t[:, redo] = fr, z
        redo = redo[(fr & (z <= 0)).any(axis=0)]
    t = np.where(free & (t > 0), t, 0.0)
    free &= t > 0
    active = np.arange(n)
    for _ in range(max_iterations or 3 * size + 10):
        if len(active) == 0:
            break
        Aa, ba, ta, fa = A[:, :, active], b[:, active], t[:, active], free[:, active]
        grad = ba - np.einsum("ijn,jn->in", Aa, ta)
        grad = np.where(fa, -np.inf, grad / scale[active])
        best = grad.argmax(axis=0)
        cols = np.arange(len(active))
        go = grad[best, cols] > tolerance
        active, Aa, ba, ta, fa, best = (active[go], Aa[:, :, go], ba[:, go], ta[:, go],
                                        fa[:, go], best[go])
        fa[best, np.arange(len(active))] = True
        for _inner in range(size + 1):
            z = _solve_on(Aa, ba, fa)
            bad = fa & (z <= 0)
            stuck = bad.any(axis=0)
            if not stuck.any():
                ta = z
                break
            # Step from t towards z until the first free coordinate reaches zero.
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(bad, ta / (ta - z), np.inf)
            alpha = np.where(stuck, ratio.min(axis=0), 1.0)
            ta = ta + alpha * (z - ta)
            fa &= ~(stuck & (ta <= 1e-15 * np.abs(ta).max(axis=0)))
            ta = np.where(fa, ta, 0.0)
        t[:, active], free[:, active] = ta, fa
    return t
