"""PFA's refinement of a basis: what it keeps, what it bounds, when it stops, the peak it
allows, and the errors it reports."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruct.brdf_error import ErrorMetric
from reconstruct.fit import channel_indices
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Samples
from reconstruct.pfa import BasisChannelCost, peak, peak_of, pfa, projection_error, refine_basis
from reconstruct.projection import cluster_bases, project_samples
from tests.test_fit import TRUE
from tests.test_projection import _lumitexel_samples

METRIC = ErrorMetric(sigma_floor_rel=0.0)


def _combined(basis: np.ndarray, n: int, per: int, seed: int, noise_rel: float = 0.0
              ) -> tuple[Samples, np.ndarray]:
    """Samples of ``n`` lumitexels, each a random non-negative combination of ``basis``
    (B, P), with relative Gaussian noise; also the weights (n, B)."""
    s = _lumitexel_samples(n, per, seed)
    t = np.random.default_rng(seed + 100).uniform(0.2, 1.0, (n, len(basis)))
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io) for a in basis])
    clean = np.einsum("bsc,sb->sc", model, t[s.owner])
    sigma = max(noise_rel, 0.002) * clean + 1e-5
    value = clean + noise_rel * clean * np.random.default_rng(seed + 200).normal(size=clean.shape)
    return Samples(s.cos_i, s.cos_o, s.cos_io, value, sigma, s.owner), t


def _plain_error(basis: np.ndarray, samples: Samples, t: np.ndarray) -> float:
    model = np.stack([reflectance(a, samples.cos_i, samples.cos_o, samples.cos_io)
                      for a in basis])
    pred = np.einsum("bsc,sb->sc", model, t[samples.owner])
    return float(((pred - samples.value) ** 2).sum())


def test_a_basis_of_one_brdf_stays_and_one_of_two_refits_its_second() -> None:
    truth = cluster_bases(np.stack([TRUE, TRUE * np.r_[[1.0] * 9, [0.5] * 3]]), 2)[0]
    s, t = _combined(truth, 200, 10, 1)
    start = truth.copy()
    start[1, 9:] *= 0.6
    np.testing.assert_array_equal(refine_basis(start[:1], s, t[:, :1], METRIC), start[:1])
    refined = refine_basis(start, s, t, METRIC)
    np.testing.assert_array_equal(refined[0], start[0])
    np.testing.assert_allclose(refined[1, 9:], truth[1, 9:], rtol=1e-6)  # noise-free: 2e-10


def test_a_refitted_basis_brdf_keeps_a_diffuse_albedo_of_zero_or_more() -> None:
    """Samples whose second BRDF would need a negative albedo in red: the refit stops at 0
    there and stays inside every bound, while the first BRDF is never touched."""
    truth = cluster_bases(np.stack([TRUE, TRUE * np.r_[[1.0] * 9, [0.5] * 3]]), 3)[0]
    wanted = truth.copy()
    wanted[1, 0] = -0.3
    s, t = _combined(wanted, 300, 10, 2)
    refined = refine_basis(truth, s, t, METRIC, max_iterations=30)
    np.testing.assert_array_equal(refined[0], truth[0])
    assert refined[1, 0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(refined[:, :3] >= 0.0)
    assert np.all(refined[:, 9:] >= 1.0)


def test_a_refitted_lobe_stops_at_the_exponent_ceiling() -> None:
    """Samples of a mirror lobe of exponent 9000: the refit of that basis BRDF, started at
    3000, rises to the ceiling of 5000 and no further."""
    truth = cluster_bases(np.stack([TRUE, TRUE * np.r_[[1.0] * 9, [0.5] * 3]]), 3)[0]
    wanted = truth.copy()
    wanted[1, 3:] = [-1, -1, -1, 1, 1, 1, 9000, 9000, 9000]
    start = wanted.copy()
    start[1, 9:] = 3000.0
    s, t = _combined(wanted, 300, 10, 2)
    refined = refine_basis(start, s, t, METRIC, max_iterations=30)
    np.testing.assert_array_equal(refined[1, 9:], [5000.0] * 3)


def test_a_held_brdf_keeps_its_values_and_the_others_still_keep_their_bounds() -> None:
    truth = cluster_bases(np.stack([TRUE, TRUE * np.r_[[1.0] * 9, [0.5] * 3]]), 3)[0]
    wanted = truth.copy()
    wanted[2, 0] = -0.3
    wanted[1, 9:] *= 1.5
    s, t = _combined(wanted, 300, 10, 3)
    refined = refine_basis(truth, s, t, METRIC, max_iterations=30,
                           held=np.array([True, True, False]))
    np.testing.assert_array_equal(refined[:2], truth[:2])
    assert refined[2, 0] == pytest.approx(0.0, abs=1e-9)


def test_a_trial_step_that_overflows_is_rejected_not_raised() -> None:
    basis = cluster_bases(TRUE[None], 3)[0]
    s = _lumitexel_samples(50, 6, 4)
    index = channel_indices(1, 0)
    blocks = [basis[k, index].copy() for k in range(3)]
    cost = BasisChannelCost(s, np.ones((len(s), 3)), 0, 1, np.ones((len(s), 3)), blocks[0])
    blocks[1][1:] = [-40.0, 40.0, 4000.0]  # (40 (...))^4000: beyond any float
    assert not cost.Evaluate(blocks[1:], np.empty(len(s)), None)
    assert cost.Evaluate([b.copy() for b in (basis[1, index], basis[2, index])],
                         np.empty(len(s)), None)


def test_pfa_needs_the_plain_rgb_error() -> None:
    basis = cluster_bases(TRUE[None], 3)[0]
    s, _ = _combined(basis, 50, 8, 5)
    for weight in (0.5, 1.5):
        with pytest.raises(ValueError, match="s = 1"):
            pfa(basis, s, 50, ErrorMetric(intensity_weight=weight))


def test_pfa_stops_once_a_round_gains_too_little_and_reports_the_basis_it_returns() -> None:
    truth = cluster_bases(TRUE[None], 3)[0]
    s, _ = _combined(truth, 300, 12, 6, noise_rel=0.01)
    start = truth.copy()
    start[1:, 9:] *= 0.7
    once = pfa(start, s, 300, METRIC, max_rounds=1)
    assert once.rounds == 1
    result = pfa(start, s, 300, METRIC, max_rounds=12)
    assert 1 < result.rounds < 12, result.rounds
    assert result.error_after < result.error_before
    assert result.error_before == pytest.approx(projection_error(start, s, 300, METRIC),
                                                rel=1e-12)
    t = project_samples(result.basis, s, 300, METRIC)
    weighted = s.value / s.sigma  # METRIC has no floor: the weights are 1 / sigma
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io) for a in result.basis])
    pred = np.einsum("bsc,sb->sc", model, t[s.owner]) / s.sigma
    assert result.error_after == pytest.approx(float(((pred - weighted) ** 2).sum()), rel=1e-9)
    assert result.error_after < 1.1 * s.value.size  # the noise's chi-square, near enough


def test_a_round_that_gains_less_than_asked_still_returns_its_better_basis() -> None:
    truth = cluster_bases(TRUE[None], 3)[0]
    s, _ = _combined(truth, 300, 12, 6)
    start = truth.copy()
    start[1:, 9:] *= 0.7
    result = pfa(start, s, 300, METRIC, max_rounds=12, min_gain=0.95)
    assert result.rounds == 1
    assert result.error_after < 0.5 * result.error_before
    assert result.error_after == pytest.approx(projection_error(result.basis, s, 300, METRIC),
                                               rel=1e-12)
    assert pfa(start, s, 300, METRIC, max_rounds=12, min_gain=0.5).rounds > 1


def test_a_basis_that_would_have_to_grow_its_peak_past_three_times_is_left_as_it_was(
        monkeypatch) -> None:
    """Samples of a far sharper lobe than any basis BRDF: every refit run to its minimum
    would peak well above three times the basis's peak, so all are held, the basis comes
    back as it was, after one round, and nothing grows. (Within PFA's ten iterations a refit
    grows a round at a time; thirty reach the minimum.)"""
    import functools

    import reconstruct.pfa

    monkeypatch.setattr(reconstruct.pfa, "refine_basis",
                        functools.partial(refine_basis, max_iterations=30))
    broad = cluster_bases(TRUE[None], 3)[0]
    sharp = TRUE * np.r_[[1.0] * 3, [1.12] * 6, [3.0] * 3]
    s, _ = _combined(cluster_bases(sharp[None], 3)[0], 300, 12, 7)
    assert 3 * peak(broad) < peak(cluster_bases(sharp[None], 3)[0]) < 3 + peak(broad)
    result = pfa(broad, s, 300, METRIC, max_rounds=4)
    assert result.rounds == 1
    np.testing.assert_array_equal(result.basis, broad)
    assert result.error_after == result.error_before


def test_the_peak_at_the_mirror_pairs_is_the_lobes_maximum_over_incidence() -> None:
    """An off-specular lobe (|Cxy| > Cz) peaks at the mirror pair of an oblique incidence:
    against a fine scan of the mirror and retro pairs to 85 degrees the peak is within the
    grid's step, and never above it."""
    off = np.array([0.05, 0.05, 0.05, -1.04, -1.04, -1.04, 0.9, 0.9, 0.9, 60.0, 60.0, 60.0])
    theta = np.radians(np.linspace(0.0, 85.0, 200_001))
    c = np.cos(theta)
    mirror = reflectance(off, c, c, np.cos(2 * theta)).max()
    retro = reflectance(off, c, c, np.ones_like(c)).max()
    best = max(mirror, retro)
    assert mirror > 1.5 * retro
    assert best * (1 - 2e-3) <= peak_of(off) <= best * (1 + 1e-12)


def test_the_projection_error_is_the_chi_square_or_the_plain_error_of_the_best_weights(
        ) -> None:
    basis = cluster_bases(np.stack([TRUE, TRUE * np.r_[[1.0] * 9, [0.5] * 3]]), 3)[0]
    s, _ = _combined(basis, 200, 9, 8, noise_rel=0.01)
    t = project_samples(basis, s, 200, METRIC)
    plain = _plain_error(basis, s, t)
    model = np.stack([reflectance(a, s.cos_i, s.cos_o, s.cos_io) for a in basis])
    chi2 = float((((np.einsum("bsc,sb->sc", model, t[s.owner]) - s.value) / s.sigma) ** 2)
                 .sum())
    assert projection_error(basis, s, 200, METRIC) == pytest.approx(chi2, rel=1e-9)
    assert projection_error(basis, s, 200, METRIC, weighted=False) == \
        pytest.approx(plain, rel=1e-9)
    shrunk = project_samples(basis, s, 200, METRIC, 0.5)
    assert projection_error(basis, s, 200, METRIC, False, 0.5) == \
        pytest.approx(_plain_error(basis, s, shrunk), rel=1e-9)
    assert _plain_error(basis, s, shrunk) > plain


def test_a_refinement_that_raises_the_error_is_not_kept(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """A round whose refit comes out worse than the basis it started from (here every
    exponent halved) ends PFA with that basis and its error, not the worse one."""
    import reconstruct.pfa as pfa_module

    truth = cluster_bases(TRUE[None], 3)[0]
    s, _ = _combined(truth, 200, 12, 9, noise_rel=0.01)

    def worse(basis, samples, t, metric, held=None):
        out = basis.copy()
        out[1:, 9:] *= 0.5
        return out

    monkeypatch.setattr(pfa_module, "refine_basis", worse)
    result = pfa(truth, s, 200, METRIC, max_rounds=3)
    np.testing.assert_array_equal(result.basis, truth)
    assert result.rounds == 1
    assert result.error_after == result.error_before


def test_a_basis_of_two_lobe_brdfs_refits_both_lobes() -> None:
    """Two-lobe BRDFs (a sharp lobe and a broad one): the refit of the second basis BRDF,
    started with both lobes' exponents off, returns to the truth's."""
    two = np.r_[TRUE, -0.4, -0.4, -0.4, 0.6, 0.6, 0.6, 4.0, 4.0, 4.0]
    truth = cluster_bases(two[None], 2)[0]
    s, t = _combined(truth, 300, 12, 10)
    start = truth.copy()
    start[1, [9, 10, 11, 18, 19, 20]] *= 0.8
    refined = refine_basis(start, s, t, METRIC, max_iterations=40)
    np.testing.assert_array_equal(refined[0], start[0])
    np.testing.assert_allclose(refined[1, [9, 10, 11, 18, 19, 20]],
                               truth[1, [9, 10, 11, 18, 19, 20]], rtol=1e-6)  # 1e-10


# A refit the reconstruction of tests/test_reconstruct.py once kept (cluster 3's third basis
# BRDF under a doubled weight prior): its green lobe is held negative at every pair up to
# 85 deg but reaches 1e82/sr at 87 deg (retro pair), 3.16^352 near grazing.
GRAZING = np.array([0.0524, 0.323, 0.658, -0.0330, 3.16, -0.0454, 0.572, -518.0, 0.0326,
                    1741.0, 352.0, 1.17])


def test_a_refit_lobe_beyond_the_fits_bound_at_grazing_is_held(monkeypatch: pytest.MonkeyPatch
                                                                ) -> None:
    """Such a refit passes the peak pairs' test (0.23/sr) but not the bound fitting holds
    lobes to (its peak is 1e956/sr): PFA holds that BRDF at its values and refits the others
    around it, and the basis it returns renders finite at grazing."""
    import reconstruct.pfa as pfa_module

    c = np.cos(np.radians(87.0))
    assert peak_of(GRAZING) < 1.0
    assert reflectance(GRAZING, np.array([c]), np.array([c]), np.array([1.0]))[0, 1] > 1e80
    truth = cluster_bases(TRUE[None], 3)[0]
    s, _ = _combined(truth, 200, 12, 9, noise_rel=0.01)
    calls = []

    def grazing(basis, samples, t, metric, held=None):
        calls.append(held.copy())
        out = refine_basis(basis, samples, t, metric, held=held)
        if not held[1]:
            out[1] = GRAZING
        return out

    monkeypatch.setattr(pfa_module, "refine_basis", grazing)
    result = pfa(truth, s, 200, METRIC, max_rounds=1)
    assert [list(h) for h in calls] == [[True, False, False], [True, True, False]]
    np.testing.assert_array_equal(result.basis[1], truth[1])
    grid = np.cos(np.radians(np.linspace(0.0, 89.9, 400)))
    for a in result.basis:
        assert np.isfinite(reflectance(a, grid, grid, np.ones_like(grid))).all()
