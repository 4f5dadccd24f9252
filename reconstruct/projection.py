"""Projection of every lumitexel onto its cluster's basis of BRDFs (Lensch et al., 6).

A lumitexel's BRDF is ``sum_k t_k f_k`` over its cluster's basis with ``t >= 0``: a linear
least-squares problem per lumitexel (weighted and mixed like the fits): its normal
equations, built from its samples, solved exactly by the NNLS of :mod:`reconstruct.nnls`, in
the compiled loop of :mod:`reconstruct.projection_kernel`. A lumitexel with fewer than
``min_samples`` samples keeps the plain cluster BRDF (``t = (1, 0, ...)``). A weak prior
pulls every lumitexel's weights towards that too: the samples of one lumitexel (a handful)
leave some weights undetermined, and unheld they make wild predictions for light and view
directions no sample saw (measured on held-out images: 3.5x the noise floor without it,
1.2x with a prior of 0.01).

The basis of cluster j: its BRDF, the same with the diffuse albedo halved and with the
exponents times 1.5 (the seed's two derived BRDFs), then the other clusters' BRDFs, most
similar first (L1 distance of f_r cos over :func:`reconstruct.directions.direction_pairs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.chunk_map import ChunkMap, InProcess
from reconstruct.cluster import sample_chunks
from reconstruct.directions import direction_pairs
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Lumitexels, Samples
from reconstruct.projection_kernel import project_lumitexels

DIFFUSE_FACTOR = 0.5
EXPONENT_FACTOR = 1.5


def cluster_adjacency(positions: np.ndarray, labels: np.ndarray, clusters: int,
                      neighbours: int = 8, sample: int = 50_000, seed: int = 0) -> np.ndarray:
    """How often (C, C) a lumitexel of one cluster has one of another among its
    ``neighbours`` nearest lumitexels (object-frame ``positions`` (L, 3), ``labels`` (L,), -1
    unassigned), over a random sample of up to ``sample`` lumitexels; symmetric, zero
    diagonal. Neighbours farther than 3 median nearest-neighbour spacings (across a gap in
    the surface) do not count."""
    from scipy.spatial import cKDTree

    ok = np.nonzero(labels >= 0)[0]
    out = np.zeros((clusters, clusters))
    if len(ok) <= neighbours:
        return out
    pick = np.random.default_rng(seed).choice(ok, min(sample, len(ok)), replace=False)
    distance, index = cKDTree(positions[ok]).query(positions[pick], neighbours + 1)
    near = distance[:, 1:] <= 3.0 * np.median(distance[:, 1])
    own = np.repeat(labels[pick], neighbours).reshape(-1, neighbours)
    np.add.at(out, (own[near], labels[ok][index[:, 1:]][near]), 1.0)
    np.fill_diagonal(out, 0.0)
    return out + out.T


def cluster_bases(params: np.ndarray, size: int,
                  adjacency: np.ndarray | None = None) -> np.ndarray:
    """Initial bases (C, size, P) of clusters with BRDFs ``params`` (C, P): each cluster's
    own BRDF, one more diffuse and one with sharper lobes, then the BRDFs of the clusters it
    borders on the surface (``adjacency`` (C, C) from :func:`cluster_adjacency`, most shared
    boundary first), then of the most similar clusters."""
    lobes = (params.shape[1] - 3) // 9
    cos = direction_pairs(24)
    values = np.stack([reflectance(a, *cos).ravel() for a in params])
    out = np.empty((len(params), size, params.shape[1]))
    for j, a in enumerate(params):
        diffuse, sharper = a.copy(), a.copy()
        diffuse[:3] *= DIFFUSE_FACTOR
        for k in range(lobes):
            sharper[9 + 9 * k: 12 + 9 * k] *= EXPONENT_FACTOR
        similar = np.argsort(np.abs(values - values[j]).sum(axis=1), kind="stable")
        bordering = [] if adjacency is None else [
            c for c in np.argsort(-adjacency[j], kind="stable") if adjacency[j, c] > 0]
        others = [*bordering, *(c for c in similar if c not in bordering)]
        candidates = [a, diffuse, sharper, *(params[c] for c in others if c != j)]
        while len(candidates) < size:  # a lone cluster: more perturbations of its own BRDF
            extra = candidates[-1].copy()
            extra[:3] *= DIFFUSE_FACTOR
            candidates.append(extra)
        out[j] = np.stack(candidates[:size])
    return out


@dataclass(frozen=True)
class Projected:
    """Per lumitexel (L): ``weights`` (L, B) over its cluster's basis (0 without samples),
    ``fallback`` (L,) whether it kept the plain cluster BRDF; the RMS (1/sr) and relative
    RMS over all samples (:mod:`reconstruct.brdf_error`)."""

    weights: np.ndarray
    fallback: np.ndarray
    rms: float
    rms_rel: float


def project_samples(basis: np.ndarray, s: Samples, n: int, metric: ErrorMetric,
                    prior: float = 0.0) -> np.ndarray:
    """NNLS weights (n, B) of ``n`` lumitexels (``s.owner`` in ``range(n)``) over ``basis``
    (B, P), weighted and mixed as in fitting; ``prior`` > 0 adds ``prior * mean(diag A)
    |t - (1, 0, ...)|^2`` per lumitexel, a pull towards the plain cluster BRDF that holds
    the weights no sample determines."""
    return project_lumitexels(basis[None], np.zeros(n, dtype=np.int64), s, metric, prior)[0]


def project(lumitexels: Lumitexels, labels: np.ndarray, bases: np.ndarray,
            metric: ErrorMetric, min_samples: int, prior: float = 0.0,
            progress=None, chunks: ChunkMap | None = None) -> Projected:
    """Project every lumitexel (``labels`` (L,), -1: none) onto its cluster's basis
    ``bases`` (C, B, P), in chunks of lumitexels (``prior``: see :func:`project_samples`;
    ``chunks`` runs them, by default in this process)."""
    tick = progress or (lambda *a: None)
    run = chunks or InProcess()
    n, size = len(lumitexels), bases.shape[1]
    weights = np.zeros((n, size))
    fallback = (lumitexels.counts < min_samples) & (labels >= 0)
    pieces = sample_chunks(lumitexels)
    work = ((lumitexels.samples(sel), labels[sel], fallback[sel]) for sel in pieces)
    results = run(_project_piece, (bases, metric, prior), work, len(pieces),
                  lambda d, t: tick("projection", d, t))
    totals = np.zeros(3)  # error, squared values, sample components
    for sel, (w, sums) in zip(pieces, results, strict=True):
        weights[sel] = w
        totals += sums
    rms = float(np.sqrt(totals[0] / max(totals[2], 1)))
    rel = float(np.sqrt(totals[0] / totals[1])) if totals[1] > 0 else float("nan")
    return Projected(weights, fallback, rms, rel)


def _project_piece(shared: tuple[np.ndarray, ErrorMetric, float],
                   item: tuple[Samples, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Weights (n, B) of one chunk of n lumitexels (their samples, labels (n,) and whether
    each keeps the plain cluster BRDF (n,)), and the chunk's error sums (3,)."""
    bases, metric, prior = shared
    s, label, fixed = item
    return project_lumitexels(bases, label, s, metric, prior, fixed=fixed)
