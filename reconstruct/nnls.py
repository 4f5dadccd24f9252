"""Non-negative least squares for many small problems at once (Lawson-Hanson, compiled).

Each problem is given by its normal equations: minimize ``t^T A t / 2 - b^T t`` over
``t >= 0`` with ``A`` (B, B) positive semi-definite and ``b`` (B,). Every problem runs the
active-set method to its KKT conditions, so the answer is exact, not an iteration count's
approximation. A compiled loop (numba, releasing the GIL, so callers' threads run it on
several cores) spends a few hundred floating-point operations on a problem with B = 6, where
batched numpy spent most of its time on temporaries of the whole batch
(docs/decisions/0014-compiled-nnls.md).
"""

from __future__ import annotations

import numba
import numpy as np

RIDGE = 1e-12  # relative to the diagonal: keeps a singular A solvable, changes no answer


@numba.njit(cache=True, nogil=True)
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


@numba.njit(cache=True, nogil=True)
def _nnls_one(A: np.ndarray, b: np.ndarray, tolerance: float, max_iterations: int,
              t: np.ndarray, free: np.ndarray, z: np.ndarray, L: np.ndarray, y: np.ndarray,
              idx: np.ndarray) -> None:
    """One problem's solution into ``t`` (B,); the rest is scratch."""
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


@numba.njit(cache=True, nogil=True)
def _nnls_batch(A: np.ndarray, b: np.ndarray, tolerance: float,
                max_iterations: int) -> np.ndarray:
    size, n = b.shape
    out = np.zeros((size, n))
    Ap, bp, t, z, y = (np.empty((size, size)), np.empty(size), np.empty(size),
                       np.empty(size), np.empty(size))
    L, free, idx = np.empty((size, size)), np.empty(size, np.bool_), np.empty(size, np.int64)
    for p in range(n):
        for i in range(size):
            bp[i] = b[i, p]
            for j in range(size):
                Ap[i, j] = A[i, j, p]
        _nnls_one(Ap, bp, tolerance, max_iterations, t, free, z, L, y, idx)
        for i in range(size):
            out[i, p] = t[i]
    return out


def nnls_normal(A: np.ndarray, b: np.ndarray, tolerance: float = 1e-10,
                max_iterations: int | None = None) -> np.ndarray:
    """Exact NNLS solutions (B, n) of the normal equations ``A`` (B, B, n), ``b`` (B, n)
    (the batch last).

    ``tolerance`` is relative to each problem's scale (the largest of ``|b|``): a gradient
    component below it counts as zero.
    """
    size = b.shape[0]
    return _nnls_batch(np.asarray(A, dtype=np.float64), np.asarray(b, dtype=np.float64),
                       float(tolerance), int(max_iterations or 3 * size + 10))


@numba.njit(cache=True, nogil=True)
def _gram(M: np.ndarray, target: np.ndarray, owner: np.ndarray,
          n: int) -> tuple[np.ndarray, np.ndarray]:
    size, count, channels = M.shape
    A = np.zeros((size, size, n))
    b = np.zeros((size, n))
    acc, bacc, row = np.zeros((size, size)), np.zeros(size), np.empty(size)
    current = -1
    for s in range(count + 1):
        o = owner[s] if s < count else -1
        if o != current:  # a run of one problem's samples ends: add its sums
            if current >= 0:
                for k in range(size):
                    b[k, current] += bacc[k]
                    bacc[k] = 0.0
                    for m in range(k, size):
                        A[k, m, current] += acc[k, m]
                        acc[k, m] = 0.0
            current = o
        if s == count:
            break
        for c in range(channels):
            for k in range(size):
                row[k] = M[k, s, c]
            for k in range(size):
                bacc[k] += row[k] * target[s, c]
                for m in range(k, size):
                    acc[k, m] += row[k] * row[m]
    for k in range(size):
        for m in range(k):
            A[k, m, :] = A[m, k, :]
    return A, b


def normal_equations(M: np.ndarray, target: np.ndarray, owner: np.ndarray,
                     n: int) -> tuple[np.ndarray, np.ndarray]:
    """The normal equations ``A`` (B, B, n) and ``b`` (B, n) of ``n`` least-squares problems
    whose rows are samples: ``M`` (B, S, C) the B columns' values at each of S samples in C
    channels, ``target`` (S, C), ``owner`` (S,) the problem (``range(n)``) of each sample
    (fastest when each problem's samples are consecutive, as a lumitexel's are)."""
    return _gram(np.ascontiguousarray(M, dtype=np.float64),
                 np.ascontiguousarray(target, dtype=np.float64),
                 np.ascontiguousarray(owner, dtype=np.int64), int(n))
