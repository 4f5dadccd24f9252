"""Split clustering on the seed's kinds of layouts, at the lumitexel level: the figurines'
painted materials (islands, stripes, a cap, a GGX material the fit does not contain, two
materials told apart by their lobe alone) sampled at random direction pairs with 2% noise,
the clusters mapped to materials by majority and compared with the truth."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import ClusterSettings, assign_all, choose_subset
from reconstruct.lumitexels import Lumitexels
from reconstruct.material_count import CountRule, count_and_cluster
from rig.configfile import load_config
from sim.figurine import figurine
from sim.reconstruction_errors import adjusted_rand_index
from sim.scene_config import Layer, Material, SceneConfig
from sim.svbrdf import MaterialField
from tests.conftest import CONFIGS
from tests.test_fit import directions

NOISE = 0.02
SAMPLES = 16  # per lumitexel: the seed's R is 4 to 8 over structured views and lights
BROAD = {"family": "lafortune", "diffuse": [0.5, 0.32, 0.16], "variation": 0.1,
         "lobes": [{"cxy": [-0.95] * 3, "cz": [0.95] * 3, "n": 12.0}]}
SHARP = {**BROAD, "lobes": [{"cxy": [-1.0] * 3, "cz": [1.0] * 3, "n": 60.0}]}
GREEN = {**BROAD, "diffuse": [0.1, 0.45, 0.15],
         "lobes": [{"cxy": [-0.9] * 3, "cz": [0.9] * 3, "n": 30.0}]}


def _lumitexels(field: MaterialField, positions: np.ndarray, seed: int) -> Lumitexels:
    """SAMPLES samples of the truth at each of ``positions`` (L, 3), relative noise NOISE."""
    rng = np.random.default_rng(seed)
    n, s = len(positions), len(positions) * SAMPLES
    u, v = directions(s, rng), directions(s, rng)
    owner = np.repeat(np.arange(n), SAMPLES)
    cos_i = u[:, 2]
    clean = field.brdf(positions[owner], cos_i, v[:, 2], np.einsum("ij,ij->i", u, v))
    clean *= cos_i[:, None]
    sigma = NOISE * clean + 1e-3
    value = clean + sigma * rng.normal(size=clean.shape)
    return Lumitexels(
        position=positions, normal=np.tile(np.float32([0, 0, 1]), (n, 1)),
        face=np.zeros(n, dtype=np.int32), bary=np.full((n, 3), 1 / 3, dtype=np.float32),
        best_view=np.zeros(n, dtype=np.int16), offsets=np.arange(n + 1) * SAMPLES,
        light_dir=u.astype(np.float32), view_dir=v.astype(np.float32),
        value=value.astype(np.float32), sigma=sigma.astype(np.float32),
        view=np.zeros(s, dtype=np.int16), meta={})


def _clustered(name: str, materials: list[Material], layers: list[Layer], given: int | None,
               triangles: int = 6000) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Truth regions (L,), cluster labels (L,), the clusters' majority materials (C,) and the
    material count found, for lumitexels at the vertices of figurine ``name``."""
    mesh = figurine(name, 0.1, triangles)
    positions = np.asarray(mesh.vertices)
    field = MaterialField.random(materials, positions, 0, layers, np.asarray(mesh.faces))
    lumitexels = _lumitexels(field, positions, 1)
    metric = ErrorMetric()
    subset = choose_subset(lumitexels, 0.5, 4, np.random.default_rng(0))
    m = given or 1
    state, count = count_and_cluster(lumitexels, subset, metric,
                                     ClusterSettings(clusters=2 * m - 1), given, CountRule())
    params = np.stack([f.params for f in state.fits])
    labels, _, _ = assign_all(params, lumitexels, metric)
    truth = field.region(positions)
    table = np.zeros((len(params), len(materials)), dtype=np.int64)
    np.add.at(table, (labels, truth), 1)
    return truth, labels, table.argmax(axis=1), count.found


def _scene_materials(name: str) -> tuple[list[Material], list[Layer]]:
    obj = load_config(CONFIGS / "scene" / f"{name}.toml", SceneConfig).object
    return obj.materials, obj.layers


@pytest.mark.parametrize("name", ["bird", "angels"])
def test_the_figurines_materials_are_recovered_region_by_region(name: str) -> None:
    """The bird's three materials (plumage, GGX stripes, islands differing only in lobe) and
    the angels' five (glaze, GGX gilding cap, hems, lobe-only patches, red islands) in
    2M - 1 clusters: adjusted Rand index >= 0.97 (0.985 and 0.984 measured; 0.94 for both
    with 10 samples a lumitexel, where most islands' samples miss the sharp lobe), every
    material the majority of some cluster."""
    materials, layers = _scene_materials(name)
    truth, labels, mapping, _ = _clustered(name, materials, layers, len(materials))
    assert len(mapping) == 2 * len(materials) - 1
    assert set(mapping) == set(range(len(materials)))
    assert adjusted_rand_index(mapping[labels], truth) >= 0.97


def test_an_island_under_two_percent_of_the_surface_gets_its_own_cluster() -> None:
    """One round island of a green glaze covering 1.5% of the bird (under a broad-lobed
    plumage): with M = 2 given, a cluster holds it, at least 90% of its lumitexels and at
    most 10% strangers (all of it and none measured). With M from the data it is not found:
    a split must explain 3% of the clustering subset better (decision 0020)."""
    layers = [Layer(material=1, pattern="spots", area=0.015, count=1)]
    truth, labels, mapping, _ = _clustered(
        "bird", [Material(**BROAD), Material(**GREEN)], layers, 2)
    island = truth == 1
    ours = mapping[labels] == 1
    assert 0.005 < island.mean() < 0.02
    assert (ours & island).sum() >= 0.9 * island.sum()
    assert (ours & ~island).sum() <= 0.1 * ours.sum()


def test_two_materials_that_differ_only_in_their_lobe_are_told_apart() -> None:
    """The same albedo under a broad (N 12) and a sharp (N 60) lobe, in patches over the
    angels: M = 2 given, adjusted Rand index >= 0.95 (0.984 measured); M from the data finds
    the two."""
    layers = [Layer(material=1, pattern="patches", area=0.4)]
    materials = [Material(**BROAD), Material(**SHARP)]
    truth, labels, mapping, _ = _clustered("angels", materials, layers, 2)
    assert adjusted_rand_index(mapping[labels], truth) >= 0.95
    assert _clustered("angels", materials, layers, None)[3] == 2
