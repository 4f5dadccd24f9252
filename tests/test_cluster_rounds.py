"""The rounds of split clustering: the reassignment after a split, a split's rounds and its
start near zero and near the peak bound, what one fit takes, the final refit's sample, and
the progress it reports."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reconstruct import cluster as clustering
from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import (
    STEP_REACH,
    ClusterSettings,
    ClusterState,
    _fit,
    _reassign,
    _split_start,
    error_matrix,
    refit_on_sample,
    split_cluster,
    split_largest,
    start,
)
from reconstruct.fit import Fit, bounds, fit_brdf
from reconstruct.lafortune import reflectance
from reconstruct.lobe_peak import PEAK_BOUND_LOG10, peak_log10
from reconstruct.lumitexels import Lumitexels
from tests.test_fit import TRUE, directions

METRIC = ErrorMetric()
# Four materials as unlike as painted parts: a glossy orange, a sharper blue, a near-matte
# grey and a dark, broad red.
BRDFS = [TRUE,
         np.r_[[0.1, 0.3, 0.55], [-1.0] * 3, [1.0] * 3, [60.0] * 3],
         np.r_[[0.4, 0.42, 0.38], [-0.9] * 3, [0.9] * 3, [8.0] * 3],
         np.r_[[0.45, 0.08, 0.06], [-0.8] * 3, [0.8] * 3, [4.0] * 3]]


def _patches(material: np.ndarray, per: int, seed: int) -> Lumitexels:
    """Lumitexels of the given materials (n,) (indices into ``BRDFS``), ``per`` samples each
    at random direction pairs, with 2% noise."""
    rng = np.random.default_rng(seed)
    n, s = len(material), len(material) * per
    u, v = directions(s, rng), directions(s, rng)
    cos = u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
    owner = np.repeat(np.arange(n), per)
    clean = np.zeros((s, 3))
    for k in np.unique(material):
        at = material[owner] == k
        clean[at] = reflectance(BRDFS[k], *(c[at] for c in cos))
    sigma = 0.02 * clean + 1e-3
    return Lumitexels(
        position=np.zeros((n, 3)), normal=np.tile(np.float32([0, 0, 1]), (n, 1)),
        face=np.zeros(n, dtype=np.int32), bary=np.full((n, 3), 1 / 3, dtype=np.float32),
        best_view=np.zeros(n, dtype=np.int16), offsets=np.arange(n + 1) * per,
        light_dir=u.astype(np.float32), view_dir=v.astype(np.float32),
        value=(clean + sigma * rng.normal(size=clean.shape)).astype(np.float32),
        sigma=sigma.astype(np.float32), view=np.zeros(s, dtype=np.int16), meta={})


def _fit_of(s, members: np.ndarray, start_params: np.ndarray | None = None) -> Fit:
    return fit_brdf(s.take(np.isin(s.owner, members)), METRIC, start=start_params,
                    covariance=False)


def test_after_a_split_every_lumitexel_moves_to_its_best_cluster_and_only_changed_ones_refit():
    """Clusters 0 and 2 hold some lumitexels of material 1, whose cluster is 1; cluster 3 is
    its material's alone. The reassignment moves the strays (0 -> 1 and 2 -> 1, both
    directions of index), refits the three clusters they left or joined, and leaves
    cluster 3's BRDF as it was, though it is a little off its material."""
    material = np.repeat(np.arange(4), 60)
    lt = _patches(material, 10, 50)
    s = lt.samples()
    labels = material.astype(np.int32).copy()
    stray = np.nonzero(material == 1)[0]
    labels[stray[:15]], labels[stray[15:30]] = 0, 2
    fits = [_fit_of(s, np.nonzero(labels == c)[0]) for c in range(3)]
    fits.append(Fit(BRDFS[3] * np.r_[[1.02] * 3, [1.0] * 9], None, 0.0, 1, 0, True))
    state = ClusterState(list(fits), labels, fits[0])
    _reassign(state, s, len(lt), METRIC, ClusterSettings(clusters=4))
    np.testing.assert_array_equal(state.labels, material)
    assert state.fits[3] is fits[3]
    for c in range(3):
        own = _fit_of(s, np.nonzero(material == c)[0], fits[c].params)
        assert state.fits[c] is not fits[c]
        np.testing.assert_allclose(state.fits[c].params, own.params, rtol=0.02)
        np.testing.assert_allclose(state.fits[c].params[:3], BRDFS[c][:3], rtol=0.03)
    # The lumitexels now fit their clusters: each the lowest error of its row.
    e = error_matrix(state.params, s, len(lt), METRIC)
    np.testing.assert_array_equal(e.argmin(axis=1), state.labels)


def test_a_splits_rounds_stop_when_no_lumitexel_moves_or_at_the_bound() -> None:
    material = np.repeat([0, 2], 150)
    lt = _patches(material, 12, 51)
    state, s = start(lt, np.arange(len(lt)), METRIC, ClusterSettings(clusters=2))
    everyone = np.arange(len(lt))
    groups, _, info = split_cluster(s, len(lt), everyone, state.first, METRIC,
                                    ClusterSettings(clusters=2))
    assert info["split"] and 2 <= info["rounds"] <= 6  # settled well before 20 rounds
    assert sorted(len(set(material[g])) for g in groups) == [1, 1]
    for bound in (1, 2):
        groups, fits, info = split_cluster(s, len(lt), everyone, state.first, METRIC,
                                           ClusterSettings(clusters=2, max_rounds=bound))
        assert info["split"] and info["rounds"] == bound
        assert sum(len(g) for g in groups) == len(lt) and all(f is not None for f in fits)


def test_the_cluster_split_is_the_one_with_the_largest_error_and_only_its_members() -> None:
    """Three clusters, the middle one mixing two materials: only its members are split
    between the two new BRDFs; the new one takes the next index."""
    material = np.repeat([0, 1, 2, 3], 80)
    lt = _patches(material, 10, 52)
    s = lt.samples()
    labels = np.array([0, 1, 1, 2], dtype=np.int32)[material]
    fits = [_fit_of(s, np.nonzero(labels == c)[0]) for c in range(3)]
    state = ClusterState(fits, labels.copy(), fits[0])
    assert split_largest(state, s, METRIC, ClusterSettings(clusters=4))
    info = state.history[-1]
    assert info["cluster"] == 1 and sum(info["sizes"]) == 160
    assert set(state.labels[material == 1]) | set(state.labels[material == 2]) == {1, 3}
    assert state.labels[material == 1][0] != state.labels[material == 2][0]


def test_a_fit_needs_four_thirds_of_its_parameters_in_samples_and_two_lumitexels() -> None:
    lt = _patches(np.zeros(20, dtype=np.int64), 8, 53)
    s = lt.samples()
    settings = ClusterSettings(clusters=2)
    # 12 parameters: 16 samples (48 residuals) suffice, 15 do not.
    two = _fit(s, len(lt), np.array([0, 1]), METRIC, settings, None)
    assert two is not None and two.dof == 3 * 16 - 12
    few = s.take(np.r_[np.arange(8), np.arange(8, 15)])
    assert _fit(few, len(lt), np.array([0, 1]), METRIC, settings, None) is None
    lone = _patches(np.zeros(3, dtype=np.int64), 30, 53)
    assert _fit(lone.samples(), 3, np.array([1]), METRIC, settings, None) is None  # one lumitexel
    assert two.covariance is None
    with_cov = _fit(s, len(lt), np.arange(20), METRIC, settings, None, covariance=True)
    assert with_cov.covariance is not None and with_cov.covariance.shape == (12, 12)


def test_a_fit_of_more_samples_than_its_limit_runs_on_that_many() -> None:
    lt = _patches(np.zeros(50, dtype=np.int64), 10, 54)
    s = lt.samples()
    capped = _fit(s, len(lt), np.arange(50), METRIC,
                  ClusterSettings(clusters=2, max_samples=300), None, covariance=True)
    assert capped.dof == 3 * 300 - 12
    whole = _fit(s, len(lt), np.arange(50), METRIC,
                 ClusterSettings(clusters=2, max_samples=500), None)
    assert whole.dof == 3 * 500 - 12
    # The covariance comes from every sample: smaller than the 300 drawn would give.
    drawn = fit_brdf(s.take(np.arange(300)), METRIC)
    assert np.trace(capped.covariance[:3, :3]) < np.trace(drawn.covariance[:3, :3])


def test_a_step_from_a_parameter_at_zero_is_cut_to_ten_times_its_floor() -> None:
    """A covariance wide along the blue albedo, which is 0: the step there moves it by ten
    times its floor of 0.1, one start at +1, the other clipped to the bound 0."""
    a = TRUE.copy()
    a[2] = 0.0
    cov = np.diag(np.r_[[1e-8] * 2, 1e4, [1e-8] * 9])
    b1, b2, lam = _split_start(Fit(a, cov, 1.0, 1, 1, True), cov, members=100, tau=0.5,
                               lobes=1)
    assert lam == pytest.approx(1e4)
    assert sorted([b1[2], b2[2]]) == pytest.approx([0.0, STEP_REACH * 0.1])
    np.testing.assert_allclose(np.delete(b1, 2), np.delete(a, 2), atol=1e-6)


def test_split_starts_past_the_peak_bound_are_drawn_in_to_it() -> None:
    """A lobe whose peak is 10^2.5/sr and whose exponent's spread is wide: the starts are
    shortened until the higher peak sits at the bound, not short of it."""
    a = np.r_[[0.3] * 3, [-1.2] * 3, [1.2] * 3, [2.5 / np.log10(1.2)] * 3]
    lower, upper = bounds(1)
    cov = np.diag(np.r_[[1e-10] * 9, [4.0] * 3])
    b1, b2, _ = _split_start(Fit(a, cov, 1.0, 1, 1, True), cov, members=400, tau=0.5,
                             lobes=1)
    peaks = peak_log10(np.stack([b1, b2]))
    assert peaks.max() <= PEAK_BOUND_LOG10 and peaks.max() == pytest.approx(PEAK_BOUND_LOG10,
                                                                             abs=1e-6)
    np.testing.assert_allclose(b1 - a, -(b2 - a), atol=1e-9)
    assert (b1 >= lower).all() and (b2 >= lower).all() and (b1 <= upper).all()


def test_the_final_refit_on_a_sample_as_large_as_the_lumitexels_with_samples() -> None:
    """Of 1000 lumitexels only 200 have samples: a sample of 100 per cluster for two clusters
    is every one of those 200, and each cluster's refit is its fit to the ones it wins."""
    material = np.repeat([0, 1], 100)
    seen = _patches(material, 10, 55)
    n = 1000
    where = np.sort(np.random.default_rng(55).choice(n, 200, replace=False))
    counts = np.zeros(n, dtype=np.int64)
    counts[where] = 10
    lt = Lumitexels(
        position=np.zeros((n, 3)), normal=np.tile(np.float32([0, 0, 1]), (n, 1)),
        face=np.zeros(n, dtype=np.int32), bary=np.full((n, 3), 1 / 3, dtype=np.float32),
        best_view=np.zeros(n, dtype=np.int16), offsets=np.r_[0, np.cumsum(counts)],
        light_dir=seen.light_dir, view_dir=seen.view_dir, value=seen.value, sigma=seen.sigma,
        view=seen.view, meta={})
    settings = ClusterSettings(clusters=2)
    off = [Fit(BRDFS[k] * np.r_[[1.03] * 3, [1.0] * 9], None, 0.0, 1, 0, True) for k in (0, 1)]
    refit = refit_on_sample(off, lt, METRIC, settings, np.random.default_rng(0), 100)
    s = seen.samples()
    for k in (0, 1):
        expected = _fit(s, 200, np.nonzero(material == k)[0], METRIC, settings,
                        off[k].params, covariance=True)
        np.testing.assert_allclose(refit[k].params, expected.params, rtol=1e-9)
        assert refit[k].dof == expected.dof == 3 * 1000 - 12


def test_clustering_reports_its_progress_per_cluster() -> None:
    material = np.repeat([0, 1, 2], 100)
    lt = _patches(material, 10, 56)
    ticks = []
    state = clustering.cluster(lt, np.arange(len(lt)), METRIC, ClusterSettings(clusters=3),
                               progress=lambda *t: ticks.append(t))
    assert len(state.fits) == 3
    assert ticks == [("clustering", k, 3) for k in (1, 2, 3)]


def test_the_final_refit_draws_its_sample_per_cluster() -> None:
    """1000 lumitexels, 100 per cluster for two clusters: the refits together use the
    samples of 200 of them, each lumitexel once."""
    lt = _patches(np.repeat([0, 1], 500), 10, 57)
    settings = ClusterSettings(clusters=2)
    off = [Fit(BRDFS[k] * np.r_[[1.03] * 3, [1.0] * 9], None, 0.0, 1, 0, True) for k in (0, 1)]
    refit = refit_on_sample(off, lt, METRIC, settings, np.random.default_rng(1), 100)
    assert sum((f.dof + 12) // 3 for f in refit) == 200 * 10


def test_a_lumitexel_of_one_sample_is_assigned() -> None:
    from reconstruct.cluster import assign_all

    lt = _patches(np.repeat([0, 1], 100), 10, 58)
    cut = np.r_[lt.offsets[:-1], lt.offsets[-2] + 1]  # the last lumitexel keeps one sample
    one = dataclasses.replace(lt, offsets=cut)
    labels, errors, _ = assign_all(np.stack(BRDFS[:2]), one, METRIC)
    assert labels[-1] == 1 and np.isfinite(errors[-1])
