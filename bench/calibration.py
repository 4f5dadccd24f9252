"""Calibration stages on a 36-view turntable capture, timed and against truth, at the full
(2048x1536) and the quick (1280x960, the default scene's camera and the quick demo's)
resolutions.

Renders (noise-free radiance plus 0.5% Gaussian noise, no capture engine: this measures the
stages, not the rig) 12 board poses and 36 turntable angles of the default scene, each
angle lit by LEDs 1, 3, 5, 7 summed, and 12 of the angles per LED for the highlights.
Times per stage, each against a named baseline in the same run:
- detection per view: ours (tuned aruco, ChArUco interpolation, float refinement, saddle
  check) against OpenCV's CharucoDetector with default parameters on the same 8-bit image;
- the turntable bundle adjustment (camera refined jointly with the board views, covariance)
  against independent per-view solvePnP with the camera fixed;
and the accuracy of the result against the simulator's truth; the light calibration twice,
on highlights through the lens's PSF and on the same highlights with pixel-area integration
alone (render.psf off).

Run: .venv/bin/python bench/calibration.py [--scale quick|full|both]  (both: about 20 min)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# This file's own name would shadow the calibration package when run as a script.
sys.path[0] = str(Path(__file__).resolve().parents[1])

import cv2
import numpy as np

from calibration.calibrate import pose_priors
from calibration.config import Detection
from calibration.detect import detect_board, detect_tags
from calibration.highlights import find_highlights
from calibration.images import from_linear
from calibration.intrinsics import ViewPoints, calibrate_intrinsics
from calibration.lights import HighlightObservation, calibrate_lights
from calibration.targets import Target
from calibration.turntable import PlateView, adjust
from reconstruct.camera import rot_z
from rig.configfile import load_config
from rig.rig_config import RigConfig
from sim.render import SceneRenderer
from sim.scene import build_scene
from sim.scene_config import SceneConfig

ROOT = Path(__file__).resolve().parents[1]
SCALES = {"full": (2048, 1536, 3520.0), "quick": (1280, 960, 2200.0)}
ANGLES = 36
LEDS = (0, 2, 4, 6)


def noisy(radiance: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    scale = np.percentile(radiance, 99)
    return radiance + rng.normal(0, 0.005 * scale, radiance.shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", choices=("quick", "full", "both"), default="both")
    scales = ("quick", "full") if (a := parser.parse_args().scale) == "both" else (a,)
    for scale in scales:
        print(f"== {scale} scale: {SCALES[scale][0]}x{SCALES[scale][1]}")
        run(*SCALES[scale])


def run(width: int, height: int, focal: float) -> None:
    """Render, calibrate and print one resolution's figures."""
    cfg = load_config(ROOT / "configs/scene/default.toml", SceneConfig)
    cfg = cfg.model_copy(update={
        "camera": cfg.camera.model_copy(update={"width": width, "height": height, "fx": focal,
                                                "fy": focal}),
        "board": cfg.board.model_copy(update={"poses": 12})})
    scene = build_scene(cfg)
    rig = load_config(ROOT / "configs/rig/sim.toml", RigConfig)
    plate, board = Target.of("plate", rig.targets.plate), Target.of("board", rig.targets.board)
    det = Detection()
    rng = np.random.default_rng(0)
    t0 = time.monotonic()
    board_images, plate_images, highlight_images = [], [], []
    with SceneRenderer(scene) as renderer:
        for pose in range(12):
            board_images.append(from_linear(noisy(renderer.radiance(0.0, {1: 0.5, 3: 0.5},
                                                                    pose), rng)))
        for k in range(ANGLES):
            angle = 360.0 * k / ANGLES
            units = {led: renderer.unit_image(angle, led) for led in LEDS}
            total = sum(units.values())
            plate_images.append((angle, from_linear(noisy(total, rng))))
            if k % 3 == 0:
                highlight_images += [(angle, led, img) for led, img in units.items()]
    render_s = time.monotonic() - t0
    print(f"rendered 12 board + {ANGLES} turntable views at {width}x{height} in {render_s:.0f} s")

    t0 = time.monotonic()
    boards = [detect_board(img, detect_tags(img, det), board, det) for img in board_images]
    plates = [detect_board(img, detect_tags(img, det), plate, det) for _, img in plate_images]
    ours_s = (time.monotonic() - t0) / (len(boards) + len(plates))
    t0 = time.monotonic()
    cv_plate = cv2.aruco.CharucoDetector(plate.board())
    baseline = [cv_plate.detectBoard(img.gray8) for _, img in plate_images]
    base_s = (time.monotonic() - t0) / len(plate_images)
    base_corners = np.mean([0 if b[1] is None else len(b[1]) for b in baseline])
    print(f"detection: {ours_s * 1000:.0f} ms per view, {np.mean([len(p.ids) for p in plates]):.0f}"
          f" plate corners (baseline OpenCV CharucoDetector defaults: {base_s * 1000:.0f} ms, "
          f"{base_corners:.0f} corners; ratio {ours_s / base_s:.2f}x)")

    t0 = time.monotonic()
    views = [ViewPoints(f"b{k}", board.corners[b.ids], b.uv) for k, b in enumerate(boards)]
    intr = calibrate_intrinsics(views, width, height)
    intr_s = time.monotonic() - t0
    plate_views = [PlateView(f"a{k}", angle, plate.corners[p.ids], p.uv)
                   for k, ((angle, _), p) in enumerate(zip(plate_images, plates, strict=True))]
    t0 = time.monotonic()
    sol = adjust(plate_views, intr.K, intr.dist, 0.05, intr.board_views, refine_intrinsics=True)
    ba_s = time.monotonic() - t0
    t0 = time.monotonic()
    for v in plate_views:
        cv2.solvePnP(v.obj, v.uv, intr.K, intr.dist)
    pnp_s = time.monotonic() - t0
    print(f"intrinsics: {intr_s:.2f} s; turntable adjustment: {ba_s:.2f} s (baseline per-view "
          f"solvePnP: {pnp_s:.3f} s; ratio {ba_s / pnp_s:.0f}x for a joint fit with covariance)")

    K_true = scene.camera.K
    fx, fy, cx, cy = sol.intrinsics[:4]
    rot, centre = [], []
    for k, T in enumerate(sol.cam_from_object):
        Tt = scene.cam_from_world @ rot_z(np.radians(plate_images[k][0]))
        rot.append(np.degrees(np.linalg.norm(cv2.Rodrigues(T[:3, :3] @ Tt[:3, :3].T)[0])))
        centre.append(1000 * np.linalg.norm(T[:3, :3].T @ T[:3, 3] - Tt[:3, :3].T @ Tt[:3, 3]))
    axis_true = scene.cam_from_world[:3, 2]
    axis_err = np.degrees(np.arccos(np.clip(axis_true @ sol.axis_direction_cam, -1, 1)))
    focal = max(abs(fx / K_true[0, 0] - 1), abs(fy / K_true[1, 1] - 1)) * 100
    principal = np.hypot(cx - K_true[0, 2], cy - K_true[1, 2])
    print(f"accuracy: board RMS {sol.board_rms_px:.3f} px (board-only fit {intr.rms_px:.3f} px), "
          f"focal {focal:.3f}%, principal point {principal:.2f} px, rotation <= "
          f"{max(rot):.4f} deg, centre <= {max(centre):.3f} mm, axis {axis_err:.4f} deg")

    poses = dict(zip(sol.views, sol.cam_from_object, strict=True))
    pose_std, world_std = pose_priors(sol)
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])

    def lights_from(images: list[tuple[float, int, np.ndarray]], what: str) -> None:
        t0 = time.monotonic()
        obs = []
        for angle, led, img in images:
            found = find_highlights(img, np.zeros(img.shape[:2]), cfa_2x2=None)
            k = round(angle / (360.0 / ANGLES))
            obs += [HighlightObservation(f"a{k}", led, uv, np.diagonal(cov).copy())
                    for uv, cov in zip(found.uv, found.cov, strict=True)]
        lights = calibrate_lights(obs, poses, sol.cam_from_axis, K, sol.intrinsics[4:],
                                  rig.targets.spheres.radius_m, rig.targets.spheres.count,
                                  {f"a{ANGLES - 3}"}, pose_std=pose_std, world_std=world_std)
        lights_s = time.monotonic() - t0
        rel = [np.linalg.norm(p - scene.led_positions[led])
               / np.linalg.norm(scene.led_positions[led])
               for led, p in lights.positions_world.items()]
        print(f"lights, {what}: {lights_s:.2f} s, {len(obs)} highlights; LED error <= "
              f"{max(rel) * 100:.2f}% of their distance; held-out highlights <= "
              f"{max(lights.heldout_err_px):.3f} px (noise-free radiance: no demosaic)")

    lights_from(highlight_images, "through the lens's PSF")
    # The same highlights with pixel-area integration alone (render.psf off): a point the
    # size of a fifth of a pixel falls into one pixel, and its centroid says little more.
    flat = build_scene(cfg.model_copy(update={"render": cfg.render.model_copy(
        update={"psf": False})}))
    with SceneRenderer(flat) as renderer:
        bare = [(angle, led, renderer.unit_image(angle, led))
                for angle, led, _ in highlight_images]
    lights_from(bare, "pixel area only (no PSF)")


if __name__ == "__main__":
    main()
