"""The jets' per-vertex least squares, compiled: one cubic height field per vertex.

For each vertex the normal equations of :mod:`reconstruct.jet_fit`'s cubic are summed over
its neighbours in one pass (no (vertices, neighbours, 10) design matrix), solved, and turned
into the vertex's move along its normal and its fitted normal; the vertices are split over
the cores (numba, nogil).
"""

from __future__ import annotations

import numba
import numpy as np

from reconstruct.threads import core_ranges, thread_map

PARALLEL_MIN = 2048  # vertices below which one thread is faster
TERMS = 10  # 1, x, y, x^2, xy, y^2, x^3, x^2 y, x y^2, y^3
RIDGE = 1e-9  # added to the normal equations' diagonal: a neighbourhood of one line still solves


@numba.njit(cache=True, nogil=True)
def _fit_rows(lo: int, hi: int, v: np.ndarray, n: np.ndarray, distance: np.ndarray,
              idx: np.ndarray, at: np.ndarray, radii: np.ndarray, same_side_cos: float,
              shift: np.ndarray, fitted: np.ndarray, residual: np.ndarray) -> None:
    """Rows ``lo:hi`` of ``at``: into ``shift`` (c,), ``fitted`` (c, 3) and ``residual``
    (c,)."""
    a = np.empty(TERMS)
    ata = np.empty((TERMS, TERMS))
    atz = np.empty(TERMS)
    for r in range(lo, hi):
        i = at[r]
        radius = radii[r]
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        if abs(n0) < 0.9:
            t0, t1, t2 = 0.0, n2, -n1
        else:
            t0, t1, t2 = -n2, 0.0, n0
        length = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        t0, t1, t2 = t0 / length, t1 / length, t2 / length
        b0, b1, b2 = n1 * t2 - n2 * t1, n2 * t0 - n0 * t2, n0 * t1 - n1 * t0
        ata[:] = 0.0
        atz[:] = 0.0
        ztz = 0.0
        for j in range(idx.shape[1]):
            q = idx[r, j]
            if n[q, 0] * n0 + n[q, 1] * n1 + n[q, 2] * n2 <= same_side_cos:
                continue
            p0, p1, p2 = v[q, 0] - v[i, 0], v[q, 1] - v[i, 1], v[q, 2] - v[i, 2]
            x = (p0 * t0 + p1 * t1 + p2 * t2) / radius
            y = (p0 * b0 + p1 * b1 + p2 * b2) / radius
            z = p0 * n0 + p1 * n1 + p2 * n2
            d = distance[r, j] / radius
            w = np.exp(-d * d)
            a[0], a[1], a[2], a[3], a[4] = 1.0, x, y, x * x, x * y
            a[5], a[6], a[7], a[8], a[9] = y * y, x * x * x, x * x * y, x * y * y, y * y * y
            ztz += w * z * z
            for k in range(TERMS):
                wk = w * a[k]
                atz[k] += wk * z
                for m in range(k, TERMS):
                    ata[k, m] += wk * a[m]
        for k in range(TERMS):
            ata[k, k] += RIDGE
            for m in range(k):
                ata[k, m] = ata[m, k]
        c = np.linalg.solve(ata, atz)
        l0, l1 = -c[1] / radius, -c[2] / radius
        norm = np.sqrt(l0 * l0 + l1 * l1 + 1.0)
        l0, l1, l2 = l0 / norm, l1 / norm, 1.0 / norm
        explained = 0.0
        for k in range(TERMS):
            explained += c[k] * atz[k]
        residual[r] = np.sqrt(max(ztz - explained, 0.0) / max(ata[0, 0], 1e-300))
        shift[r] = c[0]
        fitted[r, 0] = l0 * t0 + l1 * b0 + l2 * n0
        fitted[r, 1] = l0 * t1 + l1 * b1 + l2 * n1
        fitted[r, 2] = l0 * t2 + l1 * b2 + l2 * n2


def fit_jets(v: np.ndarray, n: np.ndarray, distance: np.ndarray, idx: np.ndarray,
             at: np.ndarray, radius: float | np.ndarray, same_side_cos: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For vertices ``at`` (c,) of ``v`` (V, 3) with unit normals ``n`` (V, 3) and
    neighbours ``idx`` (c, k) at ``distance`` (c, k): the move along the normal onto the
    fitted cubic (c,; the unit of ``v``), the fitted unit normal (c, 3) and the weighted
    RMS distance (c,; the unit of ``v``) of the neighbours from the fitted cubic.
    Neighbours are weighted by ``exp(-(distance / radius)^2)``, ``radius`` one for all or
    one per vertex (c,); those whose normal is not within ``same_side_cos`` of the vertex's
    are left out."""
    c = len(at)
    shift, fitted, residual = np.empty(c), np.empty((c, 3)), np.empty(c)
    radii = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64), (c,)))
    args = (np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(n, dtype=np.float64),
            np.ascontiguousarray(distance, dtype=np.float64),
            np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(at, dtype=np.int64),
            radii, float(same_side_cos), shift, fitted, residual)
    thread_map(lambda r: _fit_rows(r[0], r[1], *args), core_ranges(c, PARALLEL_MIN))
    return shift, fitted, residual
