"""Split clustering of lumitexels into 2M - 1 BRDFs (Lensch et al., section 5).

Start with one cluster of a subset of the lumitexels, chosen to include those that saw a
highlight. Repeatedly take the cluster with the largest summed error, split its BRDF into two
at ``a +- tau * sigma * e`` (``e`` the covariance's principal axis, see below), and iterate:
assign each of its lumitexels to the better of the two, refit both, until no lumitexel moves.
Then every subset lumitexel moves to its best cluster and the clusters are refitted, until
stable. At 2M - 1 clusters, every lumitexel of the object goes to its cluster by
:mod:`reconstruct.assignment` (by the BRDFs' shapes, and by its neighbours where undecided).

The step: the seed writes ``tau * lambda * e`` with ``lambda`` the covariance's largest
eigenvalue. An eigenvalue is a variance (units of a parameter squared) and shrinks as
1/samples, so a large cluster would split into two nearly equal BRDFs; here ``sigma`` is the
standard deviation along ``e`` that one lumitexel's samples would give, ``sqrt(lambda * n)``
for a cluster of ``n`` lumitexels (docs/decisions/0010-split-step.md).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from dataclasses import dataclass, field

import numpy as np

from reconstruct.assignment import Assignment, LevelSums, assign, level_sums
from reconstruct.brdf_error import ErrorMetric
from reconstruct.chunk_map import ChunkMap, InProcess
from reconstruct.fit import Fit, bounds, fit_brdf, scaled_covariance
from reconstruct.lafortune import n_params
from reconstruct.lafortune_compiled import combination, error_sums
from reconstruct.lobe_peak import PEAK_BOUND_LOG10, peak_log10
from reconstruct.lobe_revival import revival_start
from reconstruct.lumitexels import Lumitexels, Samples
from reconstruct.threads import thread_map

log = logging.getLogger("lumirig.reconstruct")
CHUNK_SAMPLES = 1 << 20


@dataclass
class ClusterState:
    """The clusters during clustering: ``fits`` (C,), ``labels`` (n,) cluster of each subset
    lumitexel, ``first`` the one BRDF of the whole subset, and the ``history`` of splits."""

    fits: list[Fit]
    labels: np.ndarray
    first: Fit
    history: list[dict] = field(default_factory=list)

    @property
    def params(self) -> np.ndarray:
        """(C, P) parameter vectors."""
        return np.stack([f.params for f in self.fits])


def error_matrix(params: np.ndarray, samples: Samples, n: int,
                 metric: ErrorMetric) -> np.ndarray:
    """E_f(L) (n, C) of every lumitexel (``samples.owner`` in ``range(n)``) under every BRDF
    ``params`` (C, P), weighted as in fitting."""
    count = np.bincount(samples.owner, minlength=n)
    return error_sums(params, samples, n, metric) / np.maximum(count, 1)[:, None]


def assign_all(params: np.ndarray, lumitexels: Lumitexels, metric: ErrorMetric,
               progress=None, chunks: ChunkMap | None = None
               ) -> tuple[np.ndarray, np.ndarray, Assignment]:
    """Cluster (L,) of every lumitexel (-1 without samples) by
    :func:`reconstruct.assignment.assign`, its error E_f(L) (L,) under its cluster's BRDF
    (NaN without samples) and the assignment's details (over the lumitexels with samples);
    the sums come in chunks of about ``CHUNK_SAMPLES`` samples (run by ``chunks``, by default
    in this process)."""
    tick = progress or (lambda *a: None)
    run = chunks or InProcess()
    n = len(lumitexels)
    pieces = sample_chunks(lumitexels)
    work = ((lumitexels.samples(sel), len(sel)) for sel in pieces)
    results = run(_sums_piece, (params, metric), work, len(pieces),
                  lambda d, t: tick("assignment", d, t))
    sums = LevelSums(*(np.concatenate([getattr(r, f) for r in results]) if results else
                       np.zeros((0, len(params))) for f in ("mm", "mr", "rr")))
    has = np.nonzero(lumitexels.counts > 0)[0]
    counts = lumitexels.counts[has]
    picked = LevelSums(sums.mm[has], sums.mr[has], sums.rr[has])
    result = assign(picked, counts, lumitexels.position[has])
    labels = np.full(n, -1, dtype=np.int32)
    errors = np.full(n, np.nan)
    labels[has] = result.labels
    errors[has] = picked.chi2(1.0)[np.arange(len(has)), result.labels] / counts
    return labels, errors, result


def _sums_piece(shared: tuple[np.ndarray, ErrorMetric], item: tuple[Samples, int]) -> LevelSums:
    """:class:`LevelSums` of one chunk of n lumitexels (their samples and n)."""
    params, metric = shared
    samples, n = item
    return level_sums(params, samples, n, metric)


def choose_subset(lumitexels: Lumitexels, fraction: float, min_samples: int,
                  rng: np.random.Generator, minimum: int = 2000,
                  maximum: int = 50000) -> np.ndarray:
    """Lumitexel indices for clustering, ``fraction`` of all (between ``minimum`` and
    ``maximum``): half of them those whose samples came closest to the mirror direction
    (likely highlights), the rest drawn at random; only lumitexels with at least
    ``min_samples`` samples."""
    eligible = np.nonzero(lumitexels.counts >= min_samples)[0]
    size = min(len(eligible), maximum,
               max(round(fraction * len(lumitexels)), minimum))
    if size == len(eligible):
        return eligible
    best = np.full(len(lumitexels), -np.inf)
    for sel in sample_chunks(lumitexels):  # not all samples as float64 at once
        s = lumitexels.samples(sel)
        counts = lumitexels.counts[sel]
        has = counts > 0
        if not has.any():
            continue
        best[sel[has]] = np.maximum.reduceat(2 * s.cos_i * s.cos_o - s.cos_io,
                                             (np.cumsum(counts) - counts)[has])
    best = best[eligible]
    top = np.argsort(-best, kind="stable")[: size // 2]
    rest = np.setdiff1d(np.arange(len(eligible)), top)
    drawn = rng.choice(rest, size - len(top), replace=False)
    return eligible[np.sort(np.r_[top, drawn])]


@dataclass(frozen=True)
class ClusterSettings:
    """``clusters`` to reach (2M - 1), ``lobes``, ``tau`` the split step, ``max_rounds`` of
    assignment and refit per split, ``max_iterations`` of LM per fit, ``max_samples`` one
    fit uses at most."""

    clusters: int
    lobes: int = 1
    tau: float = 0.5
    max_rounds: int = 20
    settled: float = 0.0
    max_iterations: int = 50
    max_samples: int = 50_000


def _fit(samples: Samples, n: int, members: np.ndarray, metric: ErrorMetric,
         settings: ClusterSettings, start: np.ndarray | None,
         covariance: bool = False) -> Fit | None:
    """The BRDF of the lumitexels ``members`` (None when their samples are too few). LM runs
    on at most ``settings.max_samples`` of their samples, drawn at random (tens of
    thousands pin a dozen parameters; four times as many gained 0.7% of C-RMS on the full
    scale, at several times the time: decision 0037); the covariance comes from all of them.
    A lobe the fit leaves dead is restarted (:mod:`reconstruct.lobe_revival`)."""
    mask = np.zeros(n, dtype=bool)
    mask[members] = True
    sub = samples.take(mask[samples.owner])
    if 3 * len(sub) < 4 * n_params(settings.lobes) or len(members) < 2:
        return None
    drawn = sub
    if len(sub) > settings.max_samples:
        rng = np.random.default_rng(len(sub))
        drawn = sub.take(np.sort(rng.choice(len(sub), settings.max_samples, replace=False)))
    def run(begin: np.ndarray | None) -> Fit:
        return fit_brdf(drawn, metric, settings.lobes, start=begin,
                        max_iterations=settings.max_iterations, tolerance=1e-8,
                        covariance=False)

    fit = run(start)
    again = revival_start(fit, drawn, metric)
    if again is not None:
        retry = run(again)
        log.debug("reconstruct: dead lobe restarted, chi2 %.6g -> %.6g", fit.chi2, retry.chi2)
        if retry.chi2 < fit.chi2:
            fit = retry
    if not covariance:
        return fit
    cov = scaled_covariance(sub, metric, fit.params, settings.lobes, fit.reduced_chi2)
    return dataclasses.replace(fit, covariance=cov)


STEP_REACH = 10.0


def _split_start(fit: Fit, covariance: np.ndarray, members: int, tau: float,
                 lobes: int) -> tuple[np.ndarray, ...]:
    values, vectors = np.linalg.eigh(covariance)
    lam, e = max(values[-1], 0.0), vectors[:, -1]
    step = tau * np.sqrt(lam * members) * e
    # A direction the samples hardly determine (a huge eigenvalue) would throw the starts so
    # far that the lobes overflow and LM cannot take a first step: no parameter moves by more
    # than ten times its own size (plus 0.1) from the fit.
    reach = np.max(np.abs(step) / (np.abs(fit.params) + 0.1)) / STEP_REACH
    step = step / max(1.0, float(reach) if np.isfinite(reach) else 1.0)
    lower, upper = bounds(lobes)

    def starts(t: float) -> np.ndarray:
        return np.clip(fit.params + np.outer([t, -t], step), lower, upper)

    # Both starts inside the lobe-peak bound that fitting holds (a start past it would spend
    # LM's steps on the penalty): the step is shortened by bisection where it must be.
    pair = starts(1.0)
    if peak_log10(pair).max() > PEAK_BOUND_LOG10:
        inside, outside = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (inside + outside)
            inside, outside = (mid, outside) if peak_log10(starts(mid)).max() <= \
                PEAK_BOUND_LOG10 else (inside, mid)
        pair = starts(inside)
    return pair[0], pair[1], lam


def split_cluster(samples: Samples, n: int, members: np.ndarray, fit: Fit,
                  metric: ErrorMetric, settings: ClusterSettings) -> tuple[list, list, dict]:
    """Split one cluster: two (members, fit) pairs and what happened; empty lists when the
    cluster cannot be split (one side stays empty or too small to fit)."""
    mask = np.zeros(n, dtype=bool)
    mask[members] = True
    sub = samples.take(mask[samples.owner])
    cov = scaled_covariance(sub, metric, fit.params, settings.lobes, fit.reduced_chi2)
    a1, a2, lam = _split_start(fit, cov, len(members), settings.tau, settings.lobes)
    params = np.stack([a1, a2])
    labels = None
    fits: list[Fit | None] = [None, None]
    rounds = 0
    for rounds in range(1, settings.max_rounds + 1):
        e = error_matrix(params, sub, n, metric)[members]
        new = (e[:, 1] < e[:, 0]).astype(np.int32)
        if labels is not None and \
                np.count_nonzero(new != labels) <= settings.settled * len(members):
            break
        labels = new
        groups = [members[labels == k] for k in (0, 1)]
        fits = thread_map(lambda k, g=groups, p=params: _fit(sub, n, g[k], metric, settings,
                                                             p[k]), (0, 1))
        if any(f is None for f in fits):
            return [], [], {"eigenvalue": lam, "rounds": rounds, "split": False}
        params = np.stack([f.params for f in fits])
    groups = [members[labels == k] for k in (0, 1)]
    info = {"eigenvalue": float(lam), "rounds": rounds, "split": True,
            "sizes": [len(g) for g in groups]}
    return groups, fits, info


def start(lumitexels: Lumitexels, subset: np.ndarray, metric: ErrorMetric,
          settings: ClusterSettings) -> tuple[ClusterState, Samples]:
    """One cluster of the lumitexels ``subset`` (n,), and their samples."""
    samples = lumitexels.samples(subset)
    n = len(subset)
    first = _fit(samples, n, np.arange(n), metric, settings, None)
    if first is None:
        raise ValueError(f"{len(samples)} samples of {n} lumitexels are too few to fit a BRDF")
    return ClusterState([first], np.zeros(n, dtype=np.int32), first), samples


def split_largest(state: ClusterState, samples: Samples, metric: ErrorMetric,
                  settings: ClusterSettings) -> bool:
    """Split the cluster with the largest summed error that can be split (trying the next
    largest when one cannot), then move every lumitexel to its best cluster; False (the
    state unchanged but for its history) when none can."""
    n = len(state.labels)
    unsplittable: set[int] = set()
    while True:
        e = error_matrix(state.params, samples, n, metric)
        own = e[np.arange(n), state.labels]
        totals = np.bincount(state.labels, weights=own, minlength=len(state.fits))
        order = [c for c in np.argsort(-totals) if c not in unsplittable]
        if not order:
            return False
        c = int(order[0])
        members = np.nonzero(state.labels == c)[0]
        groups, fits, info = split_cluster(samples, n, members, state.fits[c], metric, settings)
        info.update({"cluster": c, "error": float(totals[c])})
        state.history.append(info)
        if groups:
            break
        unsplittable.add(c)
    state.fits[c] = fits[0]
    state.fits.append(fits[1])
    state.labels[groups[1]] = len(state.fits) - 1
    _reassign(state, samples, n, metric, settings)
    return True


def snapshot(state: ClusterState) -> ClusterState:
    """A copy of ``state`` that later splits leave as it is."""
    return dataclasses.replace(state, fits=list(state.fits), labels=state.labels.copy(),
                               history=list(state.history))


def cluster(lumitexels: Lumitexels, subset: np.ndarray, metric: ErrorMetric,
            settings: ClusterSettings, progress=None) -> ClusterState:
    """Split clustering of the lumitexels ``subset`` (n,) up to ``settings.clusters``."""
    tick = progress or (lambda *a: None)
    state, samples = start(lumitexels, subset, metric, settings)
    tick("clustering", 1, settings.clusters)
    while len(state.fits) < settings.clusters:
        if not split_largest(state, samples, metric, settings):
            log.warning("reconstruct: no cluster can be split further; %d clusters",
                        len(state.fits))
            break
        tick("clustering", len(state.fits), settings.clusters)
    return state


def _reassign(state: ClusterState, samples: Samples, n: int, metric: ErrorMetric,
              settings: ClusterSettings) -> None:
    """Move every lumitexel to its best cluster and refit the changed ones, until stable."""
    for _ in range(settings.max_rounds):
        e = error_matrix(state.params, samples, n, metric)
        new = e.argmin(axis=1).astype(np.int32)
        moved = new != state.labels
        if np.count_nonzero(moved) <= settings.settled * n:
            return
        changed = np.unique(np.r_[state.labels[moved], new[moved]])
        state.labels = new

        def refit(c: int, labels: np.ndarray = new) -> Fit | None:
            return _fit(samples, n, np.nonzero(labels == c)[0], metric, settings,
                        state.fits[c].params)

        for c, fit in zip(changed, thread_map(refit, changed), strict=True):
            if fit is not None:
                state.fits[c] = fit


def sample_chunks(lumitexels: Lumitexels) -> list[np.ndarray]:
    """Consecutive lumitexel ranges of about ``CHUNK_SAMPLES`` samples each."""
    cuts = np.searchsorted(lumitexels.offsets,
                           np.arange(0, lumitexels.n_samples + 1, CHUNK_SAMPLES))
    bounds = np.unique(np.r_[0, cuts, len(lumitexels)])
    return [np.arange(lo, hi) for lo, hi in itertools.pairwise(bounds)]


def rms_under(params: np.ndarray, labels: np.ndarray, lumitexels: Lumitexels,
              metric: ErrorMetric) -> tuple[float, float]:
    """RMS (1/sr) and relative RMS (:mod:`reconstruct.brdf_error`) over every sample when
    each lumitexel is represented by the BRDF ``params[labels]`` (lumitexels labelled -1
    are left out)."""
    totals = np.zeros(3)  # error, squared values, sample components
    ones = np.ones((len(lumitexels), 1))
    for sel in sample_chunks(lumitexels):
        totals += combination(params[:, None], ones[sel], labels[sel],
                              lumitexels.samples(sel), metric)[1]
    if totals[2] == 0:
        return float("nan"), float("nan")
    return float(np.sqrt(totals[0] / totals[2])), float(np.sqrt(totals[0] / totals[1]))


def refit_on_sample(fits: list[Fit], lumitexels: Lumitexels, metric: ErrorMetric,
                    settings: ClusterSettings, rng: np.random.Generator,
                    per_cluster: int) -> list[Fit]:
    """Each cluster's BRDF refitted to the lumitexels it wins among a random sample of the
    object's (``per_cluster`` per cluster on average): the clustering subset leans towards
    highlights by design, the object's lumitexels do not. A cluster left with too few
    samples keeps its fit."""
    has = np.nonzero(lumitexels.counts > 0)[0]
    size = min(len(has), per_cluster * len(fits))
    drawn = np.sort(rng.choice(has, size, replace=False))
    samples = lumitexels.samples(drawn)
    labels = error_matrix(np.stack([f.params for f in fits]), samples, size,
                          metric).argmin(axis=1)

    def refit(c: int) -> Fit:
        new = _fit(samples, size, np.nonzero(labels == c)[0], metric, settings,
                   fits[c].params, covariance=True)
        return new if new is not None else fits[c]

    return thread_map(refit, range(len(fits)))
