"""The radiometric scale read off the plate's white print, through the simulated lens."""

from __future__ import annotations

import numpy as np

from calibration.radiometry import plate_samples, robust_scale, scale_from_view
from calibration.targets import Target
from reconstruct.camera import rot_z
from rig.configfile import load_config
from rig.rig_config import RigConfig
from sim.render import SceneRenderer
from sim.scene import build_scene
from sim.scene_config import SceneConfig
from tests.conftest import CONFIGS


def test_the_white_print_gives_the_scale_through_the_lens_without_the_inks_blur() -> None:
    """The default scene (1280x960, f/8) at 0 deg under LED 3 at 1 W/sr: its radiance over
    rho / pi cos / d^2 on the white print is 1 exactly. Through the lens's PSF the black print
    blurs into the pixels beside it; half a millimetre from the edges (1-2 px here) read the
    scale 0.3-0.4% low in radiance (2.1% in the demo, after the demosaic); three pixels'
    footprint keeps it at 1 within 1e-5."""
    config = load_config(CONFIGS / "scene" / "default.toml", SceneConfig)
    scene = build_scene(config)
    assert scene.psf_sigma_px.min() > 0.3
    plate = Target.of("plate", load_config(CONFIGS / "rig" / "sim.toml", RigConfig).targets.plate)
    with SceneRenderer(scene) as renderer:
        image = renderer.unit_image(0.0, 2)
    cam_from_object = scene.cam_from_world @ rot_z(0.0)
    cam = scene.camera
    pixels, points = plate_samples(cam_from_object, cam.K, cam.dist, cam.width, cam.height,
                                   plate, config.plate.diameter_m / 2)
    ratio = scale_from_view(image, np.zeros(image.shape[:2]), pixels, points,
                            scene.led_positions[2], config.plate.paper_albedo)
    scale = robust_scale(ratio)
    assert scale.pixels > 1000
    np.testing.assert_allclose(scale.k, 1.0, atol=1e-5)
