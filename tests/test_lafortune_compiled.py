"""The compiled Lafortune kernels against the numpy model they replace on hot paths."""

from __future__ import annotations

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import error_matrix
from reconstruct.lafortune import reflectance
from reconstruct.lafortune_compiled import combination
from reconstruct.lumitexels import Samples
from tests.test_fit import TRUE, directions

OTHER = np.array([0.4, 0.42, 0.38, -0.7, -0.75, -0.8, 0.9, 0.9, 0.9, 4.0, 5.0, 6.0])
METRIC = ErrorMetric(intensity_weight=0.3, sigma_floor_rel=0.02)


def _samples(n: int, seed: int) -> Samples:
    """Samples of ``n`` lumitexels, some without any, sorted by lumitexel; more than one
    thread's worth, so the kernels split them."""
    rng = np.random.default_rng(seed)
    owner = np.sort(rng.choice(n, 60_000))
    u, v = directions(len(owner), rng), directions(len(owner), rng)
    cos = u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
    value = rng.uniform(0.5, 1.5, (len(owner), 3)) * reflectance(TRUE, *cos)
    return Samples(*cos, value, rng.uniform(0.001, 0.01, value.shape), owner)


def test_error_matrix_is_the_mean_weighted_mixed_error_of_each_lumitexel() -> None:
    n = 5000
    s = _samples(n, 1)
    params = np.stack([TRUE, OTHER])
    got = error_matrix(params, s, n, METRIC)
    count = np.bincount(s.owner, minlength=n)
    for j, a in enumerate(params):
        d = (reflectance(a, s.cos_i, s.cos_o, s.cos_io) - s.value) * METRIC.weights(s)
        want = np.bincount(s.owner, METRIC.sample_errors(d), n) / np.maximum(count, 1)
        np.testing.assert_allclose(got[:, j], want, rtol=1e-10)
    assert np.all(got[count == 0] == 0)


def test_combination_predicts_each_lumitexels_weighted_basis_and_sums_its_error() -> None:
    n = 5000
    s = _samples(n, 2)
    bases = np.stack([np.stack([TRUE, OTHER, TRUE * 0.5]), np.stack([OTHER, TRUE, OTHER])])
    rng = np.random.default_rng(3)
    weights = rng.uniform(0, 1, (n, 3)) * (rng.random((n, 3)) < 0.7)
    label = rng.integers(-1, 2, n)
    pred, sums = combination(bases, weights, label, s, METRIC, predictions=True)
    own = label[s.owner]
    want = np.zeros_like(s.value)
    for k in range(3):
        for j in (0, 1):
            rows = own == j
            want[rows] += weights[s.owner[rows], k, None] * reflectance(
                bases[j, k], s.cos_i[rows], s.cos_o[rows], s.cos_io[rows])
    np.testing.assert_allclose(pred, want, rtol=1e-12, atol=1e-300)
    known = own >= 0
    d = want[known] - s.value[known]
    np.testing.assert_allclose(sums, [METRIC.sample_errors(d).sum(),
                                      (s.value[known] ** 2).sum(), 3 * known.sum()],
                               rtol=1e-10)
