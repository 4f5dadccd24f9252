"""The material count from the data: each split judged by what projection leaves of it."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import ClusterSettings
from reconstruct.config import ReconstructConfig
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Lumitexels
from reconstruct.material_count import CountRule, count_and_cluster, split_row
from reconstruct.reconstruction import run
from tests.materials_scene import TWO_GGX, TWO_LAFORTUNE, capture_three_materials, with_materials
from tests.test_fit import TRUE, directions

# A glossy orange, a blue of sharper gloss, a near-matte grey: as unlike as painted parts.
MATERIALS = [TRUE,
             np.r_[[0.1, 0.3, 0.55], [-1.0] * 3, [1.0] * 3, [60.0] * 3],
             np.r_[[0.4, 0.42, 0.38], [-0.9] * 3, [0.9] * 3, [8.0] * 3]]
NOISE_REL = 0.02
SETTINGS = ClusterSettings(clusters=1, settled=1e-3)


def _strip(regions: list[tuple[int, float]], n: int = 1800, per: int = 10, seed: int = 0,
           variation: float = 0.1) -> tuple[Lumitexels, np.ndarray]:
    """Lumitexels along a 10 cm strip, split into ``regions`` (material index, share of the
    strip) in that order; each lumitexel's BRDF its material's scaled by a smooth field
    within ``1 +- variation``; samples at random direction pairs with relative noise
    ``NOISE_REL``. Also the material (n,) of each."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 0.1, n)
    edges = np.cumsum([share for _, share in regions]) * n
    material = np.array([k for k, _ in regions])[np.searchsorted(edges, np.arange(n),
                                                                  side="right")]
    s = n * per
    u, v = directions(s, rng), directions(s, rng)
    cos = u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
    owner = np.repeat(np.arange(n), per)
    scale = 1.0 + variation * np.sin(2 * np.pi * x / 0.03 + rng.uniform(0, 6.3))
    clean = np.zeros((s, 3))
    for k in np.unique(material):
        at = material[owner] == k
        clean[at] = reflectance(MATERIALS[k], *(c[at] for c in cos)) * scale[owner[at], None]
    sigma = NOISE_REL * clean + 1e-3
    value = clean + sigma * rng.normal(size=clean.shape)
    lt = Lumitexels(
        position=np.c_[x, np.zeros(n), np.zeros(n)], normal=np.tile(np.float32([0, 0, 1]), (n, 1)),
        face=np.zeros(n, dtype=np.int32), bary=np.full((n, 3), 1 / 3, dtype=np.float32),
        best_view=np.zeros(n, dtype=np.int16), offsets=np.arange(n + 1) * per,
        light_dir=u.astype(np.float32), view_dir=v.astype(np.float32),
        value=value.astype(np.float32), sigma=sigma.astype(np.float32),
        view=np.zeros(s, dtype=np.int16), meta={})
    return lt, material


def _count(lt: Lumitexels, given: int | None = None, rule: CountRule | None = None):
    return count_and_cluster(lt, np.arange(len(lt)), ErrorMetric(), SETTINGS, given,
                             rule or CountRule())


def _purity(labels: np.ndarray, material: np.ndarray) -> float:
    table = np.zeros((labels.max() + 1, material.max() + 1), dtype=np.int64)
    np.add.at(table, (labels, material), 1)
    return table.max(axis=1).sum() / len(labels)


@pytest.mark.parametrize("regions", [[(0, 1.0)], [(0, 0.6), (1, 0.4)],
                                     [(0, 0.5), (1, 0.3), (2, 0.2)]],
                         ids=["one", "two", "three"])
def test_auto_finds_the_materials_and_keeps_2m_minus_1_clusters(regions) -> None:
    lt, material = _strip(regions)
    state, count = _count(lt)
    m = len(regions)
    assert count.found == m and count.chosen == m and not count.at_least
    assert len(state.fits) == 2 * m - 1
    assert count.remark() is None
    # Every material's lumitexels sit together in clusters of their own.
    owner_of_cluster = np.zeros((2 * m - 1, m), dtype=np.int64)
    np.add.at(owner_of_cluster, (state.labels, material), 1)
    assert (owner_of_cluster.max(axis=1) / owner_of_cluster.sum(axis=1)).min() > 0.95
    # The lookahead's splits were tried, and none of them was a material.
    extra = count.splits[m:]
    assert len(extra) >= 2 and not any(r["new_material"] for r in extra)


def test_strong_variation_within_one_material_is_not_a_second_one() -> None:
    lt, _ = _strip([(0, 1.0)], variation=0.3)
    state, count = _count(lt)
    # The split along the variation lowers the cluster error by far more than the noise, but
    # projection takes that up (its share stays near zero).
    assert count.found == 1 and len(state.fits) == 1
    assert max(abs(r["better_share"]) for r in count.splits[1:]) < 0.5 * CountRule().share


def test_a_split_counts_at_the_rules_share_and_not_below() -> None:
    lt, _ = _strip([(0, 0.5), (1, 0.3), (2, 0.2)])
    _, count = _count(lt)
    third = count.splits[2]["better_share"]  # the split that found the third material
    assert 0.05 < third < 0.6
    _, strict = _count(lt, rule=CountRule(share=third + 0.01))
    assert strict.found == 2
    _, lenient = _count(lt, rule=CountRule(share=third - 0.01))
    assert lenient.found == 3
    _, blind = _count(lt, rule=CountRule(gain=1e5))  # a gain no residual reaches
    assert blind.found == 1


def test_the_share_is_net_of_the_lumitexels_a_split_explains_worse() -> None:
    rule = CountRule()
    before = np.r_[np.full(50, 40.0), np.full(30, 1.0), np.full(20, 2.0)]
    swapped = np.r_[np.full(50, 1.0), np.full(30, 40.0), np.full(20, 2.0)]
    row = split_row(3, swapped, 0.05, before, rule)
    assert row["better_share"] == pytest.approx(0.5 - 0.3) and row["new_material"]
    even = split_row(3, np.r_[swapped[:30], np.full(20, 40.0), swapped[50:]], 0.05, before,
                     rule)
    assert even["better_share"] == pytest.approx(0.3 - 0.3) and not even["new_material"]
    small = split_row(3, before - rule.gain * 0.99, 0.05, before, rule)  # noise-sized changes
    assert small["better_share"] == 0.0
    first = split_row(1, before, 0.05, None, rule)
    assert first["better_share"] is None and not first["new_material"]


def test_an_island_of_a_third_material_is_found_past_a_split_that_finds_none() -> None:
    lt, material = _strip([(0, 0.45), (2, 0.06), (0, 0.09), (1, 0.4)], variation=0.2)
    state, count = _count(lt)
    assert count.found == 3
    found = [r["new_material"] for r in count.splits[1:]]
    last = len(found) - 1 - found[::-1].index(True)
    assert not all(found[:last])  # the island came after a split that found no material
    assert _purity(state.labels, material) > 0.95


def test_a_given_count_the_data_contradict_is_said_in_one_line() -> None:
    lt, _ = _strip([(0, 0.6), (1, 0.4)])
    state, low = _count(lt, given=1)
    assert len(state.fits) == 1 and low.chosen == 1 and low.found == 2 and low.at_least
    assert "at least 2 materials, not the 1 given" in low.remark()
    state, high = _count(lt, given=3)
    assert len(state.fits) == 5 and high.chosen == 3 and high.found == 2
    line = high.remark()
    assert "2 materials, not the 3 given" in line and "\n" not in line
    assert "no split past 2 clusters" in line
    assert f"more than {max(0.0, *(r['better_share'] for r in high.splits[2:])):.1%}" in line
    _, right = _count(lt, given=2)
    assert right.remark() is None


def test_the_count_is_kept_as_json_with_a_row_per_cluster_count() -> None:
    lt, _ = _strip([(0, 0.6), (1, 0.4)])
    _, count = _count(lt)
    doc = count.to_json()
    assert doc["found"] == doc["chosen"] == 2 and doc["given"] is None
    assert [r["clusters"] for r in doc["splits"]] == list(range(1, len(doc["splits"]) + 1))
    assert doc["splits"][0]["better_share"] is None
    first, second = doc["splits"][:2]
    assert second["misfit_mean"] < 0.1 * first["misfit_mean"]
    assert doc["rule"] == {"gain": 25.0, "share": 0.03, "lookahead": 2}


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("materials", [TWO_LAFORTUNE, TWO_GGX],
                         ids=["default scene's materials", "mismatch scene's GGX"])
def test_auto_finds_two_materials_in_a_captured_scene(tmp_path, materials: str) -> None:
    capture = capture_three_materials(tmp_path, scene_text=with_materials(materials))
    config = ReconstructConfig(name="auto", projection={"pfa": False})
    rec = run(config, capture, capture / "truth" / "object.ply")
    s = rec.summary
    assert s["M"] == s["materials_found"] == 2 and s["C"] == 3 and s["materials_given"] is None
    shares = [r["better_share"] for r in s["material_count"]["splits"][2:]]
    assert len(shares) >= 2 and max(abs(x) for x in shares) < 0.5 * CountRule().share
