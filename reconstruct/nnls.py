"""Non-negative least squares for many small problems at once (Lawson-Hanson, compiled).

Each problem is given by its normal equations: minimize ``t^T A t / 2 - b^T t`` over
``t >= 0`` with ``A`` (B, B) positive semi-definite and ``b`` (B,). Every problem runs the
active-set method to its KKT conditions, so the answer is exact, not an iteration count's
approximation. Compiled (numba, releasing the GIL), a problem with B = 6 costs a few hundred
floating-point operations, where batched numpy spent most of its time on temporaries of the
whole batch (docs/decisions/0014-compiled-nnls.md). :func:`nnls_one` is what the projection
kernel (:mod:`reconstruct.projection_kernel`) calls per lumitexel.
"""

from __future__ import annotations

import numba
import numpy as np

RIDGE = 1e-12  # relative to the diagonal: keeps a singular A solvable, changes no answer


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _solve_free(A: np.ndarray, b: np.ndarray, free: np.ndarray, z: np.ndarray,
                L: np.ndarray, y: np.ndarray, idx: np.ndarray) -> None:
    """``z`` (B,) = the solution of ``A[free, free] z = b[free]`` (Cholesky, a relative
    ridge on the diagonal), zero outside ``free``; ``L``, ``y``, ``idx`` are scratch."""
    size = b.shape[0]
    m = 0
    for i in range(size):
        z[i] = 0.0
        if free[i]:
            idx[m] = i
            m += 1
    for jj in range(m):
        j = idx[jj]
        s = A[j, j] * (1.0 + RIDGE) + RIDGE
        for kk in range(jj):
            s -= L[jj, kk] * L[jj, kk]
        L[jj, jj] = np.sqrt(max(s, 1e-300))
        for ii in range(jj + 1, m):
            s = A[idx[ii], j]
            for kk in range(jj):
                s -= L[ii, kk] * L[jj, kk]
            L[ii, jj] = s / L[jj, jj]
    for ii in range(m):
        s = b[idx[ii]]
        for kk in range(ii):
            s -= L[ii, kk] * y[kk]
        y[ii] = s / L[ii, ii]
    for ii in range(m - 1, -1, -1):
        s = y[ii]
        for kk in range(ii + 1, m):
            s -= L[kk, ii] * z[idx[kk]]
        z[idx[ii]] = s / L[ii, ii]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def nnls_one(A: np.ndarray, b: np.ndarray, tolerance: float, max_iterations: int,
              t: np.ndarray, free: np.ndarray, z: np.ndarray, L: np.ndarray, y: np.ndarray,
              idx: np.ndarray) -> None:
    """One problem's solution into ``t`` (B,) (``A`` (B, B), ``b`` (B,)); ``free`` (B,) bool,
    ``z``, ``y`` (B,), ``L`` (B, B) and ``idx`` (B,) int64 are scratch."""
    size = b.shape[0]
    scale = 1e-300
    for i in range(size):
        scale = max(scale, abs(b[i]))
    # Warm start: the unconstrained solution, its non-positive coordinates dropped until the
    # rest is positive, is feasible; most problems then already meet the KKT conditions.
    for i in range(size):
        free[i] = True
    _solve_free(A, b, free, z, L, y, idx)
    for _ in range(size):
        dropped = False
        for i in range(size):
            if free[i] and z[i] <= 0.0:
                free[i] = False
                dropped = True
        if not dropped:
            break
        _solve_free(A, b, free, z, L, y, idx)
    for i in range(size):
        t[i] = z[i] if free[i] and z[i] > 0.0 else 0.0
        free[i] = t[i] > 0.0
    for _ in range(max_iterations):
        best, most = -1, tolerance
        for i in range(size):
            if not free[i]:
                g = b[i]
                for j in range(size):
                    g -= A[i, j] * t[j]
                if g / scale > most:
                    best, most = i, g / scale
        if best < 0:
            return
        free[best] = True
        for _inner in range(size + 1):
            _solve_free(A, b, free, z, L, y, idx)
            alpha = np.inf
            for i in range(size):
                if free[i] and z[i] <= 0.0:
                    alpha = min(alpha, t[i] / (t[i] - z[i]))
            if alpha == np.inf:
                for i in range(size):
                    t[i] = z[i]
                break
            # Step from t towards z until the first free coordinate reaches zero.
            top = 0.0
            for i in range(size):
                t[i] += alpha * (z[i] - t[i])
                top = max(top, abs(t[i]))
            for i in range(size):
                if free[i] and t[i] <= 1e-15 * top:
                    free[i] = False
                if not free[i]:
                    t[i] = 0.0
