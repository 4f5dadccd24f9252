"""The final assignment of lumitexels to clusters: by each BRDF's shape under a brightness
factor, and by the neighbours where a lumitexel's own samples cannot tell."""

from __future__ import annotations

import numpy as np

from reconstruct.assignment import LevelSums, assign, level_sums
from reconstruct.brdf_error import ErrorMetric
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Samples
from sim.reconstruction_errors import adjusted_rand_index
from tests.test_fit import directions

NOISE = 0.01
BROAD = np.r_[0.5, 0.32, 0.16, [-0.95] * 3, [0.95] * 3, [12.0] * 3]
SHARP = np.r_[0.5, 0.32, 0.16, [-1.0] * 3, [1.0] * 3, [60.0] * 3]
SIDE = 60  # lumitexels on a SIDE x SIDE grid of 1 mm


def _plate(brdfs: list[np.ndarray], region: np.ndarray, level: np.ndarray, samples: int,
           seed: int) -> Samples:
    """``samples`` samples per lumitexel of ``level`` (L,) times its region's BRDF, random
    direction pairs, relative noise NOISE."""
    rng = np.random.default_rng(seed)
    n = len(region)
    owner = np.repeat(np.arange(n), samples)
    u, v = directions(len(owner), rng), directions(len(owner), rng)
    cos = u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
    clean = np.zeros((len(owner), 3))
    for j, a in enumerate(brdfs):
        own = region[owner] == j
        clean[own] = reflectance(a, *(c[own] for c in cos))
    clean *= level[owner, None]
    sigma = NOISE * clean + 1e-4
    return Samples(*cos, clean + sigma * rng.normal(size=clean.shape), sigma, owner)


def _grid() -> np.ndarray:
    x, y = np.meshgrid(np.arange(SIDE), np.arange(SIDE))
    return np.c_[x.ravel(), y.ravel(), np.zeros(SIDE * SIDE)] * 1e-3


def test_a_lobe_unseen_is_not_mistaken_for_another_material_by_its_level() -> None:
    # Two materials with one albedo, a broad and a sharp lobe, over a plate whose brightness
    # varies by 10% (a painted object's pigment): with few samples the plain least error
    # sends the darker lumitexels of the broad one to the sharp one.
    p = _grid()
    region = (np.hypot(p[:, 0] - 0.03, p[:, 1] - 0.03) < 0.015).astype(int)
    level = 1.0 + 0.1 * np.sin(p[:, 0] * 400.0) * np.cos(p[:, 1] * 300.0)
    s = _plate([BROAD, SHARP], region, level, 6, 0)
    sums = level_sums(np.stack([BROAD, SHARP]), s, len(p), ErrorMetric())
    plain = sums.chi2(1.0).argmin(axis=1)
    result = assign(sums, np.full(len(p), 6), p)
    assert adjusted_rand_index(plain, region) < 0.8
    assert adjusted_rand_index(result.labels, region) > 0.95
    assert 0.3 < result.decided.mean() < 0.95
    right = result.labels == region  # each one's factor is its own brightness
    assert np.median(np.abs(result.factor[right] - level[right])) < 0.01
    assert 0.02 < result.spread[0] < 0.1


def test_materials_that_differ_in_level_alone_stay_apart() -> None:
    p = _grid()
    region = (p[:, 0] > 0.03).astype(int)
    level = 1.0 + 0.05 * np.sin(p[:, 1] * 500.0)
    bright = BROAD.copy()
    bright[:3] *= 1.6
    s = _plate([BROAD, bright], region, level, 6, 1)
    result = assign(level_sums(np.stack([BROAD, bright]), s, len(p), ErrorMetric()),
                    np.full(len(p), 6), p)
    assert adjusted_rand_index(result.labels, region) > 0.999
    assert result.decided.all() and (result.spread < 0.1).all()


def _pair(theta_i: float, phi_i: float, theta_o: float, phi_o: float) -> np.ndarray:
    """Light and view directions (2, 3) at polar angles ``theta`` and azimuths ``phi``, rad."""
    return np.array([[np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t)]
                     for t, f in ((theta_i, phi_i), (theta_o, phi_o))])


def test_only_undecided_lumitexels_follow_their_neighbours() -> None:
    # Two lone lumitexels of the sharp material among broad ones: the one with a sample in
    # its highlight keeps its cluster, the one whose samples are all far from the mirror
    # direction cannot tell and takes its neighbours'.
    p = _grid()
    region = np.zeros(len(p), dtype=int)
    lit, unlit = SIDE * 20 + 20, SIDE * 40 + 40
    region[[lit, unlit]] = 1
    s = _plate([BROAD, SHARP], region, np.ones(len(p)), 8, 2)
    far = [_pair(0.5, 0.0, 0.5, 0.1 * k) for k in range(8)]  # light and view on one side
    for index, pairs in ((lit, [_pair(0.5, 0.0, 0.5, np.pi), *far[1:]]), (unlit, far)):
        rows = np.nonzero(s.owner == index)[0]
        u, v = np.array([q[0] for q in pairs]), np.array([q[1] for q in pairs])
        s.cos_i[rows], s.cos_o[rows] = u[:, 2], v[:, 2]
        s.cos_io[rows] = np.einsum("ij,ij->i", u, v)
        s.value[rows] = reflectance(SHARP, s.cos_i[rows], s.cos_o[rows], s.cos_io[rows])
        s.sigma[rows] = NOISE * s.value[rows] + 1e-4
    result = assign(level_sums(np.stack([BROAD, SHARP]), s, len(p), ErrorMetric()),
                    np.full(len(p), 8), p)
    assert (result.labels[region == 0] == 0).mean() > 0.99
    assert result.decided[lit] and result.labels[lit] == 1
    assert not result.decided[unlit] and result.labels[unlit] == 0


def test_scatter_the_noise_model_does_not_explain_widens_the_doubt() -> None:
    # Samples 15% off their BRDF at random while their sigma says 1% (a misfit the model
    # lacks): counted in the lumitexel's own reduced chi-square the spurious differences
    # decide fewer lumitexels, and those follow their neighbours.
    p = _grid()
    region = (p[:, 0] > 0.03).astype(int)
    s = _plate([BROAD, SHARP], region, np.ones(len(p)), 8, 3)
    s.value[:] *= 1.0 + 0.15 * np.random.default_rng(4).normal(size=(len(s.value), 1))
    result = assign(level_sums(np.stack([BROAD, SHARP]), s, len(p), ErrorMetric()),
                    np.full(len(p), 8), p)
    assert (result.labels == region).mean() > 0.98
    assert result.decided.mean() < 0.9


def test_a_factor_few_samples_hold_is_pulled_to_one_by_its_clusters_spread() -> None:
    # 100 well-measured lumitexels a factor exp(+-0.1) off their cluster's BRDF set its spread
    # (1.4826 x 0.1); one whose samples weigh as much as that prior (free factor 2) lands
    # halfway, at the posterior mean; each lumitexel's reduced chi-square is 1.
    n, dof = 101, 3 * 10 - 1
    factor = np.exp(np.where(np.arange(n) % 2 == 0, 0.1, -0.1))
    sigma = 1.4826 * 0.1
    mm = np.full(n, 1e6)
    mm[-1] = 1.0 / sigma**2
    factor[-1] = 2.0
    mr = mm * factor
    sums = LevelSums(mm[:, None], mr[:, None], (mr**2 / mm + dof)[:, None])
    result = assign(sums, np.full(n, 10), np.zeros((n, 3)))
    np.testing.assert_allclose(result.spread, [sigma], rtol=1e-9)
    np.testing.assert_allclose(result.factor[-1], 1.5, rtol=1e-6)
    pull = 1.0 / sigma**2
    np.testing.assert_allclose(result.factor, (mr + pull) / (mm + pull), rtol=1e-9)


def test_neighbours_cannot_give_a_cluster_the_samples_rule_out() -> None:
    # A lone broad-lobe lumitexel, all samples far from its mirror directions (undecided
    # between the broad and the sharp lobe), amid a green material its colour rules out:
    # it keeps a cluster of its own albedo.
    green = BROAD.copy()
    green[:3] = [0.1, 0.45, 0.15]
    p = _grid()
    region = np.full(len(p), 2)
    lone = SIDE * 30 + 30
    region[lone] = 0
    s = _plate([BROAD, SHARP, green], region, np.ones(len(p)), 8, 5)
    rows = np.nonzero(s.owner == lone)[0]
    pairs = [_pair(0.5, 0.0, 0.5, 0.1 * k) for k in range(8)]
    u, v = np.array([q[0] for q in pairs]), np.array([q[1] for q in pairs])
    s.cos_i[rows], s.cos_o[rows] = u[:, 2], v[:, 2]
    s.cos_io[rows] = np.einsum("ij,ij->i", u, v)
    s.value[rows] = reflectance(BROAD, s.cos_i[rows], s.cos_o[rows], s.cos_io[rows])
    s.sigma[rows] = NOISE * s.value[rows] + 1e-4
    result = assign(level_sums(np.stack([BROAD, SHARP, green]), s, len(p), ErrorMetric()),
                    np.full(len(p), 8), p)
    assert not result.decided[lone] and result.labels[lone] in (0, 1)
    assert (result.labels[region == 2] == 2).mean() > 0.99


def test_level_sums_are_those_of_the_weighted_mixed_residuals() -> None:
    # The compiled sums against the plain formula: m and r divided by the samples' sigma
    # (with the metric's floor) and mixed, for a metric that trusts intensity less.
    p = _grid()[:200]
    region = (p[:, 0] > 0.02).astype(int)
    s = _plate([BROAD, SHARP], region, np.ones(len(p)), 5, 6)
    metric = ErrorMetric(intensity_weight=0.3, sigma_floor_rel=0.02)
    sums = level_sums(np.stack([BROAD, SHARP]), s, len(p), metric)
    w = metric.weights(s)
    r = metric.mix(w * s.value)
    for j, a in enumerate((BROAD, SHARP)):
        m = metric.mix(w * reflectance(a, s.cos_i, s.cos_o, s.cos_io))
        for got, want in ((sums.mm, m * m), (sums.mr, m * r), (sums.rr, r * r)):
            np.testing.assert_allclose(got[:, j], np.bincount(s.owner, want.sum(axis=1),
                                                              len(p)), rtol=1e-10)
    chi2 = sums.chi2(1.0)[:, 0]
    direct = np.bincount(s.owner, metric.sample_errors(
        w * (reflectance(BROAD, s.cos_i, s.cos_o, s.cos_io) - s.value)), len(p))
    np.testing.assert_allclose(chi2, direct, rtol=1e-8, atol=1e-9)
