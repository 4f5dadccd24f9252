"""Dead lobes: found by their share of the reflectance, restarted where the samples show a
highlight, left alone where they show none."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reconstruct import cluster as clustering
from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import ClusterSettings, _fit
from reconstruct.fit import Fit, initial_guess
from reconstruct.lafortune import reflectance
from reconstruct.lobe_revival import DEAD_SHARE, lobe_shares, revival_start
from reconstruct.lumitexels import Samples
from tests.test_fit import TRUE, samples_of

METRIC = ErrorMetric()
GLOSSY = np.r_[TRUE[:3], [-1.0] * 3, [1.0] * 3, TRUE[9:]]  # lobes peaking at 1/sr
# The green lobe as the angels' clusters inherited it: its base C_xy (u.v - uz vz) + C_z uz vz
# is negative wherever a sample is not near grazing.
DEAD_GREEN = GLOSSY.copy()
DEAD_GREEN[[4, 7, 10]] = -0.67, -2.0, 9.25


def _lit_and_seen_steeply() -> tuple[Samples, int]:
    """Samples of ``GLOSSY`` lit and seen within 60 degrees of the normal, 10 to a
    lumitexel, and the lumitexel count."""
    s, _ = samples_of(GLOSSY, 16000, 63, noise_rel=0.02)
    s = s.take((s.cos_i > 0.5) & (s.cos_o > 0.5))
    s = dataclasses.replace(s, owner=np.arange(len(s)) // 10)
    return s, int(s.owner[-1]) + 1


def test_a_lobes_share_is_its_part_of_the_channels_summed_reflectance() -> None:
    a = np.r_[TRUE, 0.3, 0.35, 0.4, 0.5, 0.45, 0.4, 3.0, 2.5, 4.0]
    s, _ = samples_of(a, 3000, 60)
    total = reflectance(a, s.cos_i, s.cos_o, s.cos_io).sum(axis=0)
    diffuse = reflectance(np.r_[a[:3], ([0.0] * 6 + [1.0] * 3) * 2], s.cos_i, s.cos_o,
                          s.cos_io).sum(axis=0)
    second = reflectance(np.r_[np.zeros(9), [1.0] * 3, a[12:]], s.cos_i, s.cos_o,
                         s.cos_io).sum(axis=0)
    shares = lobe_shares(a, s)
    assert shares.shape == (2, 3)
    np.testing.assert_allclose(shares[1], second / total, rtol=1e-9)
    np.testing.assert_allclose(shares.sum(axis=0), 1 - diffuse / total, rtol=1e-9)
    few = s.take(slice(0, 3))  # a sum of reflectance below 1/sr
    total = reflectance(a, few.cos_i, few.cos_o, few.cos_io).sum(axis=0)
    second = reflectance(np.r_[np.zeros(9), [1.0] * 3, a[12:]], few.cos_i, few.cos_o,
                         few.cos_io).sum(axis=0)
    assert total.max() < 1
    np.testing.assert_allclose(lobe_shares(a, few)[1], second / total, rtol=1e-9)
    black = np.r_[np.zeros(3), [0.0] * 3, [0.0] * 3, [5.0] * 3]
    np.testing.assert_array_equal(lobe_shares(black, s), np.zeros((1, 3)))


def test_a_dead_lobe_is_restarted_from_the_samples_start_and_the_rest_kept() -> None:
    s, _ = samples_of(GLOSSY, 4000, 61, noise_rel=0.02)
    shares = lobe_shares(DEAD_GREEN, s)
    assert shares[0, 1] < DEAD_SHARE < shares[0, [0, 2]].min()
    again = revival_start(Fit(DEAD_GREEN, None, 1.0, 1, 1, True), s, METRIC)
    assert again is not None
    np.testing.assert_array_equal(np.delete(again, [1, 4, 7, 10]),
                                  np.delete(DEAD_GREEN, [1, 4, 7, 10]))
    np.testing.assert_array_equal(again[[1, 4, 7, 10]],
                                  initial_guess(s, METRIC, 1)[[1, 4, 7, 10]])
    assert lobe_shares(again, s)[0, 1] > 0.1
    assert revival_start(Fit(GLOSSY, None, 1.0, 1, 1, True), s, METRIC) is None


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_a_channel_without_a_highlight_keeps_its_lobe_dead(channel) -> None:
    """The samples' BRDF has no lobe in one channel, the fit's lobe there is dead: nothing to
    restart; with another channel's lobe dead too, that one alone is restarted."""
    matte = GLOSSY.copy()
    matte[[3 + channel, 6 + channel]] = 0.0
    s, _ = samples_of(matte, 4000, 62, noise_rel=0.02)
    fitted = GLOSSY.copy()
    fitted[[3 + channel, 6 + channel, 9 + channel]] = -0.67, -2.0, 9.25
    assert revival_start(Fit(fitted, None, 1.0, 1, 1, True), s, METRIC) is None
    other = (channel + 1) % 3
    fitted[[3 + other, 6 + other, 9 + other]] = -0.67, -2.0, 9.25
    again = revival_start(Fit(fitted, None, 1.0, 1, 1, True), s, METRIC)
    changed = [other, 3 + other, 6 + other, 9 + other]
    np.testing.assert_array_equal(np.delete(again, changed), np.delete(fitted, changed))
    np.testing.assert_array_equal(again[changed], initial_guess(s, METRIC, 1)[changed])


@pytest.mark.parametrize("revive", [True, False])
def test_a_cluster_fit_from_a_parents_dead_lobe_finds_its_materials_lobe(revive, monkeypatch):
    """Samples seen and lit within 60 degrees of the normal, as a capture's are: without
    the restart LM leaves the green lobe where it started, for no sample moves it; with it
    the fit finds the material's green lobe."""
    if not revive:
        monkeypatch.setattr(clustering, "revival_start", lambda *a: None)
    s, n = _lit_and_seen_steeply()
    fit = _fit(s, n, np.arange(n), METRIC, ClusterSettings(clusters=2), DEAD_GREEN)
    assert fit.covariance is None
    green, truth = lobe_shares(fit.params, s)[0, 1], lobe_shares(GLOSSY, s)[0, 1]
    if revive:
        assert green == pytest.approx(truth, rel=0.05)
        np.testing.assert_allclose(fit.params[[1, 4, 7, 10]], GLOSSY[[1, 4, 7, 10]], rtol=0.1)
    else:
        assert green < 0.1 * truth


def test_only_the_dead_lobe_of_a_two_lobe_fit_is_restarted() -> None:
    second = np.r_[[0.5] * 3, [0.5] * 3, [3.0] * 3]
    s, _ = samples_of(np.r_[GLOSSY, second], 4000, 64, noise_rel=0.02)
    fitted = np.r_[GLOSSY, second]
    fitted[[13, 16, 19]] = -0.67, -2.0, 9.25
    dead = lobe_shares(fitted, s) < DEAD_SHARE
    np.testing.assert_array_equal(dead, [[False] * 3, [False, True, False]])
    again = revival_start(Fit(fitted, None, 1.0, 2, 1, True), s, METRIC)
    changed = [1, 13, 16, 19]
    np.testing.assert_array_equal(np.delete(again, changed), np.delete(fitted, changed))
    np.testing.assert_array_equal(again[changed], initial_guess(s, METRIC, 2)[changed])


@pytest.mark.parametrize("worse", [2.0, 1.0])
def test_a_restart_that_fits_no_better_is_dropped(worse, monkeypatch) -> None:
    """The restart replaces the fit only when its chi-square is lower: here it is made
    twice as high, or as high."""
    real = clustering.fit_brdf
    calls = []

    def fit_brdf(*args, **kwargs):
        fit = real(*args, **kwargs)
        calls.append(fit)
        return fit if len(calls) == 1 else dataclasses.replace(fit, chi2=calls[0].chi2 * worse)

    monkeypatch.setattr(clustering, "fit_brdf", fit_brdf)
    s, n = _lit_and_seen_steeply()
    fit = _fit(s, n, np.arange(n), METRIC, ClusterSettings(clusters=2), DEAD_GREEN)
    assert len(calls) == 2 and fit is calls[0]
