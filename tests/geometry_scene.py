"""A 640x480 capture of the gourd with its empty part, for the geometry tests."""

from __future__ import annotations

import json
from pathlib import Path

from calibration.result import write
from rig.cli.main import main
from sim.truth_calibration import truth_calibration
from tests.rigs import plan_file, sim_rig_file

GOURD = """\
kind = "scene"
name = "gourd"
seed = 1

[camera]
width = 640
height = 480
fx = 1100.0
fy = 1100.0
distortion = [-0.05, 0.02, 0.0005, -0.0003, 0.0]
distance_m = 0.55
elevation_deg = 30.0

[[spheres]]
position_m = [0.09, 0.09]

[[spheres]]
position_m = [-0.09, -0.09]

[object]
height_m = 0.1
subdivisions = 4

[[object.materials]]
family = "lafortune"
diffuse = [0.55, 0.25, 0.12]
variation = 0.1
lobes = [{ cxy = [-0.9, -0.9, -0.9], cz = [0.9, 0.9, 0.9], n = 25.0 }]

[[object.materials]]
family = "lafortune"
diffuse = [0.05, 0.06, 0.08]
variation = 0.1
lobes = [{ cxy = [-1.0, -1.0, -1.0], cz = [1.0, 1.0, 1.0], n = 60.0 }]

[render]
supersample = 2
"""


def capture_gourd(tmp: Path, angles: int = 6) -> Path:
    """Capture the empty plate and the gourd (one material nearly black) at ``angles``
    angles under three LEDs, merge HDR and write a calibration made of the truth. Returns
    the capture."""
    scene = tmp / "gourd.toml"
    scene.write_text(GOURD)
    rig = sim_rig_file(tmp, time_scale=200.0, scene=scene)
    plan = plan_file(tmp, angles=angles, channels=(1, 4, 7), exposures=(0.004, 0.032),
                     parts=("empty", "object"))
    out = tmp / "capture"
    assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
    assert main(["hdr", str(out)]) == 0
    truth = json.loads((out / "truth" / "truth.json").read_text())
    (out / "calibration").mkdir(exist_ok=True)
    write(out / "calibration" / "calibration.json", truth_calibration(truth, out))
    return out
