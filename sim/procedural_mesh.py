"""The default object: a smooth three-lobed gourd whose lobes shadow each other."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from rig.errors import ConfigError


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


def load_object(path: str, height_m: float, plate_diameter_m: float | None = None
                ) -> trimesh.Trimesh:
    """A mesh file that trimesh reads, scaled to ``height_m`` (z up, any units), centred on
    the axis, on z = 0. A file that is missing, not a mesh, empty, with non-finite vertices,
    flat in z, or (scaled) wider than the plate is a ConfigError naming it."""
    where = f"{path}: object.mesh"
    if not Path(path).is_file():
        raise ConfigError(f"{where}: no such file")
    try:
        # Unprocessed first: processing would drop non-finite vertices and their faces.
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds for files it cannot read
        raise ConfigError(f"{where}: not a mesh file trimesh reads ({type(exc).__name__}: "
                          f"{exc})") from None
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))))
    if len(faces) == 0 or len(v) == 0:
        raise ConfigError(f"{where}: holds no triangles")
    if not np.isfinite(v).all():
        raise ConfigError(f"{where}: {int((~np.isfinite(v)).any(axis=1).sum())} vertices are "
                          "not finite (NaN or inf)")
    mesh = trimesh.Trimesh(v, faces, process=True)
    v, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
    lo, hi = v.min(axis=0), v.max(axis=0)
    if hi[2] - lo[2] <= 1e-9 * max(1.0, float(np.abs(v).max())):
        raise ConfigError(f"{where}: is flat in z (the scene scales the object to its height "
                          "along z, which points up)")
    v = (v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]) * (height_m / (hi[2] - lo[2]))
    width = float(np.hypot(v[:, 0], v[:, 1]).max() * 2)
    if plate_diameter_m is not None and width > plate_diameter_m:
        raise ConfigError(f"{where}: scaled to object.height_m {height_m} m it is {width:.3f} m "
                          f"wide, more than the plate ({plate_diameter_m} m): is z its up axis?")
    return trimesh.Trimesh(v, faces, process=False)
