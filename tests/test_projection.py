"""Batched NNLS against SciPy's, projection onto a basis, and PFA on synthetic samples."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from reconstruct.brdf_error import ErrorMetric
from reconstruct.fit import channel_indices
from reconstruct.lafortune import reflectance
from reconstruct.lafortune_compiled import combination
from reconstruct.lumitexels import Samples
from reconstruct.pfa import BasisChannelCost, pfa
from reconstruct.projection import cluster_bases, project_samples
from reconstruct.projection_kernel import project_lumitexels, project_rows
from tests.test_fit import TRUE, directions


def _solve(M: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The compiled exact NNLS of problems with rows ``M`` (n, rows, B) and targets ``r``
    (n, rows), the rows taken three at a time as one sample's channels."""
    n, rows, size = M.shape
    per = rows // 3
    return project_rows(M.reshape(n * per, 3, size).transpose(0, 2, 1), r.reshape(n * per, 3),
                        np.arange(n + 1) * per)


@pytest.mark.parametrize("size", [1, 3, 6])
def test_batched_nnls_matches_scipy(size: int) -> None:
    rng = np.random.default_rng(size)
    n, rows = 3000, 18
    M = rng.random((n, rows, size))
    M[:, :, 1:] += 0.7 * M[:, :, :1]  # correlated columns: many solutions touch the bound
    truth = np.maximum(rng.normal(size=(n, size)), 0)
    r = np.einsum("nrb,nb->nr", M, truth) + 0.1 * rng.normal(size=(n, rows))
    r[:50] = -np.abs(r[:50])  # nothing positive fits these: t = 0
    if size > 1:
        M[50:100, :, -1] = M[50:100, :, 0]  # duplicate columns: singular normal equations
    t = _solve(M, r)
    ref = np.array([nnls(M[i], r[i])[0] for i in range(n)])
    assert np.all(t >= 0) and np.all(t[:50] == 0)

    def cost(x: np.ndarray) -> np.ndarray:
        return ((np.einsum("nrb,nb->nr", M, x) - r) ** 2).sum(axis=1)

    np.testing.assert_allclose(cost(t), cost(ref), rtol=1e-9, atol=1e-12)
    unique = np.ones(n, dtype=bool)
    unique[50:100] = False
    np.testing.assert_allclose(t[unique], ref[unique], atol=1e-7)


@pytest.mark.parametrize("intensity_weight", [1.0, 0.3])
def test_projection_kernel_solves_each_lumitexels_weighted_least_squares(
        intensity_weight: float) -> None:
    """The compiled projection against SciPy's NNLS on each lumitexel's own design rows
    (weighted, mixed, the prior as extra rows), with samples out of lumitexel order and
    lumitexels without a cluster."""
    n, per, prior = 300, 7, 0.05
    other = TRUE * np.r_[[1.2] * 3, [1.0] * 6, [0.4] * 3]
    bases = cluster_bases(np.stack([TRUE, other]), 4)
    s = _lumitexel_samples(n, per, 3)
    rng = np.random.default_rng(4)
    label = rng.integers(-1, 2, n)
    value = rng.uniform(0.0, 2.0, (len(s), 3)) * reflectance(TRUE, s.cos_i, s.cos_o, s.cos_io)
    order = rng.permutation(len(s))
    s = Samples(s.cos_i[order], s.cos_o[order], s.cos_io[order], value[order],
                rng.uniform(0.01, 0.1, (len(s), 3)), s.owner[order])
    metric = ErrorMetric(intensity_weight=intensity_weight, sigma_floor_rel=0.02)
    fixed = rng.random(n) < 0.1
    t, sums = project_lumitexels(bases, label, s, metric, prior, fixed=fixed)
    assert np.all(t[label < 0] == 0)
    np.testing.assert_array_equal(t[fixed & (label >= 0)], [[1.0, 0, 0, 0]] * int(
        (fixed & (label >= 0)).sum()))
    # The error sums under the weights are those of the plain combination kernel.
    np.testing.assert_allclose(sums, combination(bases, t, label, s, metric)[1], rtol=1e-12)
    label = np.where(fixed, -1, label)  # the rest are solved
    w = metric.weights(s)
    for i in np.nonzero(label >= 0)[0]:
        rows = np.nonzero(s.owner == i)[0]
        sub = s.take(rows)
        M = np.stack([metric.mix(reflectance(a, sub.cos_i, sub.cos_o, sub.cos_io) * w[rows])
                      for a in bases[label[i]]], axis=-1).reshape(-1, 4)
        r = metric.mix(sub.value * w[rows]).ravel()
        strength = prior * (M**2).sum() / 4
        M = np.vstack([M, np.sqrt(strength) * np.eye(4)])
        r = np.r_[r, np.sqrt(strength), 0.0, 0.0, 0.0]
        ref = nnls(M, r)[0]
        cost = ((M @ t[i] - r) ** 2).sum()
        np.testing.assert_allclose(cost, ((M @ ref - r) ** 2).sum(), rtol=1e-8)


def _lumitexel_samples(n: int, per: int, seed: int) -> Samples:
    rng = np.random.default_rng(seed)
    s = n * per
    u, v = directions(s, rng), directions(s, rng)
    value = np.zeros((s, 3))
    return Samples(u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v), value,
                   np.full((s, 3), 1e-3), np.repeat(np.arange(n), per))


def test_projection_recovers_the_weights_of_exact_combinations() -> None:
    other = TRUE * np.r_[[1.2] * 3, [1.0] * 6, [0.4] * 3]  # a broader lobe
    basis = cluster_bases(np.stack([TRUE, other]), 4)[0]
    s = _lumitexel_samples(500, 12, 1)
    weights = np.random.default_rng(2).uniform(0, 1, (500, 4))
    weights[::3, 2] = 0.0
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io) for a in basis])
    value = np.einsum("bsc,sb->sc", model, weights[s.owner])
    s = Samples(s.cos_i, s.cos_o, s.cos_io, value, s.sigma, s.owner)
    t = project_samples(basis, s, 500, ErrorMetric(sigma_floor_rel=0.0))
    # Away from highlights the basis BRDFs differ little, so some weights are ill determined
    # (condition numbers near 1e9); what must come back exactly is the BRDF they make.
    np.testing.assert_allclose(np.einsum("bsc,sb->sc", model, t[s.owner]), value, rtol=2e-5,
                               atol=1e-9)
    assert np.all(t >= 0)


def test_the_basis_cost_is_the_weighted_combination_and_its_derivative() -> None:
    basis = cluster_bases(TRUE[None], 4)[0]
    s = _lumitexel_samples(300, 10, 6)
    rng = np.random.default_rng(7)
    t = rng.uniform(0, 1, (len(s), 4))
    weights = rng.uniform(1, 50, (len(s), 3))
    channel, index = 2, channel_indices(1, 2)
    blocks = [basis[k, index].copy() for k in range(4)]
    cost = BasisChannelCost(s, weights, channel, 1, t, blocks[0])
    r = np.empty(len(s))
    jacs = [np.empty(len(s) * 4) for _ in range(3)]
    assert cost.Evaluate(blocks[1:], r, jacs)
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io)[:, channel] for a in basis])
    want = weights[:, channel] * (np.einsum("bs,sb->s", model, t) - s.value[:, channel])
    np.testing.assert_allclose(r, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    for k in range(3):  # central differences of every free block's parameters
        for i, h in enumerate((1e-6, 1e-6, 1e-6, 1e-4)):
            up, down = [b.copy() for b in blocks[1:]], [b.copy() for b in blocks[1:]]
            up[k][i] += h
            down[k][i] -= h
            ru, rd = np.empty(len(s)), np.empty(len(s))
            cost.Evaluate(up, ru, None)
            cost.Evaluate(down, rd, None)
            np.testing.assert_allclose(jacs[k].reshape(-1, 4)[:, i], (ru - rd) / (2 * h),
                                       rtol=1e-5, atol=1e-7 * np.abs(ru - rd).max() / h)


def test_pfa_lowers_the_error_of_a_misplaced_basis() -> None:
    truth = cluster_bases(TRUE[None], 3)[0]
    s = _lumitexel_samples(400, 15, 3)
    weights = np.random.default_rng(4).uniform(0.2, 1, (400, 3))
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io) for a in truth])
    clean = np.einsum("bsc,sb->sc", model, weights[s.owner])
    sigma = 0.002 * clean + 1e-5
    value = clean + sigma * np.random.default_rng(5).normal(size=clean.shape)
    s = Samples(s.cos_i, s.cos_o, s.cos_io, value, sigma, s.owner)
    start = truth.copy()
    start[:, 9:] *= 0.4  # every exponent far too low
    metric = ErrorMetric(sigma_floor_rel=0.0)
    refined = pfa(start, s, 400, metric, max_rounds=5)
    noise = s.value.size  # the error a perfect basis leaves: chi-square of the noise
    assert refined.error_before > 10 * noise
    assert refined.error_after < 0.3 * refined.error_before
    with pytest.raises(ValueError, match="s = 1"):
        pfa(start, s, 400, ErrorMetric(intensity_weight=0.5, sigma_floor_rel=0.0))
    start[:, 9:] = truth[:, 9:] * 0.2  # so far off that one round leaves much to gain
    once = pfa(start, s, 400, metric, max_rounds=1)
    rounds = pfa(start, s, 400, metric, max_rounds=5)
    assert rounds.rounds > 1 and rounds.error_after < 0.05 * once.error_after, (once, rounds)


def test_a_basis_takes_the_bordering_clusters_before_the_similar_ones() -> None:
    """Three clusters in a row along x (0 | 1 | 2) and one island far away (3): cluster 0
    borders only 1; its BRDF is most like 2's and 3's, yet its basis takes 1's first."""
    from reconstruct.projection import cluster_adjacency

    rng = np.random.default_rng(0)
    row = rng.uniform([0, 0, 0], [3, 1, 0.01], (6000, 3))
    island = rng.uniform([10, 0, 0], [11, 1, 0.01], (2000, 3))
    positions = np.concatenate([row, island])
    labels = np.concatenate([np.floor(row[:, 0]).astype(int), np.full(2000, 3)])
    labels[::50] = -1  # unassigned lumitexels count for nothing
    adjacency = cluster_adjacency(positions, labels, 4)
    assert adjacency[0, 1] > 0 and adjacency[1, 2] > 0
    assert adjacency[0, 2] == adjacency[0, 3] == adjacency[1, 3] == 0
    np.testing.assert_array_equal(adjacency, adjacency.T)
    params = np.stack([TRUE, TRUE * np.r_[[1.5] * 3, [1.0] * 6, [0.3] * 3],
                       TRUE * np.r_[[1.02] * 3, [1.0] * 9], TRUE * np.r_[[1.05] * 3, [1.0] * 9]])
    by_similarity = cluster_bases(params, 4)[0]
    by_border = cluster_bases(params, 4, adjacency)[0]
    np.testing.assert_array_equal(by_similarity[3], params[2])
    np.testing.assert_array_equal(by_border[3], params[1])
    np.testing.assert_array_equal(cluster_bases(params, 5, adjacency)[0][4], params[2])


def test_the_peak_ceiling_sees_a_sharp_lobe_at_its_mirror_pair() -> None:
    """A lobe of exponent 400 is 1 at its mirror pair (plus the diffuse term) where the spread
    pairs alone read a fraction of it; the peak finds it to within the mirror grid's step."""
    from reconstruct.directions import direction_pairs
    from reconstruct.pfa import peak_of

    sharp = np.array([0.1, 0.1, 0.1, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 400.0, 400.0, 400.0])
    spread = reflectance(sharp, *direction_pairs(24, max_deg=85.0)).max()
    assert spread < 0.5
    assert 1.0 < peak_of(sharp) <= 1.0 + 0.1 / np.pi + 1e-9


def test_a_basis_brdf_that_grows_a_lobe_where_no_sample_looked_keeps_its_values(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """One BRDF's refit growing a lobe far past the ceiling costs the others nothing: it keeps
    its values of the round before, the others are refitted around it and lower the error."""
    import reconstruct.pfa as pfa_module

    truth = cluster_bases(TRUE[None], 3)[0]
    s = _lumitexel_samples(200, 12, 7)
    weights = np.random.default_rng(8).uniform(0.2, 1, (200, 3))
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io) for a in truth])
    clean = np.einsum("bsc,sb->sc", model, weights[s.owner])
    s = Samples(s.cos_i, s.cos_o, s.cos_io, clean, 0.002 * clean + 1e-5, s.owner)
    start = truth.copy()
    start[1, 9:] *= 0.3  # the second BRDF's exponents far off; the third's right
    real = pfa_module.refine_basis

    def refine_then_grow(basis, samples, t, metric, held=None):
        out = real(basis, samples, t, metric, held=held)
        if held is None or not held[2]:
            out[2, 6:9] = 3.0  # Cz of the last BRDF refitted: a lobe of 3^N at the normal
        return out

    monkeypatch.setattr(pfa_module, "refine_basis", refine_then_grow)
    refined = pfa(start, s, 200, ErrorMetric(sigma_floor_rel=0.0), max_rounds=1)
    assert np.array_equal(refined.basis[2], start[2])
    assert not np.allclose(refined.basis[1], start[1])
    assert refined.error_after < refined.error_before
