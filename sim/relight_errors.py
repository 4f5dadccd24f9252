"""Held-out relighting against the simulator's noise-free radiance (evaluation only).

For every held-out sample (a lumitexel seen in an HDR image the fit never used), the
simulator renders that image's noise-free radiance and it is read at the sample's pixel
footprint exactly as resampling reads the HDR image (bilinear), then turned into
f_r cos(theta_i) with the true LED position and intensity. Two RMS figures follow: the
reconstruction's prediction against it, and the measured HDR sample against it, which is
what sensor noise (and the merge) alone leave: the noise floor.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from reconstruct.camera import rot_z, transform
from reconstruct.lumitexels import Lumitexels
from rig.configfile import validate
from rig.exr import read_exr_meta
from sim.render import SceneRenderer
from sim.scene import build_scene
from sim.scene_config import SceneConfig


def noise_free_samples(capture_dir: Path, heldout: Lumitexels) -> np.ndarray:
    """Noise-free f_r cos(theta_i) (S, 3) in 1/sr at every sample of ``heldout``."""
    capture_dir = Path(capture_dir)
    truth = json.loads((capture_dir / "truth" / "truth.json").read_text())
    scene = build_scene(validate(SceneConfig, truth["scene"], "truth.json: scene"))
    names = heldout.meta["hdr_views"]
    owner = heldout.sample_owner()
    out = np.full((heldout.n_samples, 3), np.nan)
    with SceneRenderer(scene) as renderer:
        for image in np.unique(heldout.view):
            meta = read_exr_meta(capture_dir / "hdr" / "object" / names[image])
            currents = {int(c) - 1: float(a) for c, a in meta["led_current_a"].items()}
            radiance = renderer.radiance(float(meta["angle_deg"]), currents)
            rows = np.nonzero(heldout.view == image)[0]
            world = transform(rot_z(np.radians(float(meta["angle_deg"]))),
                              heldout.position[owner[rows]])
            uv = scene.camera.project(transform(scene.cam_from_world, world))
            x0, y0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
            fx, fy = uv[:, 0] - x0, uv[:, 1] - y0
            value = ((1 - fx) * (1 - fy))[:, None] * radiance[y0, x0] \
                + (fx * (1 - fy))[:, None] * radiance[y0, x0 + 1] \
                + ((1 - fx) * fy)[:, None] * radiance[y0 + 1, x0] \
                + (fx * fy)[:, None] * radiance[y0 + 1, x0 + 1]
            # The image is linear in the LEDs: f cos = L d^2 / I holds for one LED lit.
            (led, current), = currents.items()
            d2 = ((scene.led_positions[led] - world) ** 2).sum(axis=1)
            out[rows] = value * (d2 / scene.led_intensity(current))[:, None]
    return out


def relight_errors(capture_dir: Path, heldout: Lumitexels, predicted: np.ndarray,
                   known: np.ndarray) -> dict[str, Any]:
    """RMS (1/sr) of the prediction (n, 3) at the samples ``known`` (S,) and of the measured
    samples, both against the noise-free radiance; their ratio."""
    truth = noise_free_samples(capture_dir, heldout)[known]
    measured = heldout.value[known].astype(np.float64)
    ok = np.isfinite(truth).all(axis=1)
    rms_pred = float(np.sqrt(((predicted[ok] - truth[ok]) ** 2).mean()))
    floor = float(np.sqrt(((measured[ok] - truth[ok]) ** 2).mean()))
    return {"heldout_vs_noise_free_rms": rms_pred, "noise_floor_rms": floor,
            "ratio_to_floor": rms_pred / floor if floor > 0 else None,
            "samples": int(ok.sum())}
