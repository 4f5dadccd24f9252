"""The parts of the BRDF fit: its start, its costs' Jacobians and bounds, the block layout,
and the covariance where J^T J overflows."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from reconstruct import fit as fitting
from reconstruct.brdf_error import ErrorMetric
from reconstruct.fit import (
    EXPONENT_CEILING,
    INITIAL_EXPONENTS,
    ChannelCost,
    Fit,
    LobePeakCost,
    MixedCost,
    _nonneg_pair,
    bounds,
    channel_indices,
    fit_brdf,
    initial_guess,
    parameter_covariance,
    peak_pairs,
    scaled_covariance,
)
from reconstruct.lafortune import EXPONENT_FLOOR
from reconstruct.lobe_peak import PEAK_BOUND_LOG10
from tests.test_fit import TRUE, samples_of


def mirror_brdf(rho: np.ndarray, c: np.ndarray, n: float) -> np.ndarray:
    """A one-lobe vector (12,) whose lobe is ``(c (2 uz vz - u.v))^n``: the start's form."""
    return np.r_[rho, -c, c, [n] * 3]


def central_differences(f, b: np.ndarray, rows: int) -> np.ndarray:
    """d f / d b (rows, len(b)) by central differences."""
    out = np.empty((rows, len(b)))
    for p in range(len(b)):
        h = 1e-6 * max(1.0, abs(b[p]))
        up, down = b.copy(), b.copy()
        up[p] += h
        down[p] -= h
        out[:, p] = (f(up) - f(down)) / (2 * h)
    return out


def test_a_brdf_of_the_starts_form_is_its_own_start() -> None:
    """Noise-free samples of a diffuse plus mirror lobe at one of the start's exponents give
    that BRDF back as the start, every channel's albedo and amplitude its own; from more
    samples than the start reads the same."""
    a = mirror_brdf(np.array([0.3, 0.15, 0.05]), np.array([0.95, 0.9, 0.85]), 25.0)
    for count in (3000, 45000):
        s, _ = samples_of(a, count, 11)
        np.testing.assert_allclose(initial_guess(s, ErrorMetric(), 1), a, rtol=1e-7)


def test_a_second_lobe_starts_at_the_next_best_exponent_with_a_tenth_of_its_amplitude() -> None:
    s, _ = samples_of(TRUE, 4000, 12, noise_rel=0.02)
    metric = ErrorMetric()
    w = metric.weights(s)
    mirror = np.maximum(2 * s.cos_i * s.cos_o - s.cos_io, 0.0)
    fits = []
    for n in INITIAL_EXPONENTS:
        design = np.stack([s.cos_i / np.pi, s.cos_i * mirror**n], axis=1)
        coef = np.empty((2, 3))
        err = 0.0
        for c in range(3):
            coef[:, c], r = nnls(design * w[:, c, None], s.value[:, c] * w[:, c])
            err += r**2
        fits.append((err, n, coef))
    fits.sort(key=lambda f: f[0])
    (_, n1, best), (_, n2, second) = fits[:2]
    a = initial_guess(s, metric, 2)
    np.testing.assert_allclose(a[:3], best[0], rtol=1e-6)
    c1, c2 = best[1] ** (1 / n1), (0.1 * second[1]) ** (1 / n2)
    np.testing.assert_allclose(a[3:12], np.r_[-c1, c1, [n1] * 3], rtol=1e-6)
    np.testing.assert_allclose(a[12:21], np.r_[-c2, c2, [n2] * 3], rtol=1e-6)


def test_a_diffuse_surface_starts_with_the_smallest_lobe() -> None:
    rho = np.array([0.4, 0.3, 0.2])
    s, _ = samples_of(np.r_[rho, [0.0] * 6, [10.0] * 3], 2000, 13)
    a = initial_guess(s, ErrorMetric(), 1)
    np.testing.assert_allclose(a[:3], rho, rtol=1e-9)
    np.testing.assert_allclose(a[6:9] ** a[9:12], 1e-6, rtol=1e-9)
    np.testing.assert_array_equal(a[3:6], -a[6:9])


@pytest.mark.parametrize("truth", [(0.7, 1.3), (-0.5, 2.0), (1.0, -0.3), (-0.4, -0.2)],
                         ids=["both", "first-negative", "second-negative", "both-negative"])
def test_the_start_s_pair_is_the_non_negative_least_squares_solution(truth) -> None:
    rng = np.random.default_rng(14)
    x1, x2 = rng.uniform(0.1, 1.0, 400), rng.uniform(0.0, 1.0, 400) ** 3
    y = np.stack([truth[0] * x1 + truth[1] * x2 + 0.01 * rng.normal(size=400),
                  0.8 * x1 + 0.2 * x2, 0.1 * x2 + 0.02 * rng.normal(size=400)], axis=1)
    w = rng.uniform(0.5, 2.0, (400, 3))
    coef, err = _nonneg_pair(x1, x2, y, w)
    total = 0.0
    for c in range(3):
        want, r = nnls(np.stack([x1, x2], axis=1) * w[:, c, None], y[:, c] * w[:, c])
        np.testing.assert_allclose(coef[:, c], want, rtol=1e-9, atol=1e-12)
        total += r**2
    assert err == pytest.approx(total, rel=1e-9)


def test_a_degenerate_pair_falls_back_to_one_term() -> None:
    """Two identical columns (a lobe at exponent 0): the determinant vanishes and the one
    term alone fits."""
    x = np.linspace(0.1, 1.0, 50)
    y = np.stack([2 * x, 3 * x, 0 * x], axis=1)
    coef, err = _nonneg_pair(x, x.copy(), y, np.ones((50, 3)))
    np.testing.assert_allclose(coef.sum(axis=0), [2.0, 3.0, 0.0], atol=1e-12)
    assert (coef >= 0).all() and err < 1e-20


def test_each_channels_cost_has_its_own_block_and_exact_jacobian() -> None:
    a = np.r_[TRUE, 0.3, 0.35, 0.4, 0.5, 0.45, 0.4, 3.0, 2.5, 4.0]
    s, _ = samples_of(a, 500, 15, noise_rel=0.02)
    metric = ErrorMetric()
    w = metric.weights(s)
    for c in range(3):
        index = channel_indices(2, c)
        cost = ChannelCost(s, w, c, 2)
        block = a[index].copy()
        jac = np.empty((len(s), len(index)))
        r = cost.evaluate(block, jac)
        np.testing.assert_allclose(
            r, w[:, c] * (_model(a, s)[:, c] - s.value[:, c]), rtol=1e-12, atol=1e-14)
        numeric = central_differences(lambda b, cost=cost: cost.evaluate(b, None), block,
                                      len(s))
        np.testing.assert_allclose(jac, numeric, rtol=1e-5, atol=1e-6 * np.abs(jac).max())


def _model(a: np.ndarray, s) -> np.ndarray:
    from reconstruct.lafortune import reflectance

    return reflectance(a, s.cos_i, s.cos_o, s.cos_io)


def test_the_mixed_cost_is_the_metric_s_error_with_an_exact_jacobian() -> None:
    s, _ = samples_of(TRUE, 400, 16, noise_rel=0.02)
    metric = ErrorMetric(intensity_weight=0.5)
    cost = MixedCost(s, metric, 1)
    jac = np.empty((len(s), 3, len(TRUE)))
    r = cost.evaluate(TRUE * 1.01, jac)
    np.testing.assert_allclose(r, cost.evaluate(TRUE * 1.01, None), rtol=0,
                               atol=1e-12 * np.abs(r).max())
    d = (_model(TRUE * 1.01, s) - s.value) * metric.weights(s)
    np.testing.assert_allclose((r**2).sum(axis=1), metric.sample_errors(d), rtol=1e-10)

    def flat(b):
        return cost.evaluate(b, None).ravel()

    np.testing.assert_allclose(jac.reshape(-1, len(TRUE)),
                               central_differences(flat, TRUE * 1.01, 3 * len(s)),
                               rtol=1e-5, atol=1e-6 * np.abs(jac).max())


def test_a_residual_that_overflows_is_a_rejected_step() -> None:
    s, _ = samples_of(TRUE, 200, 17)
    metric = ErrorMetric()
    blown = TRUE.copy()
    blown[3:6], blown[9:12] = -40.0, 300.0
    channel = ChannelCost(s, metric.weights(s), 0, 1)
    out = np.zeros(len(s))
    assert not channel.Evaluate([blown[channel_indices(1, 0)]], out, None)
    assert channel.Evaluate([TRUE[channel_indices(1, 0)]], out, None)
    np.testing.assert_allclose(out, channel.evaluate(TRUE[channel_indices(1, 0)], None))
    mixed = MixedCost(s, ErrorMetric(intensity_weight=0.5), 1)
    out3 = np.zeros(3 * len(s))
    assert not mixed.Evaluate([blown], out3, None)
    assert mixed.Evaluate([TRUE * 1.01], out3, None)
    np.testing.assert_allclose(out3, mixed.evaluate(TRUE * 1.01, None).ravel())
    assert np.abs(out3).max() > 0


def test_the_peak_penalty_starts_at_the_bound_and_has_its_exact_jacobian() -> None:
    """Lobes past the peak bound are penalised by ``k (n ln|C| - ln B)``, those inside not
    at all, with their derivatives."""
    pairs = peak_pairs(np.arange(12), 1)
    cost = LobePeakCost(pairs, 12, 7.0)
    a = TRUE.copy()
    assert not cost.evaluate(a, None).any()
    log_bound = PEAK_BOUND_LOG10 * np.log(10)
    a[3], a[6], a[9] = -1.3, 1.25, 40.0  # red's C_xy and C_z past the bound
    jac = np.empty((len(pairs), 12))
    r = cost.evaluate(a, jac)
    np.testing.assert_allclose(r[:2], 7.0 * (40.0 * np.log([1.3, 1.25]) - log_bound))
    assert not r[2:].any()
    np.testing.assert_allclose(jac, central_differences(lambda b: cost.evaluate(b, None),
                                                        a, len(pairs)), rtol=1e-6, atol=1e-9)
    assert jac[0, 3] < 0 < jac[1, 6] and jac[0, 9] > 0
    a[3] = 0.0  # no lobe at all: no penalty
    assert cost.evaluate(a, None)[0] == 0.0


def test_blocks_and_pairs_follow_the_parameter_layout() -> None:
    """rho_d (3), then per lobe C_xy (3), C_z (3), n (3): a channel's block and the (C, n)
    pairs the peak penalty reads."""
    np.testing.assert_array_equal(channel_indices(1, 1), [1, 4, 7, 10])
    np.testing.assert_array_equal(channel_indices(2, 2), [2, 5, 8, 11, 14, 17, 20])
    np.testing.assert_array_equal(
        peak_pairs(np.arange(12), 1), [[3, 9], [6, 9], [4, 10], [7, 10], [5, 11], [8, 11]])
    np.testing.assert_array_equal(peak_pairs(channel_indices(2, 0), 2),
                                  [[1, 3], [2, 3], [4, 6], [5, 6]])
    np.testing.assert_array_equal(peak_pairs(channel_indices(2, 2), 2),
                                  [[1, 3], [2, 3], [4, 6], [5, 6]])
    full = peak_pairs(np.arange(21), 2)
    np.testing.assert_array_equal(full[6:], [[12, 18], [15, 18], [13, 19], [16, 19],
                                             [14, 20], [17, 20]])
    assert peak_pairs(np.arange(3), 1).shape == (0, 2)
    lower, upper = bounds(2)
    np.testing.assert_array_equal(lower[:3], 0.0)
    assert np.isinf(upper[:9]).all() and np.isinf(lower[3:9]).all()
    for o in (9, 18):
        np.testing.assert_array_equal(lower[o: o + 3], EXPONENT_FLOOR)
        np.testing.assert_array_equal(upper[o: o + 3], EXPONENT_CEILING)
    assert np.isinf(lower[12:18]).all() and np.isinf(upper[12:18]).all()


def test_the_reduced_chi2_and_a_fit_s_convergence() -> None:
    assert Fit(TRUE, None, 10.0, 4, 0, True).reduced_chi2 == 2.5
    assert Fit(TRUE, None, 10.0, 0, 0, True).reduced_chi2 == 10.0
    s, _ = samples_of(TRUE, 1500, 18, noise_rel=0.02, floor=2e-3)
    metric = ErrorMetric(sigma_floor_rel=0.0)
    fit = fit_brdf(s, metric)
    assert fit.converged and fit.iterations > 3 and fit.dof == 3 * len(s) - 12
    again = fit_brdf(s, metric, start=fit.params)
    assert again.iterations < fit.iterations
    np.testing.assert_allclose(again.params, fit.params, rtol=1e-4)
    short = fit_brdf(s, metric, max_iterations=2, covariance=False)
    assert not short.converged and short.iterations < fit.iterations
    assert short.covariance is None


def test_a_start_outside_the_bounds_is_moved_inside_them() -> None:
    s, _ = samples_of(TRUE, 1500, 19)
    start = TRUE.copy()
    start[0], start[9] = -0.2, 0.5
    fit = fit_brdf(s, ErrorMetric(), start=start, max_iterations=0, covariance=False)
    assert fit.params[0] == 0.0 and fit.params[9] == EXPONENT_FLOOR


def test_where_jtj_overflows_the_covariance_is_that_of_the_finite_columns() -> None:
    s, _ = samples_of(TRUE, 2000, 20, noise_rel=0.02)
    metric = ErrorMetric()
    grown = TRUE.copy()
    grown[4], grown[10] = -20.0, 300.0
    with np.errstate(over="ignore", invalid="ignore"):
        cov = parameter_covariance(s, metric, grown, 1)
        jac = np.empty((len(s), 3, 12))
        MixedCost(s, metric, 1).evaluate(grown, jac)
    j = jac.reshape(-1, 12)
    keep = [0, 1, 2, 3, 5, 6, 8, 9, 11]
    want = np.linalg.inv(j[:, keep].T @ j[:, keep])
    np.testing.assert_allclose(cov[np.ix_(keep, keep)], want, rtol=1e-6,
                               atol=1e-9 * np.abs(want).max())
    assert (scaled_covariance(s, metric, TRUE, 1, np.inf) == 0).all()
    np.testing.assert_allclose(scaled_covariance(s, metric, TRUE, 1, 2.5),
                               2.5 * parameter_covariance(s, metric, TRUE, 1), rtol=1e-12)


def test_a_parameter_that_moves_no_sample_has_no_covariance() -> None:
    """A channel's lobe with C = 0: its base is never positive, so neither its coefficients
    nor its exponent move a sample (the clamp's subgradient), and their rows are zero."""
    a = TRUE.copy()
    a[5], a[8] = 0.0, 0.0  # the blue lobe gone: nothing of it moves a sample
    s, _ = samples_of(a, 1500, 21, noise_rel=0.02)
    cov = parameter_covariance(s, ErrorMetric(), a, 1)
    gone = [5, 8, 11]
    assert (cov[gone] == 0).all() and (cov[:, gone] == 0).all()
    assert (np.delete(np.diag(cov), gone) > 0).all()


def test_the_fewest_samples_a_fit_takes() -> None:
    """Four samples give 12 residuals for 12 parameters (one degree of freedom is counted);
    three cannot determine them."""
    s, _ = samples_of(TRUE, 4, 20)
    fit = fit_brdf(s, ErrorMetric(), start=TRUE, max_iterations=2, covariance=False)
    assert fit.dof == 1
    with pytest.raises(ValueError, match="3 samples cannot determine 12"):
        fit_brdf(s.take(slice(0, 3)), ErrorMetric())


def test_a_noise_free_fit_from_the_truth_has_no_chi_square() -> None:
    s, _ = samples_of(TRUE, 500, 21)
    fit = fit_brdf(s, ErrorMetric(), start=TRUE, covariance=False)
    assert fit.chi2 < 1e-12


def test_a_two_lobe_fit_per_channel_recovers_both_lobes() -> None:
    """The channel costs' blocks of 1 + 3 * 2 parameters: a glossy lobe and a broad
    retro-reflective one, from a start 5% off."""
    truth = np.r_[TRUE[:3], [-1.0] * 3, [1.0] * 3, TRUE[9:], 0.3, 0.35, 0.4, 0.5, 0.45, 0.4,
                  3.0, 2.5, 4.0]
    s, _ = samples_of(truth, 6000, 22, noise_rel=0.01)
    fit = fit_brdf(s, ErrorMetric(sigma_floor_rel=0.0), lobes=2, start=truth * 1.05,
                   covariance=False)
    assert fit.converged and fit.dof == 3 * len(s) - 21
    assert abs(fit.reduced_chi2 - 1) < 5 * np.sqrt(2 / fit.dof)
    np.testing.assert_allclose(fit.params, truth, rtol=0.03)


def test_the_start_s_pair_matches_nnls_over_many_mixtures() -> None:
    """Where a coefficient comes out negative, the one-term fit with the lower error wins:
    70 random mixtures of either sign per channel, each against scipy's NNLS."""
    rng = np.random.default_rng(23)
    x1, x2 = rng.uniform(0.1, 1.0, 300), rng.uniform(0.0, 1.0, 300) ** 3
    for _ in range(70):
        t = rng.uniform(-1.0, 1.0, (2, 3))
        y = x1[:, None] * t[0] + x2[:, None] * t[1] + 0.02 * rng.normal(size=(300, 3))
        w = rng.uniform(0.5, 2.0, (300, 3))
        coef, _ = _nonneg_pair(x1, x2, y, w)
        for c in range(3):
            want, _ = nnls(np.stack([x1, x2], axis=1) * w[:, c, None], y[:, c] * w[:, c])
            np.testing.assert_allclose(coef[:, c], want, rtol=1e-8, atol=1e-10)


def test_a_parameter_at_its_bound_has_no_covariance(monkeypatch) -> None:
    """The red exponent at a ceiling of 25, the green one 0.5 inside a ceiling of 30.5, the
    blue one at the floor: the red and blue rows are zero, the green one is not."""
    a = TRUE.copy()
    a[11] = EXPONENT_FLOOR
    s, _ = samples_of(a, 1500, 24, noise_rel=0.02)
    lower, upper = bounds(1)
    upper[9], upper[10] = 25.0, 30.5

    monkeypatch.setattr(fitting, "bounds", lambda lobes: (lower, upper))
    cov = parameter_covariance(s, ErrorMetric(), a, 1)
    assert (cov[[9, 11]] == 0).all() and (cov[:, [9, 11]] == 0).all()
    assert (np.delete(np.diag(cov), [9, 11]) > 0).all()
