"""Compiled evaluations of Lafortune BRDFs over many samples (numba).

The same model as :mod:`reconstruct.lafortune`, evaluated sample by sample in one pass: no
temporaries of the whole sample set, the weights of :class:`reconstruct.brdf_error.
ErrorMetric` computed on the way, and the sums per lumitexel taken in the same loop. Every
kernel releases the GIL; the wrappers split long sample ranges over the cores at lumitexel
boundaries (samples are sorted by lumitexel, as :meth:`Lumitexels.samples` gives them).
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.lumitexels import Samples
from reconstruct.threads import cores, thread_map

PARALLEL_MIN = 50_000  # samples below which one thread is faster


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def channel_value(a: np.ndarray, c: int, zz: float, xy: float) -> float:
    """f_r (1/sr) of parameter vector ``a`` (P,) in channel ``c``, from ``uz vz`` and
    ``u.v - uz vz``."""
    v = a[c] / np.pi
    for k in range((a.shape[0] - 3) // 9):
        o = 3 + 9 * k
        base = a[o + c] * xy + a[o + 3 + c] * zz
        if base > 0.0:
            v += np.exp(a[o + 6 + c] * np.log(base))  # a fifth faster than pow, as exact
    return v


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def sample_weight(sigma: float, value: float, floor: float) -> float:
    """1 / standard deviation of one sample channel (:meth:`ErrorMetric.weights`)."""
    return 1.0 / np.sqrt(max(sigma * sigma + (floor * value) ** 2, 1e-30))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def mixed_error(d0: float, d1: float, d2: float, intensity_weight: float) -> float:
    """``s I + D`` of one difference (:meth:`ErrorMetric.sample_errors`)."""
    grey = (d0 + d1 + d2) / 3.0
    return (intensity_weight * 3.0 * grey * grey + (d0 - grey) ** 2 + (d1 - grey) ** 2
            + (d2 - grey) ** 2)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _errors(params: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray,
            value: np.ndarray, sigma: np.ndarray, owner: np.ndarray, floor: float,
            intensity_weight: float, weighted: bool, lo: int, hi: int,
            out: np.ndarray) -> None:
    d = np.empty(3)
    for s in range(lo, hi):
        zz = cos_i[s] * cos_o[s]
        xy = cos_io[s] - zz
        for j in range(params.shape[0]):
            for c in range(3):
                d[c] = channel_value(params[j], c, zz, xy) * cos_i[s] - value[s, c]
                if weighted:
                    d[c] *= sample_weight(sigma[s, c], value[s, c], floor)
            out[owner[s], j] += mixed_error(d[0], d[1], d[2], intensity_weight)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _level_sums(params: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray,
                value: np.ndarray, sigma: np.ndarray, owner: np.ndarray, floor: float,
                intensity_weight: float, lo: int, hi: int, mm: np.ndarray, mr: np.ndarray,
                rr: np.ndarray) -> None:
    mix = np.sqrt(intensity_weight) - 1.0
    m, r = np.empty(3), np.empty(3)
    for s in range(lo, hi):
        zz = cos_i[s] * cos_o[s]
        xy = cos_io[s] - zz
        o = owner[s]
        for c in range(3):
            r[c] = value[s, c] * sample_weight(sigma[s, c], value[s, c], floor)
        grey = mix * (r[0] + r[1] + r[2]) / 3.0
        own = 0.0
        for c in range(3):
            r[c] += grey
            own += r[c] * r[c]
        for j in range(params.shape[0]):
            for c in range(3):
                m[c] = channel_value(params[j], c, zz, xy) * cos_i[s] \
                    * sample_weight(sigma[s, c], value[s, c], floor)
            grey = mix * (m[0] + m[1] + m[2]) / 3.0
            for c in range(3):
                m[c] += grey
                mm[o, j] += m[c] * m[c]
                mr[o, j] += m[c] * r[c]
            rr[o, j] += own


def level_sum_arrays(params: np.ndarray, samples: Samples, n: int, metric: ErrorMetric
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per lumitexel (``samples.owner`` in ``range(n)``) and BRDF ``params`` (C, P), the sums
    |m|^2, m.r and |r|^2 (n, C) of the predictions m and samples r, both divided by the
    samples' standard deviations and mixed as in fitting (``reconstruct.assignment``)."""
    params = np.ascontiguousarray(np.atleast_2d(params), dtype=np.float64)
    owner = np.ascontiguousarray(samples.owner, dtype=np.int64)
    arrays = [np.ascontiguousarray(x, dtype=np.float64) for x in
              (samples.cos_i, samples.cos_o, samples.cos_io, samples.value, samples.sigma)]
    out = [np.zeros((n, len(params))) for _ in range(3)]
    thread_map(lambda r: _level_sums(params, *arrays, owner, float(metric.sigma_floor_rel),
                                     float(metric.intensity_weight), r[0], r[1], *out),
               sample_ranges(owner))
    return out[0], out[1], out[2]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def combined_value(bases: np.ndarray, weights: np.ndarray, j: int, o: int, c: int,
                   zz: float, xy: float) -> float:
    """f_r of channel ``c`` of ``sum_k weights[o, k] bases[j, k]``."""
    v = 0.0
    for k in range(bases.shape[1]):
        if weights[o, k] != 0.0:
            v += weights[o, k] * channel_value(bases[j, k], c, zz, xy)
    return v


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _combination(bases: np.ndarray, weights: np.ndarray, label: np.ndarray,
                 cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray, owner: np.ndarray,
                 value: np.ndarray, intensity_weight: float, lo: int, hi: int,
                 pred: np.ndarray, sums: np.ndarray) -> None:
    """Predictions into ``pred`` (S, 3) when it has rows, and into ``sums`` (3,) the summed
    error, squared value and components of the samples whose lumitexel has a label."""
    keep = pred.shape[0] > 0
    for s in range(lo, hi):
        o = owner[s]
        j = label[o]
        if j < 0:
            continue
        zz = cos_i[s] * cos_o[s]
        xy = cos_io[s] - zz
        d0 = combined_value(bases, weights, j, o, 0, zz, xy) * cos_i[s]
        d1 = combined_value(bases, weights, j, o, 1, zz, xy) * cos_i[s]
        d2 = combined_value(bases, weights, j, o, 2, zz, xy) * cos_i[s]
        if keep:
            pred[s, 0], pred[s, 1], pred[s, 2] = d0, d1, d2
        v0, v1, v2 = value[s, 0], value[s, 1], value[s, 2]
        sums[0] += mixed_error(d0 - v0, d1 - v1, d2 - v2, intensity_weight)
        sums[1] += v0 * v0 + v1 * v1 + v2 * v2
        sums[2] += 3.0


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _weighted_block(b: np.ndarray, zz: float, xy: float, w: float, jac: np.ndarray,
                    s: int) -> float:
    """``w f_r`` of one channel's block ``b`` (rho_d, then Cxy, Cz, N per lobe) at one
    sample; its derivatives into row ``s`` of ``jac`` when that has rows."""
    with_jac = jac.shape[0] > 0
    r = w * (b[0] / np.pi)
    if with_jac:
        jac[s, 0] = w / np.pi
    for k in range((b.shape[0] - 1) // 3):
        cxy, cz, n = b[1 + 3 * k], b[2 + 3 * k], b[3 + 3 * k]
        base = max(xy * cxy + zz * cz, 1e-300)
        log_base = np.log(base)
        lobe = np.exp(log_base * n) * w
        r += lobe
        if with_jac:
            jac[s, 3 + 3 * k] = lobe * log_base
            slope = lobe * n / base
            jac[s, 1 + 3 * k] = slope * xy
            jac[s, 2 + 3 * k] = slope * zz
    return r


@numba.njit(cache=True, nogil=True, error_model="numpy")
def channel_model(b: np.ndarray, zz: np.ndarray, xy: np.ndarray, wc: np.ndarray,
                  out: np.ndarray, jac: np.ndarray) -> None:
    """One channel's weighted model ``wc f_r`` (S,) of its block ``b`` (rho_d, then Cxy, Cz,
    N per lobe) at ``zz = uz vz`` and ``xy = u.v - uz vz`` (S,), into ``out``; with the
    Jacobian (S, 1 + 3K) into ``jac`` when it has rows. A lobe whose base is not positive is
    evaluated at a base of 1e-300 (value and derivatives vanish), as in
    :class:`reconstruct.fit.ChannelCost`."""
    for s in range(zz.shape[0]):
        out[s] = _weighted_block(b, zz[s], xy[s], wc[s], jac, s)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def basis_channel_model(blocks: np.ndarray, t: np.ndarray, zz: np.ndarray, xy: np.ndarray,
                        wc: np.ndarray, target: np.ndarray, out: np.ndarray,
                        jacs: tuple) -> None:
    """One channel's weighted residuals ``sum_k t_k wc f_k - target`` (S,) of the basis
    ``blocks`` (B, 1 + 3K) with per-sample weights ``t`` (S, B), into ``out``; block k's
    Jacobian (S, 1 + 3K) into ``jacs[k]`` when it has rows (a tuple of B arrays). As
    :func:`channel_model` block by block, in one pass."""
    for s in range(zz.shape[0]):
        r = -target[s]
        for b in range(blocks.shape[0]):
            r += _weighted_block(blocks[b], zz[s], xy[s], t[s, b] * wc[s], jacs[b], s)
        out[s] = r


def sample_ranges(owner: np.ndarray) -> list[tuple[int, int]]:
    """Ranges of the samples (owners (S,) sorted) for one thread per core, cut where the
    owner changes; one range when the owners are not sorted or the samples few."""
    count = len(owner)
    parts = cores() if count >= PARALLEL_MIN else 1
    if parts == 1 or np.any(owner[1:] < owner[:-1]):
        return [(0, count)]
    cuts = np.searchsorted(owner, owner[np.linspace(0, count - 1, parts + 1).astype(int)])
    cuts[-1] = count
    return [(int(lo), int(hi)) for lo, hi in itertools.pairwise(cuts) if hi > lo]


def error_sums(params: np.ndarray, samples: Samples, n: int, metric: ErrorMetric,
               weighted: bool = True) -> np.ndarray:
    """Summed sample errors ``s I + D`` (n, C) of ``n`` lumitexels (``samples.owner`` in
    ``range(n)``) under each BRDF ``params`` (C, P): of the differences divided by the
    samples' standard deviations when ``weighted`` (as in fitting), else in 1/sr."""
    params = np.ascontiguousarray(np.atleast_2d(params), dtype=np.float64)
    owner = np.ascontiguousarray(samples.owner, dtype=np.int64)
    arrays = [np.ascontiguousarray(x, dtype=np.float64) for x in
              (samples.cos_i, samples.cos_o, samples.cos_io, samples.value, samples.sigma)]
    ranges = sample_ranges(owner)
    out = np.zeros((n, len(params)))
    thread_map(lambda r: _errors(params, *arrays, owner, float(metric.sigma_floor_rel),
                                 float(metric.intensity_weight), weighted, r[0], r[1], out),
               ranges)
    return out


def combination(bases: np.ndarray, weights: np.ndarray, label: np.ndarray, samples: Samples,
                metric: ErrorMetric, predictions: bool = False,
                ) -> tuple[np.ndarray | None, np.ndarray]:
    """Each sample's lumitexel ``o`` as the BRDF ``sum_k weights[o, k] bases[label[o], k]``
    (``bases`` (C, B, P), ``weights`` (n, B), ``label`` (n,), -1: left out): the predictions
    (S, 3) in 1/sr when asked for (0 where left out), and the summed plain error ``s I + D``,
    squared value and sample components (3,) of the samples not left out."""
    bases = np.ascontiguousarray(bases, dtype=np.float64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    label = np.ascontiguousarray(label, dtype=np.int64)
    owner = np.ascontiguousarray(samples.owner, dtype=np.int64)
    cos = [np.ascontiguousarray(x, dtype=np.float64)
           for x in (samples.cos_i, samples.cos_o, samples.cos_io)]
    value = np.ascontiguousarray(samples.value, dtype=np.float64)
    pred = np.zeros((len(owner) if predictions else 0, 3))
    ranges = sample_ranges(owner) if len(owner) else []

    def part(r: tuple[int, int]) -> np.ndarray:
        sums = np.zeros(3)
        _combination(bases, weights, label, *cos, owner, value,
                     float(metric.intensity_weight), r[0], r[1], pred, sums)
        return sums

    totals = np.sum(thread_map(part, ranges), axis=0) if ranges else np.zeros(3)
    return (pred if predictions else None), totals
