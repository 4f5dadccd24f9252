"""One simulated exposure: radiance of the world at that moment, sensor, DNG file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.dng import write_dng
from sim.radiance_sum import RadianceSum
from sim.render import SceneRenderer
from sim.sensor import SensorModel

CAMERA_MODEL = "lumirig simulated camera"


@dataclass(frozen=True)
class Shot:
    """What a simulated capture produced: the raw file, the exposure actually used (s), the
    noise-free radiance in W/(sr m^2) (``radiance.image()`` gives it as (H, W, 3)) and the
    raw mosaic (H, W) in DN."""

    path: Path
    exposure_s: float
    radiance: RadianceSum
    mosaic: np.ndarray


def take_shot(
    renderer: SceneRenderer, angle_deg: float, currents: dict[int, float], exposure_s: float,
    iso: int, rng: np.random.Generator | None, out: Path, board_pose: int | None = None,
) -> Shot:
    """Render the scene at ``angle_deg`` lit by LEDs ``{index (0-based): current A}`` (with
    the board in pose ``board_pose``), expose for (about) ``exposure_s`` and write a DNG to
    ``out`` whose ExposureTime is the nominal ``exposure_s``, as a camera writes it; ``rng``
    None: noise-free."""
    sensor = SensorModel(renderer.scene.config.sensor)
    radiance = renderer.radiance_sum(angle_deg, currents, board_pose)
    actual = sensor.actual_exposure(exposure_s, rng)
    mosaic = sensor.expose(radiance, actual, iso, rng)
    write_dng(out, mosaic, black_level=sensor.config.black_level, white_level=sensor.white_level,
              exposure_s=exposure_s, iso=iso, camera_model=CAMERA_MODEL)
    return Shot(Path(out), actual, radiance, mosaic)
