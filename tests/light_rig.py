"""A rig of chrome spheres and LEDs with known positions: its poses and the highlights its
LEDs make, for the light solve's tests."""

from __future__ import annotations

import numpy as np

from calibration.lights import HighlightObservation, mirror_points
from calibration.projection import project

K = np.array([[2200.0, 0, 640.0], [0, 2200.0, 480.0], [0, 0, 1]])
DIST = np.zeros(5)
RADIUS = 0.0125
SPHERES = np.array([[0.09, 0.09], [-0.09, -0.09]])
LEDS = np.array([[0.45, -0.2, 0.25], [0.1, -0.5, 0.45], [-0.35, -0.3, 0.35]])
NOISE_PX = 0.05
VIEWS = 12


def world_camera() -> np.ndarray:
    """A camera 0.6 m from the axis, 30 deg above the plate, looking at the origin."""
    eye = 0.6 * np.array([0.0, -np.cos(np.radians(30)), np.sin(np.radians(30))])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ eye
    return T


def poses_of(cam_from_world: np.ndarray, views: int = VIEWS) -> dict[str, np.ndarray]:
    """``views`` plate poses in equal steps round the axis, by name."""
    out = {}
    for k in range(views):
        a = 2 * np.pi * k / views
        turn = np.eye(4)
        turn[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        out[f"lights/a{k:03d}"] = cam_from_world @ turn
    return out


def highlights(poses, cam_from_world, rng, noise_px: float = NOISE_PX,
               spheres: np.ndarray = SPHERES) -> list[HighlightObservation]:
    """Every LED's highlight on every sphere (``spheres`` (S, 2) centres on the plate, m) in
    every view, with ``noise_px`` scatter."""
    obs = []
    for view, T in poses.items():
        centres = np.c_[spheres, np.full(len(spheres), RADIUS)] @ T[:3, :3].T + T[:3, 3]
        for light, led in enumerate(LEDS):
            l_cam = cam_from_world[:3, :3] @ led + cam_from_world[:3, 3]
            p = mirror_points(centres, RADIUS, np.broadcast_to(l_cam, centres.shape))
            uv = project(p, K, DIST) + rng.normal(0.0, noise_px, (len(p), 2))
            obs += [HighlightObservation(view, light, u) for u in uv]
    return obs
