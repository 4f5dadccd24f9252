"""The object's true silhouettes: the share of each pixel that sees the object, for judging
masks (tests and the evaluation only)."""

from __future__ import annotations

import numpy as np

from reconstruct.gbuffer import SampleRays
from sim.render import SceneRenderer
from sim.scene import Scene, Surface


def object_coverage(scene: Scene, angle_deg: float, supersample: int = 4) -> np.ndarray:
    """The fraction (H, W) float32 of each pixel's ``supersample``**2 sub-pixel rays that see
    the object (not hidden by a sphere or the plate) with the plate at ``angle_deg``."""
    cam = scene.camera
    renderer = SceneRenderer(scene)
    renderer.rays = SampleRays.build(cam, supersample)
    gb = renderer.gbuffer(angle_deg)
    hit = scene.labels[gb.face] == Surface.OBJECT
    counts = np.bincount(renderer.rays.pixel[gb.index[hit]], minlength=cam.width * cam.height)
    return (counts / supersample**2).reshape(cam.height, cam.width).astype(np.float32)
