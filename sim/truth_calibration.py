"""A ``calibration.json`` made of the simulator's truth, for tests that isolate a later
stage from calibration error (and for the evaluation's "truth poses" runs).

It has the keys reconstruction reads (camera, turntable, views, lights, spheres, radiometry)
in the format of ``docs/formats.md``; the uncertainties are zero. Never used by the pipeline.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rig.exr import read_exr_meta
from sim.calibration_errors import true_scale

CALIBRATION_FORMAT = 1  # calibration.result.FORMAT_VERSION (sim may not import calibration)


def truth_calibration(truth: dict[str, Any], capture_dir: Path,
                      part: str = "object") -> dict[str, Any]:
    """The calibration document of the simulator's ``truth`` for ``part``'s HDR views
    (their metadata give each light's channels, current and ISO)."""
    cam = truth["camera"]
    lights: dict[int, dict[str, Any]] = {}
    radiometry: dict[int, dict[str, Any]] = {}
    angles: dict[int, float] = {}
    for path in sorted((Path(capture_dir) / "hdr" / part).glob("a*_l*.exr")):
        meta = read_exr_meta(path)
        index = int(meta["view"]["light_index"])
        angles[int(meta["view"]["angle_index"])] = float(meta["angle_deg"])
        currents = {int(c): float(a) for c, a in meta["led_current_a"].items()}
        channel = min(currents)
        lights[index] = {"index": index, "scpi_channels": sorted(currents),
                         "position_world_m": truth["leds"][channel - 1]["position_world_m"],
                         "std_m": [0.0, 0.0, 0.0], "observations": 0}
        k = sum(true_scale(truth, c, a, meta["camera"]["iso"]) for c, a in currents.items())
        radiometry[index] = {"index": index, "scpi_channels": sorted(currents),
                             "current_a": meta["led_current_a"], "iso": meta["camera"]["iso"],
                             "k_dn_per_s": np.asarray(k).tolist(), "k_std": [0.0] * 3}
    cam_from_world = np.asarray(cam["cam_from_world"])
    views = []
    for index, angle in sorted(angles.items()):
        c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        rot = np.eye(4)
        rot[:2, :2] = [[c, -s], [s, c]]
        views.append({"name": f"{part}/a{index:03d}", "part": part, "angle_index": index,
                      "angle_deg": angle, "cam_from_object": (cam_from_world @ rot).tolist()})
    spheres = truth["spheres"]
    return {
        "format_version": CALIBRATION_FORMAT,
        "source": "simulator truth",
        "camera": {"width": cam["width"], "height": cam["height"], "K": cam["K"],
                   "distortion": {"model": "k1k2p1p2k3",
                                  "coefficients": cam["distortion_k1_k2_p1_p2_k3"]}},
        "turntable": {"cam_from_axis": cam["cam_from_world"]},
        "views": views,
        "lights": [lights[i] for i in sorted(lights)],
        "spheres": {"centres_object_m": [s["centre_object_m"] for s in spheres],
                    "radius_m": spheres[0]["radius_m"] if spheres else 0.0},
        "radiometry": {"units": "as calibration", "reference": "simulator truth",
                       "lights": [radiometry[i] for i in sorted(radiometry)]},
    }
