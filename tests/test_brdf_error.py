"""The seed's error figures: RMS and relative RMS over samples, and the weights of a fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reconstruct.brdf_error import ErrorMetric, rms
from reconstruct.lumitexels import Samples


def _samples(value: np.ndarray, sigma: np.ndarray | None = None) -> Samples:
    n = len(value)
    ones = np.ones(n)
    return Samples(ones, ones, ones, value, np.zeros_like(value) if sigma is None else sigma,
                   np.zeros(n, dtype=np.int64))


def test_rms_is_the_root_mean_square_difference_and_relative_to_the_samples_own() -> None:
    """Plain RGB differences (s = 1): RMS = sqrt(mean d^2) over samples and channels, the
    relative figure that over sqrt(mean r^2); with s = 0.25 the grey part counts a quarter."""
    rng = np.random.default_rng(4)
    value = rng.uniform(0.05, 0.6, size=(50, 3))
    d = rng.normal(0.0, 0.02, size=(50, 3))
    got, rel = rms(value + d, _samples(value), ErrorMetric())
    assert got == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-12)
    assert rel == pytest.approx(np.sqrt(np.mean(d**2) / np.mean(value**2)), rel=1e-12)
    grey = d.mean(axis=1, keepdims=True)
    quarter = np.sqrt((0.25 * 3 * grey[:, 0] ** 2 + ((d - grey) ** 2).sum(axis=1)).sum() / 150)
    assert rms(value + d, _samples(value), ErrorMetric(0.25))[0] == pytest.approx(quarter,
                                                                                 rel=1e-12)
    one, one_rel = rms(value[:1] + 0.1, _samples(value[:1]), ErrorMetric())
    assert one == pytest.approx(0.1, rel=1e-12)
    assert one_rel == pytest.approx(0.1 / np.sqrt(np.mean(value[0] ** 2)), rel=1e-12)


def test_no_samples_and_zero_samples_give_zero_rms_and_no_relative_figure() -> None:
    empty = np.zeros((0, 3))
    value, rel = rms(empty, _samples(empty), ErrorMetric())
    assert value == 0.0 and np.isnan(rel)
    zeros = np.zeros((4, 3))
    value, rel = rms(zeros + 0.5, _samples(zeros), ErrorMetric())
    assert value == pytest.approx(0.5) and np.isnan(rel)


@pytest.mark.parametrize("s", [0.0, 0.25, 2.0])
def test_mixed_residuals_carry_the_weighted_error_for_any_intensity_weight(s: float) -> None:
    """The mixed vector's squared norm is s I + D for weights below, above and at zero."""
    d = np.random.default_rng(5).normal(size=(20, 3))
    metric = ErrorMetric(intensity_weight=s)
    mixed = metric.mix(d.copy())
    np.testing.assert_allclose((mixed**2).sum(axis=1), metric.sample_errors(d), rtol=1e-12)


def test_weights_add_the_relative_floor_in_quadrature_and_stay_finite_at_zero() -> None:
    value = np.array([[100.0, 0.0, 3.0]])
    sigma = np.array([[0.0, 0.0, 0.04]])
    w = ErrorMetric().weights(_samples(value, sigma))
    np.testing.assert_allclose(w[0], [1.0, 1e15, 1.0 / np.hypot(0.04, 0.03)], rtol=1e-12)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ErrorMetric().intensity_weight = 0.5  # type: ignore[misc]
