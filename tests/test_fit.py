"""Lafortune Jacobian, reciprocity, the seed's error, and LM fits against known parameters."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruct.brdf_error import ErrorMetric, rms
from reconstruct.fit import fit_brdf
from reconstruct.lafortune import Lafortune, reflectance, reflectance_jacobian
from reconstruct.lumitexels import Samples

TRUE = np.array([0.5, 0.3, 0.2, -0.9, -0.85, -0.8, 0.9, 0.88, 0.85, 25.0, 30.0, 20.0])


def directions(n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def samples_of(a: np.ndarray, n: int, seed: int, noise_rel: float = 0.0,
               floor: float = 1e-3) -> tuple[Samples, np.ndarray]:
    """Samples of the BRDF ``a`` at ``n`` random direction pairs, with Gaussian noise of
    standard deviation ``noise_rel * value + floor``; also the noise-free values."""
    rng = np.random.default_rng(seed)
    u, v = directions(n, rng), directions(n, rng)
    cos = u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
    clean = reflectance(a, *cos)
    sigma = noise_rel * clean + floor
    value = clean + rng.normal(size=clean.shape) * sigma if noise_rel else clean
    return Samples(*cos, value, sigma, np.zeros(n, dtype=np.int64)), clean


def test_jacobian_matches_central_differences_with_two_lobes() -> None:
    a = np.r_[TRUE, 0.3, 0.35, 0.4, 0.5, 0.45, 0.4, 3.0, 2.5, 4.0]  # a second, retro lobe
    s, _ = samples_of(a, 2000, 1)
    jac = np.empty((len(s), 3, len(a)))
    value = reflectance_jacobian(a, s.cos_i, s.cos_o, s.cos_io, jac)
    np.testing.assert_allclose(value, reflectance(a, s.cos_i, s.cos_o, s.cos_io), rtol=1e-13)
    for p in range(len(a)):
        h = 1e-6 * max(1.0, abs(a[p]))
        up, down = a.copy(), a.copy()
        up[p] += h
        down[p] -= h
        numeric = (reflectance(up, s.cos_i, s.cos_o, s.cos_io)
                   - reflectance(down, s.cos_i, s.cos_o, s.cos_io)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, p], numeric, atol=1e-7 * np.abs(jac).max())
    # Channel c depends on nothing of another channel.
    assert np.all(jac[:, 0, 1::3][:, 1:] == 0) and np.all(jac[:, 1, 0] == 0)


def test_vector_form_evaluates_like_the_model_and_is_reciprocal() -> None:
    rng = np.random.default_rng(2)
    u, v = directions(500, rng), directions(500, rng)
    cos_io = np.einsum("ij,ij->i", u, v)
    brdf = Lafortune.from_vector(TRUE)
    f = brdf.eval(u[:, 2], v[:, 2], cos_io)
    np.testing.assert_allclose(f * u[:, 2, None], reflectance(TRUE, u[:, 2], v[:, 2], cos_io),
                               rtol=1e-13)
    np.testing.assert_allclose(brdf.eval(v[:, 2], u[:, 2], cos_io), f, rtol=1e-13)
    np.testing.assert_array_equal(brdf.to_vector(), TRUE)
    base = -0.85 * (u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]) + 0.88 * u[:, 2] * v[:, 2]
    np.testing.assert_allclose(f[:, 1], 0.3 / np.pi + np.maximum(base, 0) ** 30.0, rtol=1e-12)


def test_error_splits_into_intensity_and_colour() -> None:
    grey = np.array([[0.3, 0.3, 0.3]])
    colour = np.array([[0.2, -0.1, -0.1]])
    for s in (1.0, 0.25):
        metric = ErrorMetric(intensity_weight=s)
        assert metric.sample_errors(grey)[0] == pytest.approx(s * 3 * 0.3**2)
        assert metric.sample_errors(colour)[0] == pytest.approx(0.06)
        mixed = metric.mix(np.r_[grey, colour].copy())
        np.testing.assert_allclose((mixed**2).sum(axis=1),
                                   metric.sample_errors(np.r_[grey, colour]))
    assert ErrorMetric().sample_errors(grey + colour)[0] == pytest.approx(
        ((grey + colour) ** 2).sum())


@pytest.mark.parametrize("a", [
    TRUE,
    np.array([0.1, 0.3, 0.55, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 60.0, 60.0, 60.0]),
    np.array([0.4, 0.42, 0.38, -0.7, -0.75, -0.8, 0.9, 0.9, 0.9, 4.0, 5.0, 6.0]),
])
def test_fit_recovers_noise_free_parameters_to_1e_6(a: np.ndarray) -> None:
    s, _ = samples_of(a, 3000, 3)
    fit = fit_brdf(s, ErrorMetric(sigma_floor_rel=0.0), tolerance=1e-15, max_iterations=200)
    np.testing.assert_allclose(fit.params, a, rtol=1e-6)
    assert fit.converged


def test_fit_of_noisy_samples_lies_within_its_covariance() -> None:
    """Over 24 seeded noisy sample sets, the errors divided by the reported standard
    deviations behave like unit normals: 95% within 2 sigma, all within 3.5 sigma."""
    z = []
    for seed in range(24):
        s, clean = samples_of(TRUE, 1500, 100 + seed, noise_rel=0.02, floor=2e-3)
        fit = fit_brdf(s, ErrorMetric(sigma_floor_rel=0.0))
        z.append((fit.params - TRUE) / np.sqrt(np.diag(fit.covariance)))
        assert 0.8 < fit.reduced_chi2 < 1.2
        assert rms(reflectance(fit.params, s.cos_i, s.cos_o, s.cos_io), s,
                   ErrorMetric())[0] < rms(clean, s, ErrorMetric())[0] * 1.01
    z = np.abs(np.concatenate(z))
    assert (z < 2).mean() > 0.93
    assert z.max() < 3.5
    assert 0.75 < np.sqrt((z**2).mean()) < 1.25


def test_the_covariance_follows_the_scatter_when_the_stated_noise_is_four_times_too_small(
        ) -> None:
    """A noise model off by a factor (a sensor calibrated wrongly, interreflections) leaves
    the sample sigmas wrong; the covariance, scaled by chi2 / dof, still matches the scatter
    of repeated fits (the clustering's split direction comes from it)."""
    from dataclasses import replace

    z = []
    for seed in range(16):
        s, _ = samples_of(TRUE, 1500, 300 + seed, noise_rel=0.02, floor=2e-3)
        fit = fit_brdf(replace(s, sigma=s.sigma / 4), ErrorMetric(sigma_floor_rel=0.0))
        assert 12 < fit.reduced_chi2 < 20
        z.append((fit.params - TRUE) / np.sqrt(np.diag(fit.covariance)))
    assert 0.7 < np.sqrt((np.concatenate(z) ** 2).mean()) < 1.3


def test_a_bound_holds_and_an_unfittable_set_is_refused() -> None:
    a = TRUE.copy()
    a[:3] = 0.0  # no diffuse part: the fit must not go negative
    s, _ = samples_of(a, 2000, 5, noise_rel=0.02, floor=2e-3)
    fit = fit_brdf(s, ErrorMetric())
    assert np.all(fit.params[:3] >= 0) and np.all(fit.params[9:] >= 1.0)
    at_bound = np.nonzero(fit.params[:3] == 0)[0]
    assert len(at_bound) and np.all(fit.covariance[at_bound] == 0)
    with pytest.raises(ValueError, match="cannot determine"):
        fit_brdf(s.take(np.arange(len(s)) < 3), ErrorMetric())


def test_the_covariance_of_a_lobe_grown_past_its_samples_is_finite() -> None:
    """A BRDF whose green lobe is |C_xy| = 20 at exponent 300 (what LM left of a cluster on a
    visual hull's wrong normals) overflows at the grazing samples: the lobe's parameters,
    whose derivatives overflow, get zero rows, the others a covariance, and nothing raises
    (it was an SVD that did not converge). An ordinary BRDF's is the plain pinv(J^T J)."""
    from reconstruct.fit import MixedCost, parameter_covariance

    s, _ = samples_of(TRUE, 3000, 4, noise_rel=0.02)
    metric = ErrorMetric()
    plain = parameter_covariance(s, metric, TRUE, 1)
    jac = np.empty((len(s), 3, len(TRUE)))
    MixedCost(s, metric, 1).evaluate(TRUE, jac)
    j = jac.reshape(-1, len(TRUE))
    np.testing.assert_allclose(plain, np.linalg.pinv(j.T @ j), rtol=1e-6,
                               atol=1e-9 * np.abs(plain).max())
    grown = TRUE.copy()
    grown[4], grown[10] = -20.0, 300.0  # green C_xy and exponent
    with np.errstate(over="ignore", invalid="ignore"):
        cov = parameter_covariance(s, metric, grown, 1)
    assert np.isfinite(cov).all()
    lobe = [4, 7, 10]
    assert (cov[lobe] == 0).all() and (cov[:, lobe] == 0).all()
    assert (np.diag(cov)[[0, 1, 2, 3, 5, 6, 8, 9, 11]] > 0).all()


@pytest.mark.parametrize("metric", [ErrorMetric(), ErrorMetric(intensity_weight=0.5)],
                         ids=["per-channel", "mixed"])
def test_a_lobe_the_samples_push_past_the_physical_peak_stops_at_the_bound(metric) -> None:
    """Samples of a lobe peaking at 1e5/sr (|C| 1.2, n 63: no energy-conserving BRDF) are
    fitted with the lobe held at the bound of 1e3/sr (within 1%), and chi2 counts the
    samples' residuals alone."""
    from reconstruct.lobe_peak import PEAK_BOUND_LOG10, peak_log10

    grown = TRUE.copy()
    grown[3:9], grown[9:12] = [-1.2] * 3 + [1.2] * 3, 63.0
    s, _ = samples_of(grown, 4000, 7, noise_rel=0.01)
    fit = fit_brdf(s, metric, start=TRUE)
    assert abs(peak_log10(fit.params[None])[0] - PEAK_BOUND_LOG10) < np.log10(1.01)
    w = metric.weights(s)
    d = metric.mix((reflectance(fit.params, s.cos_i, s.cos_o, s.cos_io) - s.value) * w)
    assert fit.chi2 == pytest.approx((d**2).sum(), rel=1e-6)
