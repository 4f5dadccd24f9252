"""The parts of split clustering: errors per lumitexel, the subset, the split's start, one
split, the choice of the cluster to split, chunks, RMS figures and the final refit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reconstruct import cluster as clustering
from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import (
    ClusterSettings,
    ClusterState,
    assign_all,
    choose_subset,
    error_matrix,
    refit_on_sample,
    rms_under,
    sample_chunks,
    split_cluster,
    split_largest,
    start,
)
from reconstruct.fit import Fit, bounds, fit_brdf
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Lumitexels
from tests.test_cluster import OTHER, _two_materials
from tests.test_fit import TRUE, directions
from tests.test_fit_parts import _model

METRIC = ErrorMetric()


def _per_lumitexel(values: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(owner, weights=values, minlength=n)


def _with_counts(counts: np.ndarray, seed: int) -> Lumitexels:
    """Lumitexels of the first material with the given sample counts (some may be 0)."""
    rng = np.random.default_rng(seed)
    s = int(counts.sum())
    u, v = directions(s, rng).astype(np.float32), directions(s, rng).astype(np.float32)
    cos = u[:, 2].astype(float), v[:, 2].astype(float), np.einsum(
        "ij,ij->i", u.astype(float), v.astype(float))
    clean = reflectance(TRUE, *cos)
    sigma = 0.02 * clean + 1e-3
    n = len(counts)
    return Lumitexels(
        position=rng.uniform(size=(n, 3)), normal=np.tile(np.float32([0, 0, 1]), (n, 1)),
        face=np.zeros(n, dtype=np.int32), bary=np.full((n, 3), 1 / 3, dtype=np.float32),
        best_view=np.zeros(n, dtype=np.int16), offsets=np.r_[0, np.cumsum(counts)],
        light_dir=u, view_dir=v,
        value=(clean + sigma * rng.normal(size=clean.shape)).astype(np.float32),
        sigma=sigma.astype(np.float32), view=np.zeros(s, dtype=np.int16), meta={})


def test_the_error_matrix_is_each_lumitexels_mean_weighted_error_under_each_brdf() -> None:
    lt, _ = _two_materials(40, 9, 30)
    s = lt.samples()
    params = np.stack([TRUE, OTHER, TRUE * 1.05])
    for metric in (METRIC, ErrorMetric(intensity_weight=0.3)):
        e = error_matrix(params, s, len(lt), metric)
        w = metric.weights(s)
        for c, a in enumerate(params):
            per = metric.sample_errors((_model(a, s) - s.value) * w)
            np.testing.assert_allclose(e[:, c], _per_lumitexel(per, s.owner, len(lt)) / 9,
                                       rtol=1e-9)
    # A lumitexel without samples has no error (and no division by zero).
    e = error_matrix(params, s, len(lt) + 2, METRIC)
    assert e.shape == (42, 3) and (e[40:] == 0).all()
    # A lumitexel of one sample: its error is that sample's.
    one = s.take(s.owner == 0).take(slice(0, 1))
    e = error_matrix(params, one, 1, METRIC)
    per = METRIC.sample_errors((_model(TRUE, one) - one.value) * METRIC.weights(one))
    assert e[0, 0] == pytest.approx(per[0], rel=1e-9)


def test_the_subset_is_half_highlights_and_half_drawn_from_the_eligible() -> None:
    counts = np.r_[np.full(300, 8), np.full(100, 3)]  # the last 100 have too few samples
    lt = _with_counts(counts, 31)
    s = lt.samples()
    mirror = np.full(len(lt), -np.inf)
    np.maximum.at(mirror, s.owner, 2 * s.cos_i * s.cos_o - s.cos_io)
    rng = np.random.default_rng(0)
    chosen = choose_subset(lt, 0.25, min_samples=5, rng=rng, minimum=10, maximum=1000)
    assert len(chosen) == 100 and (np.diff(chosen) > 0).all() and chosen.max() < 300
    top = np.argsort(-mirror[:300], kind="stable")[:50]
    assert set(top) <= set(chosen)
    # The drawn half is spread over the rest, not the next best.
    rest = np.setdiff1d(chosen, top)
    assert np.median(np.argsort(np.argsort(-mirror[:300]))[rest]) > 100
    assert len(choose_subset(lt, 0.01, 5, rng, minimum=40, maximum=1000)) == 40
    assert len(choose_subset(lt, 0.9, 5, rng, minimum=10, maximum=60)) == 60
    np.testing.assert_array_equal(choose_subset(lt, 0.9, 5, rng, minimum=10, maximum=1000),
                                  np.arange(300))
    # A lumitexel with exactly the minimum count is eligible.
    assert len(choose_subset(lt, 0.9, 8, rng, minimum=10, maximum=1000)) == 300
    # Lumitexels of one sample each: the highlight half is still the best of them.
    single = _with_counts(np.ones(400, dtype=np.int64), 30)
    s1 = single.samples()
    top1 = np.argsort(-(2 * s1.cos_i * s1.cos_o - s1.cos_io), kind="stable")[:20]
    chosen1 = choose_subset(single, 0.1, 1, rng, minimum=10, maximum=1000)
    assert len(chosen1) == 40 and set(top1) <= set(chosen1)


def test_chunks_are_consecutive_ranges_of_about_the_chunk_size(monkeypatch) -> None:
    counts = np.random.default_rng(32).integers(0, 30, 500)
    lt = _with_counts(counts, 32)
    monkeypatch.setattr(clustering, "CHUNK_SAMPLES", 400)
    chunks = sample_chunks(lt)
    np.testing.assert_array_equal(np.concatenate(chunks), np.arange(len(lt)))
    sizes = np.array([counts[c].sum() for c in chunks])
    assert (sizes <= 400 + counts.max()).all() and (sizes[:-1] >= 400 - counts.max()).all()
    assert len(chunks) == pytest.approx(counts.sum() / 400, abs=1.5)


def test_rms_under_is_the_rms_of_every_labelled_sample() -> None:
    lt, material = _two_materials(60, 10, 33)
    s = lt.samples()
    params = np.stack([TRUE, OTHER])
    labels = material.astype(np.int64).copy()
    labels[:7] = -1
    value, relative = rms_under(params, labels, lt, METRIC)
    keep = labels[s.owner] >= 0
    pred = np.where(labels[s.owner, None] == 1, _model(OTHER, s), _model(TRUE, s))[keep]
    err = METRIC.sample_errors(pred - s.value[keep]).sum()
    assert value == pytest.approx(np.sqrt(err / (3 * keep.sum())), rel=1e-6)
    assert relative == pytest.approx(np.sqrt(err / (s.value[keep] ** 2).sum()), rel=1e-6)
    assert np.isnan(rms_under(params, np.full(60, -1), lt, METRIC)).all()


def test_a_split_starts_either_side_of_the_fit_along_the_main_axis() -> None:
    """``a +- tau sqrt(lambda n) e`` for a step within ten times each parameter's size,
    clipped to the bounds."""
    from reconstruct.cluster import STEP_REACH, _split_start

    rng = np.random.default_rng(34)
    q = np.linalg.qr(rng.normal(size=(12, 12)))[0]
    cov = q @ np.diag(np.r_[1e-7 * np.arange(1, 12), 4e-6]) @ q.T
    fit = Fit(TRUE, cov, 1.0, 1, 1, True)
    a1, a2, lam = _split_start(fit, cov, members=400, tau=0.5, lobes=1)
    assert lam == pytest.approx(4e-6)
    e = q[:, -1]
    np.testing.assert_allclose(np.abs((a1 - TRUE) @ e), 0.5 * np.sqrt(4e-6 * 400), rtol=1e-9)
    np.testing.assert_allclose(a1 - TRUE, -(a2 - TRUE), atol=1e-15)
    np.testing.assert_allclose(a1 - TRUE, ((a1 - TRUE) @ e) * e, atol=1e-12)
    # A huge eigenvalue: the step is cut to ten times the largest parameter's size.
    wide = cov * 1e6
    b1, b2, _ = _split_start(fit, wide, members=400, tau=0.5, lobes=1)
    lower, upper = bounds(1)
    step = (b1 - TRUE) / (np.abs(TRUE) + 0.1)
    clipped = (b1 == lower) | (b1 == upper) | (b2 == lower) | (b2 == upper)
    assert np.abs(step[~clipped]).max() <= STEP_REACH + 1e-9
    assert (b1 >= lower).all() and (b2 >= lower).all() and (b1 <= upper).all()
    assert np.abs((b1 - b2) @ e) > 10 * np.abs((a1 - a2) @ e)


def test_one_split_separates_two_materials_and_says_what_it_did() -> None:
    lt, material = _two_materials(400, 12, 35)
    state, s = start(lt, np.arange(len(lt)), METRIC, ClusterSettings(clusters=2))
    groups, fits, info = split_cluster(s, len(lt), np.arange(len(lt)), state.first, METRIC,
                                       ClusterSettings(clusters=2))
    assert info["split"] and info["rounds"] >= 2 and info["eigenvalue"] > 0
    assert info["sizes"] == [len(g) for g in groups]
    np.testing.assert_array_equal(np.sort(np.concatenate(groups)), np.arange(len(lt)))
    for g, f in zip(groups, fits, strict=True):
        assert len(set(material[g])) == 1
        truth = TRUE if material[g[0]] == 0 else OTHER
        assert np.abs(f.params[:3] / truth[:3] - 1).max() < 0.05
    few = np.arange(1)  # one lumitexel cannot be split into two fits
    assert split_cluster(s, len(lt), few, state.first, METRIC,
                         ClusterSettings(clusters=2))[:2] == ([], [])


def test_the_cluster_with_the_largest_summed_error_is_split() -> None:
    """Two clusters, one holding both materials, the other one of them: the mixed one is
    split, whatever its index, and after the reassignment no cluster mixes them."""
    lt, material = _two_materials(450, 12, 36)
    index = np.arange(450)
    sel = np.nonzero((index < 300) | (material == 0))[0]
    s, m = lt.samples(sel), material[sel]
    labels = (sel < 300).astype(np.int32)
    fits = [fit_brdf(s.take(labels[s.owner] == c), METRIC, covariance=False) for c in (0, 1)]
    state = ClusterState(fits, labels, fits[1])
    assert split_largest(state, s, METRIC, ClusterSettings(clusters=3))
    assert len(state.fits) == 3 and state.history[-1]["cluster"] == 1
    assert state.history[-1]["split"]
    table = np.zeros((3, 2), dtype=np.int64)
    np.add.at(table, (state.labels, m), 1)
    assert table.max(axis=1).sum() >= 0.98 * len(sel)


def test_a_single_material_that_cannot_be_split_further_stops_with_a_warning(caplog) -> None:
    lt = _with_counts(np.full(3, 6), 38)  # three lumitexels: one fit, no two
    with caplog.at_level("WARNING", logger="lumirig.reconstruct"):
        state = clustering.cluster(lt, np.arange(3), METRIC, ClusterSettings(clusters=3))
    assert len(state.fits) == 1 and "no cluster can be split" in caplog.text
    assert all(not h["split"] for h in state.history)
    with pytest.raises(ValueError, match="too few to fit"):
        start(_with_counts(np.full(2, 1), 39), np.arange(2), METRIC, ClusterSettings(clusters=3))


def test_the_final_labels_and_errors_of_every_lumitexel() -> None:
    lt, material = _two_materials(200, 10, 40)
    empty = dataclasses.replace(
        lt, position=np.r_[lt.position, np.zeros((1, 3))], normal=np.r_[lt.normal, lt.normal[:1]],
        face=np.r_[lt.face, 0], bary=np.r_[lt.bary, lt.bary[:1]], best_view=np.r_[lt.best_view, 0],
        offsets=np.r_[lt.offsets, lt.offsets[-1]])
    params = np.stack([TRUE, OTHER])
    labels, errors, result = assign_all(params, empty, METRIC)
    assert labels[-1] == -1 and np.isnan(errors[-1]) and len(result.labels) == 200
    assert (labels[:200] == material).mean() > 0.95
    s = lt.samples()
    w = METRIC.weights(s)
    for c, a in enumerate(params):
        per = _per_lumitexel(METRIC.sample_errors((_model(a, s) - s.value) * w), s.owner, 200)
        mine = labels[:200] == c
        np.testing.assert_allclose(errors[:200][mine], per[mine] / 10, rtol=1e-6)


def test_the_final_refit_uses_the_lumitexels_each_cluster_wins() -> None:
    lt, _ = _two_materials(600, 10, 41)
    settings = ClusterSettings(clusters=3)
    off = [Fit(TRUE * 1.03, None, 0.0, 1, 0, True), Fit(OTHER * 0.97, None, 0.0, 1, 0, True),
           Fit(TRUE * np.r_[[3.0] * 3, [1.0] * 9], None, 0.0, 1, 0, True)]  # too bright: wins none
    refit = refit_on_sample(off, lt, METRIC, settings, np.random.default_rng(0), 200)
    assert refit[2] is off[2]
    for f, truth in zip(refit[:2], (TRUE, OTHER), strict=True):  # from 3% off to within 1%
        assert np.abs(f.params[:3] / truth[:3] - 1).max() < 0.01
        assert f.covariance is not None and (np.diag(f.covariance)[:3] > 0).all()
