"""The number of materials M, judged split by split from the data
(docs/decisions/0020-material-count.md).

The seed asks the user for M and forms 2M - 1 clusters. A split of the clustering finds a new
material when the clustering subset's lumitexels, each projected onto its cluster's basis
(:mod:`reconstruct.projection`), are explained better after it: a lumitexel counts as
explained better when its mean squared residual per sample channel, in units of its
samples' noise variance, falls by more than ``gain``, and as explained worse when it rises by
as much. A split whose net share (better minus worse) reaches ``share`` is a new material.
Projection takes up the variation within a material (a split along it leaves the projected
residuals where they were) and noise moves a residual by about one variance; a region of a
material no cluster has yet stays tens to thousands of variances off until a split gives it
its own BRDF.

With ``materials = "auto"`` the clustering splits on until ``lookahead`` splits in a row
find no new material, and M is one more than the splits that found one; the reconstruction
then keeps the clustering at 2M - 1 clusters. With a given M, the splits up to 2M - 1
clusters (at least M + 1) are judged all the same, and a count that contradicts M is said in
one line.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import ClusterSettings, ClusterState, snapshot, split_largest, start
from reconstruct.lafortune_compiled import combination
from reconstruct.lumitexels import Lumitexels, Samples
from reconstruct.projection import cluster_adjacency, cluster_bases
from reconstruct.projection_kernel import project_lumitexels

log = logging.getLogger("lumirig.reconstruct")


@dataclass(frozen=True)
class CountRule:
    """``gain`` (noise variances per sample channel) a lumitexel's projected residual must
    fall by to count as explained better; ``share`` of the subset's lumitexels, net, that a
    split must explain better to be a new material; ``lookahead`` splits in a row that find
    none before "auto" stops; the projection's ``basis_size`` and ``prior``."""

    gain: float = 25.0
    share: float = 0.03
    lookahead: int = 2
    basis_size: int = 4
    prior: float = 0.01


@dataclass
class Count:
    """What the splits showed: one row per cluster count (``splits``), the materials
    ``found`` (1 + the splits that found a new one), whether that is a lower bound only
    (``at_least``: the last split tried still found one), the ``given`` M (None: auto) and
    the ``rule`` that judged them."""

    given: int | None
    rule: CountRule
    splits: list[dict[str, Any]] = field(default_factory=list)

    @property
    def found(self) -> int:
        return 1 + sum(row["new_material"] for row in self.splits[1:])

    @property
    def at_least(self) -> bool:
        return bool(self.splits) and self.splits[-1]["clusters"] > 1 and \
            self.splits[-1]["new_material"]

    @property
    def chosen(self) -> int:
        return self.found if self.given is None else self.given

    def remark(self) -> str | None:
        """One line when the given M contradicts the data, else None."""
        if self.given is None or self.given == self.found or \
                (self.at_least and self.found < self.given):
            return None
        head = (f"the data show {'at least ' if self.at_least else ''}{self.found} materials, "
                f"not the {self.given} given (clustering.materials): ")
        tail = f" (a material needs {self.rule.share:.0%}); try --materials auto"
        new = [r for r in self.splits[1:] if r["new_material"]]
        if self.found > self.given:
            last = new[-1]
            return (head + f"the split to {last['clusters']} clusters explained "
                    f"{last['better_share']:.0%} of the lumitexels better" + tail)
        after = [r for r in self.splits[1:] if r["clusters"] > (new[-1]["clusters"] if new
                                                                 else 1)]
        best = max(0.0, *(r["better_share"] for r in after))
        return (head + f"no split past {after[0]['clusters'] - 1} clusters explained more than "
                f"{best:.1%} of the lumitexels better" + tail)

    def to_json(self) -> dict[str, Any]:
        """The count as ``clusters.json`` keeps it (docs/formats.md)."""
        return {"given": self.given, "found": self.found, "at_least": self.at_least,
                "chosen": self.chosen,
                "rule": {"gain": self.rule.gain, "share": self.rule.share,
                         "lookahead": self.rule.lookahead},
                "splits": self.splits}


def projected_misfit(state: ClusterState, samples: Samples, positions: np.ndarray,
                     metric: ErrorMetric, rule: CountRule) -> tuple[np.ndarray, float]:
    """Each subset lumitexel's mean squared residual per sample channel (n,), in units of its
    samples' noise variance, projected onto its cluster's basis (``positions`` (n, 3), m,
    give the clusters' neighbourhoods); and the relative RMS (plain, as the seed's figures)."""
    n = len(state.labels)
    params = state.params
    adjacency = cluster_adjacency(positions, state.labels, len(params))
    bases = cluster_bases(params, rule.basis_size, adjacency)
    weights, _ = project_lumitexels(bases, state.labels, samples, metric, rule.prior)
    predicted, sums = combination(bases, weights, state.labels, samples, metric,
                                  predictions=True)
    d = metric.mix((predicted - samples.value) * metric.weights(samples))
    per_sample = (d**2).sum(axis=1) / 3.0
    counts = np.bincount(samples.owner, minlength=n)
    misfit = np.bincount(samples.owner, per_sample, minlength=n) / np.maximum(counts, 1)
    return misfit, float(np.sqrt(sums[0] / sums[1])) if sums[1] > 0 else float("nan")


def count_and_cluster(lumitexels: Lumitexels, subset: np.ndarray, metric: ErrorMetric,
                      settings: ClusterSettings, given: int | None, rule: CountRule,
                      progress=None) -> tuple[ClusterState, Count]:
    """Split clustering of ``subset`` (n,) with every split judged by ``rule``: for a
    ``given`` M up to 2M - 1 clusters (judging up to M + 1), for None (auto) until
    ``rule.lookahead`` splits in a row find no new material; the state at 2 * chosen - 1
    clusters (fewer when no cluster could be split further) and the count."""
    tick = progress or (lambda *a: None)
    state, samples = start(lumitexels, subset, metric, settings)
    positions = lumitexels.position[subset]
    count = Count(given, rule)
    states = {1: snapshot(state)}
    before, rel = projected_misfit(state, samples, positions, metric, rule)
    count.splits.append(split_row(1, before, rel, None, rule))
    limit = 2 * 64 - 1 if given is None else max(2 * given - 1, given + 1)
    idle = 0

    def total() -> int:
        if given is not None:
            return limit
        return max(len(state.fits) + rule.lookahead - idle, 2 * count.found - 1)

    tick("clustering", 1, total())
    while len(state.fits) < limit:
        if given is None and idle >= rule.lookahead and \
                len(state.fits) >= 2 * count.found - 1:
            break
        if not split_largest(state, samples, metric, settings):
            break
        after, rel = projected_misfit(state, samples, positions, metric, rule)
        row = split_row(len(state.fits), after, rel, before, rule)
        count.splits.append(row)
        idle = 0 if row["new_material"] else idle + 1
        before = after
        states[len(state.fits)] = snapshot(state)
        tick("clustering", len(state.fits), total())
    wanted = 2 * count.chosen - 1
    reached = max(c for c in states if c <= wanted)
    if reached < wanted:
        log.warning("reconstruct: no cluster can be split further; %d clusters", reached)
    return states[reached], count


def split_row(clusters: int, misfit: np.ndarray, rel: float, before: np.ndarray | None,
              rule: CountRule) -> dict[str, Any]:
    """The row of ``Count.splits`` for ``clusters`` clusters: the subset's projected
    ``misfit`` (n,) now and ``before`` (n,) the split (None for one cluster), ``rel`` the
    relative RMS; the net share explained better, and whether that makes a new material."""
    row: dict[str, Any] = {"clusters": clusters, "misfit_mean": float(misfit.mean()),
                           "misfit_median": float(np.median(misfit)), "p_rms_rel": rel,
                           "better_share": None, "new_material": False}
    if before is not None:
        change = before - misfit
        share = float((change > rule.gain).mean() - (change < -rule.gain).mean())
        row.update(better_share=share, new_material=share >= rule.share)
    return row
