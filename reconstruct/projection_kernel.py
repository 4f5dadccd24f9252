"""The projection of lumitexels onto BRDF bases, compiled (numba): per lumitexel, its
weighted design rows from the basis BRDFs at its samples, their normal equations, the pull
of the prior and the exact NNLS solve, in one pass over its samples (no design matrix of the
whole sample set). Threads take ranges of lumitexels."""

from __future__ import annotations

import numba
import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.lafortune_compiled import channel_value, mixed_error, sample_weight
from reconstruct.lumitexels import Samples
from reconstruct.nnls import nnls_one
from reconstruct.threads import core_ranges, thread_map

PARALLEL_MIN = 5_000  # lumitexels below which one thread is faster


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _add_rows(row: np.ndarray, target: np.ndarray, A: np.ndarray, b: np.ndarray) -> None:
    """Adds one sample's rows ``row`` (B, 3) and ``target`` (3,) to the upper triangle of
    ``A`` (B, B) and to ``b`` (B,)."""
    size = row.shape[0]
    for k in range(size):
        b[k] += row[k, 0] * target[0] + row[k, 1] * target[1] + row[k, 2] * target[2]
        for m in range(k, size):
            A[k, m] += row[k, 0] * row[m, 0] + row[k, 1] * row[m, 1] + row[k, 2] * row[m, 2]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _solve(A: np.ndarray, b: np.ndarray, prior: float, tolerance: float, max_iterations: int,
           t: np.ndarray, free: np.ndarray, z: np.ndarray, L: np.ndarray, y: np.ndarray,
           idx: np.ndarray) -> None:
    """Completes ``A`` from its upper triangle, adds the prior and solves into ``t``."""
    size = b.shape[0]
    trace = 0.0
    for k in range(size):
        trace += A[k, k]
        for m in range(k):
            A[k, m] = A[m, k]
    if prior > 0.0:
        strength = prior * trace / size
        for k in range(size):
            A[k, k] += strength
        b[0] += strength
    nnls_one(A, b, tolerance, max_iterations, t, free, z, L, y, idx)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _project_range(bases: np.ndarray, label: np.ndarray, fixed: np.ndarray,
                   offsets: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
                   cos_io: np.ndarray, value: np.ndarray, sigma: np.ndarray, floor: float,
                   intensity_weight: float, prior: float, tolerance: float,
                   max_iterations: int, lo: int, hi: int, out: np.ndarray,
                   sums: np.ndarray) -> None:
    size = bases.shape[1]
    mix = np.sqrt(intensity_weight) - 1.0
    A, b = np.empty((size, size)), np.empty(size)
    row, target = np.empty((size, 3)), np.empty(3)
    t, z, y = np.empty(size), np.empty(size), np.empty(size)
    L, free, idx = np.empty((size, size)), np.empty(size, np.bool_), np.empty(size, np.int64)
    longest = 0
    for p in range(lo, hi):
        longest = max(longest, offsets[p + 1] - offsets[p])
    plain = np.empty((longest, size, 3))  # f_r cos(theta_i) of each basis BRDF, 1/sr
    for p in range(lo, hi):
        j = label[p]
        if j < 0:
            continue
        A[:, :] = 0.0
        b[:] = 0.0
        first = offsets[p]
        for s in range(first, offsets[p + 1]):
            zz = cos_i[s] * cos_o[s]
            xy = cos_io[s] - zz
            for c in range(3):
                w = sample_weight(sigma[s, c], value[s, c], floor)
                target[c] = value[s, c] * w
                for k in range(size):
                    f = channel_value(bases[j, k], c, zz, xy) * cos_i[s]
                    plain[s - first, k, c] = f
                    row[k, c] = f * w
            if mix != 0.0:  # intensity weight s != 1 (ErrorMetric.mix)
                grey = mix * (target[0] + target[1] + target[2]) / 3.0
                for c in range(3):
                    target[c] += grey
                for k in range(size):
                    grey = mix * (row[k, 0] + row[k, 1] + row[k, 2]) / 3.0
                    for c in range(3):
                        row[k, c] += grey
            _add_rows(row, target, A, b)
        if fixed[p]:
            t[:] = 0.0
            t[0] = 1.0
        else:
            _solve(A, b, prior, tolerance, max_iterations, t, free, z, L, y, idx)
        out[p] = t
        for s in range(first, offsets[p + 1]):
            d0 = d1 = d2 = 0.0
            for k in range(size):
                d0 += t[k] * plain[s - first, k, 0]
                d1 += t[k] * plain[s - first, k, 1]
                d2 += t[k] * plain[s - first, k, 2]
            v0, v1, v2 = value[s, 0], value[s, 1], value[s, 2]
            sums[0] += mixed_error(d0 - v0, d1 - v1, d2 - v2, intensity_weight)
            sums[1] += v0 * v0 + v1 * v1 + v2 * v2
            sums[2] += 3.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rows_range(rows: np.ndarray, targets: np.ndarray, offsets: np.ndarray, prior: float,
                tolerance: float, max_iterations: int, lo: int, hi: int,
                out: np.ndarray) -> None:
    size = rows.shape[1]
    A, b = np.empty((size, size)), np.empty(size)
    t, z, y = np.empty(size), np.empty(size), np.empty(size)
    L, free, idx = np.empty((size, size)), np.empty(size, np.bool_), np.empty(size, np.int64)
    for p in range(lo, hi):
        A[:, :] = 0.0
        b[:] = 0.0
        for s in range(offsets[p], offsets[p + 1]):
            _add_rows(rows[s], targets[s], A, b)
        _solve(A, b, prior, tolerance, max_iterations, t, free, z, L, y, idx)
        out[p] = t


def project_rows(rows: np.ndarray, targets: np.ndarray, offsets: np.ndarray,
                 prior: float = 0.0, tolerance: float = 1e-10) -> np.ndarray:
    """The same solve as :func:`project_lumitexels` from design rows given ready: ``rows``
    (S, B, 3) and ``targets`` (S, 3) of every sample (weighted and mixed), lumitexel ``i``
    owning samples ``offsets[i]:offsets[i + 1]``; weights (n, B). What the benchmark and the
    tests set against SciPy on the same rows."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    targets = np.ascontiguousarray(targets, dtype=np.float64)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    n, size = len(offsets) - 1, rows.shape[1]
    out = np.zeros((n, size))
    thread_map(lambda r: _rows_range(rows, targets, offsets, float(prior), float(tolerance),
                                     3 * size + 10, r[0], r[1], out), core_ranges(n, PARALLEL_MIN))
    return out


def project_lumitexels(bases: np.ndarray, label: np.ndarray, samples: Samples,
                       metric: ErrorMetric, prior: float = 0.0, tolerance: float = 1e-10,
                       fixed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """NNLS weights (n, B) of ``n`` lumitexels (``label`` (n,): the cluster whose basis in
    ``bases`` (C, B, P) each is projected onto, -1: none, weights 0) from their ``samples``
    (``owner`` in ``range(n)``), weighted and mixed as in fitting; ``prior`` > 0 adds
    ``prior * mean(diag A) |t - (1, 0, ...)|^2`` to each lumitexel's least squares; those
    ``fixed`` (n,) keep the plain cluster BRDF (weights 1, 0, ...). Also the summed plain
    error ``s I + D``, squared value and sample components (3,) of the labelled lumitexels'
    samples under their weights (as :func:`reconstruct.lafortune_compiled.combination`)."""
    bases = np.ascontiguousarray(bases, dtype=np.float64)
    label = np.ascontiguousarray(label, dtype=np.int64)
    n, size = len(label), bases.shape[1]
    fixed = np.zeros(n, dtype=np.bool_) if fixed is None else \
        np.ascontiguousarray(fixed, dtype=np.bool_)
    owner = np.asarray(samples.owner, dtype=np.int64)
    order = slice(None) if np.all(owner[1:] >= owner[:-1]) else np.argsort(owner, kind="stable")
    offsets = np.searchsorted(owner[order], np.arange(n + 1)).astype(np.int64)
    arrays = [np.ascontiguousarray(x[order], dtype=np.float64) for x in
              (samples.cos_i, samples.cos_o, samples.cos_io, samples.value, samples.sigma)]
    out = np.zeros((n, size))

    def run(r: tuple[int, int]) -> np.ndarray:
        sums = np.zeros(3)
        _project_range(bases, label, fixed, offsets, *arrays, float(metric.sigma_floor_rel),
                       float(metric.intensity_weight), float(prior), float(tolerance),
                       3 * size + 10, r[0], r[1], out, sums)
        return sums

    return out, np.sum(thread_map(run, core_ranges(n, PARALLEL_MIN)), axis=0)
