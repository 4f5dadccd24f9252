"""The seed's figurines: closed smooth surfaces that shadow themselves, with painted regions
of the asked shares."""

from __future__ import annotations

import numpy as np
import pytest

from rig.configfile import load_config, validate
from rig.errors import ConfigError
from sim.figurine import SEED_TRIANGLES, figurine, figurine_field
from sim.scene import build_scene
from sim.scene_config import FIGURINES, SceneConfig
from sim.svbrdf import MaterialField, vertex_areas
from tests.conftest import CONFIGS

HEIGHT = 0.1


@pytest.mark.parametrize("name", FIGURINES)
def test_a_figurine_is_one_closed_concave_body_on_its_surface(name: str) -> None:
    """Watertight, one piece, standing on z = 0 about ``HEIGHT`` tall; every vertex on
    ``F = 0`` to 1e-6 of the height with the direction of the gradient of ``F`` (outwards)
    as its normal;
    a tessellation four times as fine lies on the same surface; the body is far from convex
    (grooves, wings, a beak or a face: what shadows itself)."""
    mesh = figurine(name, HEIGHT, 4000)
    assert abs(len(mesh.faces) / 4000 - 1) <= 0.04
    assert mesh.is_watertight and mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.bounds[0, 2] >= -1e-12 and mesh.bounds[0, 2] < 1e-4 * HEIGHT
    assert 0.85 * HEIGHT < mesh.bounds[1, 2] <= 1.05 * HEIGHT
    f = figurine_field(name, HEIGHT)
    fine = figurine(name, HEIGHT, 16000)
    for m in (mesh, fine):
        assert np.abs(f(m.vertices)).max() < 1e-6 * HEIGHT
    eps = 1e-6 * HEIGHT
    n = np.asarray(mesh.vertex_normals)
    p = np.asarray(mesh.vertices)
    grad = np.stack([(f(p + eps * e) - f(p - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1)
    cos = np.einsum("ij,ij->i", n, grad) / np.linalg.norm(grad, axis=1)
    on_plate = p[:, 2] < 1e-6 * HEIGHT  # the flat cut's rim, where F has a crease
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    assert np.degrees(np.arccos(np.clip(cos[~on_plate], -1, 1))).max() < 1e-3
    assert mesh.volume < 0.75 * mesh.convex_hull.volume


def test_the_seed_counts_and_sizes_fit_the_rig() -> None:
    """At the seed's triangle counts each figurine is within 4% of them and fits well inside
    the default plate's chrome spheres (0.127 m from the axis) at its scene's height."""
    for name in FIGURINES:
        scene = build_scene(load_config(CONFIGS / "scene" / f"{name}.toml", SceneConfig))
        mesh = scene.object_mesh
        assert abs(len(mesh.faces) / SEED_TRIANGLES[name] - 1) <= 0.04
        reach = np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]).max()
        assert reach < 0.127 - 0.0125 - 0.02


def _shares(field: MaterialField, mesh) -> np.ndarray:
    v = np.asarray(mesh.vertices)
    w = vertex_areas(v, np.asarray(mesh.faces))
    region = field.region(v)
    return np.array([w[region == m].sum() for m in range(len(field.materials))]) / w.sum()


def test_layers_paint_the_asked_shares_and_survive_the_truth_file() -> None:
    """Each layer covers its asked share of the area where no later layer paints over it:
    the last layer's share is its own to 1%, every material holds some of the surface, the
    spots are islands (each spot's material lies within its radius of its centre) and the
    field read back from its JSON paints every vertex alike."""
    for name in FIGURINES:
        scene = build_scene(load_config(CONFIGS / "scene" / f"{name}.toml", SceneConfig))
        layers = scene.config.object.layers
        shares = _shares(scene.field, scene.object_mesh)
        assert abs(shares[layers[-1].material] - layers[-1].area) < 0.01
        assert (shares > 0.02).all()
        v = np.asarray(scene.object_mesh.vertices)
        back = MaterialField.from_json(scene.field.to_json())
        assert (back.region(v) == scene.field.region(v)).all()
        for layer in scene.field.layers:
            if layer.pattern == "spots":
                painted = v[scene.field.region(v) == layer.material]
                gap = np.linalg.norm(painted[:, None] - layer.centres[None], axis=2).min(axis=1)
                assert gap.max() <= -layer.threshold + 1e-12
                assert len(layer.centres) == next(
                    x.count for x in layers if x.material == layer.material)


def test_a_scene_with_a_material_in_no_layer_or_a_layer_of_none_is_refused(tmp_path) -> None:
    data = load_config(CONFIGS / "scene" / "bird.toml", SceneConfig).model_dump(mode="json")
    data["object"]["layers"] = data["object"]["layers"][:1]
    with pytest.raises(ConfigError, match=r"materials \[2\] are in no layer"):
        validate(SceneConfig, data, "bird.toml")
    data["object"]["layers"][0]["material"] = 3
    with pytest.raises(ConfigError, match=r"layers\[0\]\.material is 3"):
        validate(SceneConfig, data, "bird.toml")


def test_figurine_normals_are_the_meshes_vertex_normals() -> None:
    from sim.figurine import figurine_normals

    mesh = figurine("bird", HEIGHT, 4000)
    n = figurine_normals("bird", HEIGHT, np.asarray(mesh.vertices))
    cos = np.einsum("ij,ij->i", n, np.asarray(mesh.vertex_normals))
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.1
