"""Every lumitexel's cluster once clustering has its 2M - 1 BRDFs (the last step of Lensch et
al., section 5), judged by the shape of each BRDF rather than its level, and by the
lumitexel's neighbours where its own samples cannot tell (docs/decisions/0030).

The seed moves each lumitexel to ``argmin_j E_fj(L)``. Two things make that fail on painted
objects:

- **Level.** A material's albedo varies over the surface (pigment, glaze thickness), and a
  lumitexel 10% darker than its material's BRDF fits a cluster of another material better
  when the two differ only where the lumitexel has no sample (a lobe it never saw lit). So
  each lumitexel is compared with ``k f_j`` at its best brightness factor ``k``, held by a
  Gaussian prior on ``k - 1`` as wide as the factors of cluster j's own lumitexels spread
  (1.4826 times their median ``|log k|``): two materials that differ only in level stay
  apart, since each one's spread is small. Labels and spreads are settled in
  ``SPREAD_ROUNDS`` rounds.
- **Undecided lumitexels.** Chi-square is counted in units of the lumitexel's own reduced
  chi-square where that exceeds 1 (the model's misfit taken as noise, as for the fits'
  covariances). A lumitexel whose best cluster beats every other by less than ``DECIDED``
  is undecided: among its plausible clusters (within ``DECIDED`` of its best) it takes the
  one most of its ``NEIGHBOURS`` nearest decided lumitexels hold, for materials are painted
  in regions; its own best where none of them holds a plausible one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.lafortune_compiled import level_sum_arrays
from reconstruct.lumitexels import Samples

SPREAD_ROUNDS = 3
DECIDED = 9.0  # chi-square (scaled) by which a decided lumitexel's best cluster wins: 3 sigma
NEIGHBOURS = 8
MIN_MEMBERS = 20  # a cluster with fewer lumitexels takes the other clusters' median spread
SPREAD_FLOOR = 0.01  # the narrowest brightness prior, relative
SPREAD_DEFAULT = 0.1  # ... and the one used when no cluster has MIN_MEMBERS lumitexels


@dataclass(frozen=True)
class LevelSums:
    """Per lumitexel (n) and cluster (C), the weighted sums that give its chi-square under
    ``k f_j`` for any factor k: ``mm`` = sum |m|^2, ``mr`` = sum m.r, ``rr`` = sum |r|^2 (n, C),
    with m the cluster BRDF's prediction and r the samples, both weighted and mixed as in
    fitting (:class:`reconstruct.brdf_error.ErrorMetric`)."""

    mm: np.ndarray
    mr: np.ndarray
    rr: np.ndarray

    def chi2(self, k: np.ndarray | float) -> np.ndarray:
        """Chi-square (n, C) under ``k f_j`` (k broadcast against (n, C))."""
        return self.mm * k * k - 2.0 * self.mr * k + self.rr


def level_sums(params: np.ndarray, samples: Samples, n: int, metric: ErrorMetric) -> LevelSums:
    """:class:`LevelSums` of ``n`` lumitexels (``samples.owner`` in ``range(n)``) under the
    BRDFs ``params`` (C, P), in one compiled pass over the samples."""
    return LevelSums(*level_sum_arrays(params, samples, n, metric))


def cluster_spreads(factors: np.ndarray, labels: np.ndarray, clusters: int) -> np.ndarray:
    """Relative spread (C,) of the brightness factors ``factors`` (n,) of each cluster's
    lumitexels (``labels`` (n,)): 1.4826 median |log k|, at least ``SPREAD_FLOOR``."""
    logs = np.abs(np.log(np.maximum(factors, 1e-6)))
    spread = np.full(clusters, np.nan)
    for j in range(clusters):
        own = logs[labels == j]
        if len(own) >= MIN_MEMBERS:
            spread[j] = 1.4826 * np.median(own)
    fill = np.nanmedian(spread) if np.isfinite(spread).any() else SPREAD_DEFAULT
    return np.maximum(np.where(np.isfinite(spread), spread, fill), SPREAD_FLOOR)


@dataclass(frozen=True)
class Assignment:
    """``labels`` (n,) cluster of each lumitexel, ``decided`` (n,) whether its own samples
    chose it (else its neighbours did), ``factor`` (n,) its brightness factor under its
    cluster, ``spread`` (C,) each cluster's brightness spread."""

    labels: np.ndarray
    decided: np.ndarray
    factor: np.ndarray
    spread: np.ndarray


def assign(sums: LevelSums, counts: np.ndarray, positions: np.ndarray) -> Assignment:
    """Clusters of ``n`` lumitexels with samples (``counts`` (n,) > 0) at object-frame
    ``positions`` (n, 3) from their :class:`LevelSums` (module docstring)."""
    n, clusters = sums.mm.shape
    dof = np.maximum(3 * counts - 1, 1)[:, None]
    free = np.maximum(sums.mr / np.maximum(sums.mm, 1e-300), 0.0)
    scale = np.maximum(sums.chi2(free).min(axis=1, keepdims=True) / dof, 1.0)
    labels = sums.chi2(1.0).argmin(axis=1)
    rows = np.arange(n)
    for _ in range(SPREAD_ROUNDS):
        spread = cluster_spreads(free[rows, labels], labels, clusters)
        pull = scale / spread**2
        k = np.maximum((sums.mr + pull) / (sums.mm + pull), 0.0)
        cost = sums.chi2(k) / scale + (k - 1.0) ** 2 / spread**2
        labels = cost.argmin(axis=1)
    ordered = np.sort(cost, axis=1)
    decided = ordered[:, 1] - ordered[:, 0] >= DECIDED if clusters > 1 else np.ones(n, bool)
    undecided = np.nonzero(~decided)[0]
    if len(undecided) and decided.any():
        from scipy.spatial import cKDTree

        sure = np.nonzero(decided)[0]
        _, near = cKDTree(positions[sure]).query(positions[undecided],
                                                 min(NEIGHBOURS, len(sure)))
        near = near.reshape(len(undecided), -1)
        votes = np.zeros((len(undecided), clusters))
        for col in near.T:
            votes[np.arange(len(undecided)), labels[sure[col]]] += 1.0
        plausible = cost[undecided] <= ordered[undecided, :1] + DECIDED
        votes = np.where(plausible, votes, -1.0)
        own = labels[undecided]
        labels[undecided] = np.where(votes.max(axis=1) > 0, votes.argmax(axis=1), own)
    return Assignment(labels.astype(np.int32), decided, k[rows, labels], spread)
