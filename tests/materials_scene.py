"""A 640x480 capture of an object with three Lafortune materials, for reconstruction tests."""

from __future__ import annotations

import json
from pathlib import Path

import trimesh

from calibration.result import write
from rig.cli.main import main
from sim.procedural_mesh import procedural_object
from sim.truth_calibration import truth_calibration
from tests.conftest import CONFIGS
from tests.rigs import plan_file, sim_rig_file

THREE_MATERIALS = """\
kind = "scene"
name = "three materials"
seed = 3

[camera]
width = 640
height = 480
fx = 1100.0
fy = 1100.0
distance_m = 0.55
elevation_deg = 30.0

[[spheres]]
position_m = [0.09, 0.09]

[[spheres]]
position_m = [-0.09, -0.09]

[object]
mesh = "{mesh}"
height_m = 0.11

[[object.materials]]
family = "lafortune"
diffuse = [0.55, 0.25, 0.12]
variation = 0.1
lobes = [{ cxy = [-0.95, -0.95, -0.95], cz = [0.95, 0.95, 0.95], n = 20.0 }]

[[object.materials]]
family = "lafortune"
diffuse = [0.1, 0.3, 0.55]
variation = 0.1
lobes = [{ cxy = [-1.0, -1.0, -1.0], cz = [1.0, 1.0, 1.0], n = 60.0 }]

[[object.materials]]
family = "lafortune"
diffuse = [0.4, 0.42, 0.38]
variation = 0.1
lobes = [{ cxy = [-0.9, -0.9, -0.9], cz = [0.9, 0.9, 0.9], n = 8.0 }]

[render]
supersample = 2
shadow_map_px = 1024
"""


def two_bodies(path: Path) -> Path:
    """The procedural gourd with a ball resting beside it: the ball hides the gourd's lower
    part from the camera at some turntable angles and shadows it under low LEDs (6400
    triangles)."""
    gourd = procedural_object(0.11, 4)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.025)
    ball.apply_translation([0.075, 0.0, 0.025])
    trimesh.util.concatenate([gourd, ball]).export(path)
    return path


GGX_MATERIALS = """\
[[object.materials]]
family = "ggx"
diffuse = [0.55, 0.25, 0.12]
specular = [0.05, 0.05, 0.05]
roughness = 0.3
variation = 0.1

[[object.materials]]
family = "ggx"
diffuse = [0.1, 0.3, 0.55]
specular = [0.04, 0.04, 0.04]
roughness = 0.15
variation = 0.1

[[object.materials]]
family = "ggx"
diffuse = [0.4, 0.42, 0.38]
specular = [0.03, 0.03, 0.03]
roughness = 0.5
variation = 0.1
"""


def three_ggx_materials() -> str:
    """The three-material scene with GGX materials of like colours and gloss: a model the
    reconstruction (Lafortune) does not have."""
    return with_materials(GGX_MATERIALS)


def materials_of(scene_file: Path) -> str:
    """The ``[[object.materials]]`` tables of a scene config, as TOML text."""
    lines = scene_file.read_text().splitlines()
    start = lines.index("[[object.materials]]")
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("[")
                and lines[i] != "[[object.materials]]"), len(lines))
    return "\n".join(lines[start:end]) + "\n"


TWO_LAFORTUNE = materials_of(CONFIGS / "scene" / "default.toml")
TWO_GGX = materials_of(CONFIGS / "scene" / "mismatch.toml")


def with_materials(text: str) -> str:
    """The three-material scene with its materials replaced by ``text`` (TOML tables)."""
    start = THREE_MATERIALS.index("[[object.materials]]")
    end = THREE_MATERIALS.index("[render]")
    return THREE_MATERIALS[:start] + text + "\n" + THREE_MATERIALS[end:]


def capture_three_materials(tmp: Path, angles: int = 6,
                            channels: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8),
                            scene_text: str = THREE_MATERIALS) -> Path:
    """Capture and merge the object part of the three-material scene (or ``scene_text``, with
    ``{mesh}`` for the mesh's path); write a calibration made of the truth beside it
    (``calibration/calibration.json``). Returns the capture."""
    scene = tmp / "three_materials.toml"
    scene.write_text(scene_text.replace("{mesh}", str(two_bodies(tmp / "bodies.ply"))))
    rig = sim_rig_file(tmp, time_scale=200.0, scene=scene)
    plan = plan_file(tmp, angles=angles, channels=channels, exposures=(0.004, 0.032))
    out = tmp / "capture"
    assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
    assert main(["hdr", str(out)]) == 0
    truth = json.loads((out / "truth" / "truth.json").read_text())
    (out / "calibration").mkdir(exist_ok=True)
    write(out / "calibration" / "calibration.json", truth_calibration(truth, out))
    return out
