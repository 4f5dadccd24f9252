"""Simulated rig configs for device tests, with ports under a temporary folder."""

from __future__ import annotations

from pathlib import Path

from rig.configfile import load_config
from rig.rig_config import RigConfig
from tests.conftest import CONFIGS

TEMPLATE = """\
kind = "rig"
name = "test rig"

[turntable]
port = "{tmp}/turntable"
timeout_s = 0.3
connect_timeout_s = 1.0
settle_s = 0.0
reconnect_delay_s = 0.05
feed_deg_min = 7200.0

[turntable.firmware]
"$22" = 1
"$24" = 600.0
"$25" = 1800.0
"$27" = 6.0
"$100" = 40.0
"$110" = 7200.0
"$120" = 720.0
"$130" = 360.0

[light]
port = "{tmp}/light"
identity = "LED8-SIM"
timeout_s = 0.3
connect_timeout_s = 1.0
settle_s = 0.0
reconnect_delay_s = 0.05
channels = [{channels}]

[camera]
backend = "simulated"

[simulation]
scene = "{scene}"
time_scale = {time_scale}
seed = {seed}
homing_build = "x-only"
"""


SMALL_SCENE = """\
kind = "scene"
name = "small"
seed = 0

[camera]
width = 320
height = 240
fx = 550.0
fy = 550.0

[[spheres]]
position_m = [0.09, 0.09]

[object]
height_m = 0.1
subdivisions = 3

[[object.materials]]
family = "lafortune"
diffuse = [0.5, 0.3, 0.2]
lobes = [{ cxy = [-0.9, -0.9, -0.9], cz = [0.9, 0.9, 0.9], n = 25.0 }]

[render]
supersample = 1
shadow_map_px = 512

[board]
squares_x = 7
squares_y = 5
square_m = 0.03
marker_m = 0.021
poses = 4
"""


CALIBRATION_SCENE = """\
kind = "scene"
name = "calibration test"
seed = 0

[camera]
width = 640
height = 480
fx = 1000.0
fy = 1000.0
elevation_deg = 45.0

[plate.pattern]
square_m = 0.04
marker_m = 0.03

[[spheres]]
position_m = [0.09, 0.09]

[[spheres]]
position_m = [-0.09, -0.09]

[board]
squares_x = 7
squares_y = 5
square_m = 0.03
marker_m = 0.022
poses = 8

[object]
height_m = 0.06
subdivisions = 3

[[object.materials]]
family = "lafortune"
diffuse = [0.5, 0.3, 0.2]
lobes = [{ cxy = [-0.9, -0.9, -0.9], cz = [0.9, 0.9, 0.9], n = 25.0 }]

[render]
supersample = 2
shadow_map_px = 512
"""

CALIBRATION_TARGETS = """
[targets.plate]
squares_x = 8
squares_y = 8
square_m = 0.04
marker_m = 0.03
paper_albedo = 0.8

[targets.board]
squares_x = 7
squares_y = 5
square_m = 0.03
marker_m = 0.022
first_id = 100

[targets.spheres]
radius_m = 0.0125
count = 2
"""


# The spheres' shots of a calibration capture (a low current, short shutters), and a
# calibration config for the 640x480 scene (fewer board corners per view suffice).
CALIBRATION_SPHERES = "[spheres]\ncurrent_a = 0.02\nexposures_s = [0.000125, 0.002]\n"
CALIBRATION_CONFIG = """kind = "calibration"
name = "test"
[detection]
min_board_corners = 8
"""


def calibration_session(tmp: Path, seed: int = 0) -> tuple[Path, Path]:
    """The rig (the 640x480 calibration scene with its targets) and plan (8 board poses, then
    4 angles x 3 LEDs x 2 exposures of the spheres, at a low current, and of the object) of a
    calibration capture, written into ``tmp``, with ``calibration.toml``
    (``CALIBRATION_CONFIG``) beside them; ``seed`` the simulator's noise. Returns (rig,
    plan)."""
    rig = sim_rig_file(tmp, time_scale=100.0, scene=calibration_scene_file(tmp),
                       targets=CALIBRATION_TARGETS, seed=seed)
    plan = plan_file(tmp, angles=4, channels=(1, 5, 7), exposures=(0.004, 0.016),
                     parts=("intrinsics", "lights", "object"), board_poses=8,
                     extra=CALIBRATION_SPHERES)
    (tmp / "calibration.toml").write_text(CALIBRATION_CONFIG)
    return rig, plan


def calibration_scene_file(tmp: Path) -> Path:
    """A 640x480 scene whose plate (40 mm squares, seen from 45 deg) and board are found
    at that resolution; its rig needs ``CALIBRATION_TARGETS``."""
    path = tmp / "calibration_scene.toml"
    path.write_text(CALIBRATION_SCENE)
    return path


def small_scene_file(tmp: Path) -> Path:
    """A 320x240 scene with one sample per pixel, for fast capture tests."""
    path = tmp / "scene.toml"
    path.write_text(SMALL_SCENE)
    return path


def sim_rig_file(tmp: Path, time_scale: float = 50.0, scene: Path | None = None,
                 targets: str = "", seed: int = 0) -> Path:
    """Write a simulated rig config into ``tmp`` and return its path (``targets``: TOML
    tables appended to it; ``seed``: the simulator's noise)."""
    channels = ", ".join(f'{{ index = {i}, name = "led{i}", max_current_a = 1.0 }}'
                         for i in range(1, 9))
    path = tmp / "rig.toml"
    path.write_text(TEMPLATE.format(tmp=tmp, channels=channels, time_scale=time_scale,
                                    scene=scene or CONFIGS / "scene" / "default.toml",
                                    seed=seed) + targets)
    return path


def sim_rig(tmp: Path, time_scale: float = 50.0, scene: Path | None = None) -> RigConfig:
    """A simulated rig config with its ports in ``tmp``."""
    return load_config(sim_rig_file(tmp, time_scale, scene), RigConfig)


def plan_file(tmp: Path, angles: int = 2, channels: tuple[int, ...] = (1, 4),
              exposures: tuple[float, ...] = (0.004, 0.016), current: float = 0.5,
              parts: tuple[str, ...] = ("object",), board_poses: int = 3,
              extra: str = "") -> Path:
    """Write a capture plan into ``tmp`` and return its path."""
    path = tmp / "plan.toml"
    intrinsics = (f"[intrinsics]\nposes = {board_poses}\nexposure_s = 0.02\n"
                  "light_channels = [2, 4, 6]\ncurrent_a = 0.5\n")
    path.write_text(
        'kind = "plan"\nname = "test"\n'
        f"parts = {list(parts)}\n".replace("'", '"')
        + f"[turntable]\ncount = {angles}\n"
        + f"[lights]\nchannels = {list(channels)}\ncurrent_a = {current}\n"
        + f"[bracket]\nexposures_s = {list(exposures)}\n"
        + (intrinsics if "intrinsics" in parts else "")
        + extra
    )
    return path
