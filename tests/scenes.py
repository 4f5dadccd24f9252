"""Small scenes for simulator tests, built from config dicts."""

from __future__ import annotations

from pathlib import Path

import trimesh

from rig.configfile import validate
from sim.scene import Scene, build_scene
from sim.scene_config import SceneConfig

LAMBERT = {
    "family": "lafortune",
    "diffuse": [0.6, 0.5, 0.4],
    "variation": 0.0,
    "lobes": [{"cxy": [0.0, 0.0, 0.0], "cz": [0.0, 0.0, 0.0], "n": 1.0}],
}


def sphere_file(tmp: Path, radius: float = 0.05, subdivisions: int = 5) -> Path:
    path = tmp / "sphere.ply"
    trimesh.creation.icosphere(subdivisions, radius=radius).export(path)
    return path


def scene(**overrides) -> Scene:
    data = {
        "name": "test",
        "camera": {"width": 320, "height": 240, "fx": 550.0, "fy": 550.0},
        "object": {"materials": [LAMBERT]},
        # Shading against closed forms, pixel by pixel: the lens's PSF (tests/test_sim_optics.py)
        # would mix neighbouring pixels into each.
        "render": {"supersample": 2, "psf": False},
    }
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return build_scene(validate(SceneConfig, data, "test scene"))
