"""Ground truth files and the `lumirig sim` commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import rawpy
import trimesh

from rig.exr import read_exr
from sim.truth import material_field, write_truth
from tests.conftest import CONFIGS
from tests.scenes import scene


def test_truth_round_trip(tmp_path: Path) -> None:
    sc = scene(spheres=[{"position_m": [0.08, 0.05]}])
    write_truth(sc, tmp_path, [0.0, 45.0])
    data = json.loads((tmp_path / "truth.json").read_text())
    assert data["format_version"] == 1
    assert np.allclose(data["camera"]["K"], sc.camera.K)
    view = np.array(data["views"][1]["cam_from_object"])
    c, s = np.cos(np.radians(45)), np.sin(np.radians(45))
    rot = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    assert np.allclose(view, sc.cam_from_world @ rot)
    assert np.allclose(data["spheres"][0]["centre_object_m"], [0.08, 0.05, 0.0125])
    assert len(data["leds"]) == 8 and data["leds"][0]["scpi_channel"] == 1
    mesh = trimesh.load(tmp_path / "object.ply", process=False)
    assert np.allclose(mesh.vertices, sc.object_mesh.vertices)
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, size=(500, 3))
    field = material_field(data)
    cos = (np.full(500, 0.7), np.full(500, 0.6), np.full(500, 0.1))
    assert np.array_equal(field.brdf(points, *cos), sc.field.brdf(points, *cos))
    npz = np.load(tmp_path / "materials_at_vertices.npz")
    assert np.array_equal(npz["region"], sc.field.region(sc.object_mesh.vertices))


def test_two_materials_with_variation_cover_the_object() -> None:
    sc = scene(object={"materials": [
        {"family": "lafortune", "diffuse": [0.5, 0.2, 0.1], "variation": 0.2,
         "lobes": [{"cxy": [-1, -1, -1], "cz": [1, 1, 1], "n": 20.0}]},
        {"family": "ggx", "diffuse": [0.1, 0.2, 0.5], "roughness": 0.2, "variation": 0.2},
    ]})
    v = sc.object_mesh.vertices
    region = sc.field.region(v)
    assert 0.15 < region.mean() < 0.85, "both materials must own a real part of the surface"
    rho = sc.field.params(0, v[region == 0]).rho_d
    assert rho[:, 0].std() > 0.01, "parameters must vary within a region"


def test_sim_render_and_truth_commands(cli, tmp_path: Path) -> None:
    scene_file = CONFIGS / "scene" / "mismatch.toml"
    code, out, err = cli("sim", "render", str(scene_file), "--angle", "10", "--led", "2",
                         "--exposure", "0.01", "--out", str(tmp_path / "a.dng"),
                         "--radiance", str(tmp_path / "a.exr"), "--no-noise")
    assert code == 0, err
    raw = rawpy.imread(str(tmp_path / "a.dng"))
    assert raw.raw_image_visible.shape == (480, 640)
    channels, meta = read_exr(tmp_path / "a.exr")
    assert channels["RGB"].shape == (480, 640, 3)
    assert meta["led"] == 2 and meta["units"] == "W/(sr m^2)"
    assert meta["scene"]["name"] == "ggx-mismatch"
    code, out, err = cli("sim", "truth", str(scene_file), "--out", str(tmp_path / "truth"),
                         "--angles", "0,90")
    assert code == 0, err
    assert "2 views" in out


def test_sim_render_bad_input(cli, tmp_path: Path) -> None:
    scene_file = CONFIGS / "scene" / "default.toml"
    code, _, err = cli("sim", "render", str(scene_file), "--led", "9", "--out",
                       str(tmp_path / "a.dng"))
    assert code == 2 and "--led: expected 1..8" in err
    code, _, err = cli("sim", "render", str(CONFIGS / "rig" / "sim.toml"), "--out",
                       str(tmp_path / "a.dng"))
    assert code == 2 and "expected a 'scene' config" in err
    assert not (tmp_path / "a.dng").exists()
