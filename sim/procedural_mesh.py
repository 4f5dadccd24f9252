"""The default object: a smooth three-lobed gourd whose lobes shadow each other."""

from __future__ import annotations

import numpy as np
import trimesh


def procedural_object(height_m: float, subdivisions: int) -> trimesh.Trimesh:
    """A watertight, smooth, non-convex mesh standing on z = 0, ``height_m`` tall.

    An icosphere (20 * 4**subdivisions faces) displaced radially into three lobes around the
    z axis, with a waist, so concave grooves between the lobes receive cast shadows.
    """
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = sphere.vertices
    azimuth = np.arctan2(v[:, 1], v[:, 0])
    sin2_polar = 1.0 - v[:, 2] ** 2
    radius = 1.0 + 0.32 * np.sin(3 * azimuth) * sin2_polar - 0.12 * np.cos(np.pi * v[:, 2])
    shaped = v * radius[:, None]
    shaped[:, 2] *= 1.35
    shaped *= height_m / np.ptp(shaped[:, 2])
    shaped[:, 2] -= shaped[:, 2].min()
    return trimesh.Trimesh(shaped, sphere.faces, process=False)


def load_object(path: str, height_m: float) -> trimesh.Trimesh:
    """A mesh file that trimesh reads, scaled to ``height_m``, centred on the axis, on z = 0."""
    mesh = trimesh.load(path, force="mesh", process=True)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = (v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]) * (height_m / (hi[2] - lo[2]))
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
