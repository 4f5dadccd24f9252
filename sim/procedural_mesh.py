"""The default object: a smooth three-lobed gourd whose lobes shadow each other.

The gourd is a smooth surface, ``x = s D u r(u) + o`` over unit directions ``u`` with
``r(u) = 1 + 0.32 sin(3 azimuth) (1 - u_z^2)^(3/2) - 0.12 cos(pi u_z)``,
``D = diag(1, 1, 1.35)``,
``s`` scaling it to its height and ``o`` standing it on z = 0. Its mesh has its vertices on
that surface and carries the surface's own normals there, so the renderer shades what the
object is, not its facets; a finer tessellation of the same surface is what a scanner sees.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from rig.errors import ConfigError

STRETCH_Z = 1.35
LOBE_DEPTH, WAIST = 0.32, 0.12
HALF_HEIGHT = STRETCH_Z * (1.0 + WAIST)  # at the poles, where r = 1 + WAIST


def _radius(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r (N,) at unit directions ``u`` (N, 3) and its gradient (N, 3) in the directions'
    space (any extension off the sphere: only its tangential part is used)."""
    x, y, z = u.T
    lobe = 3 * x * x * y - y**3  # sin(3 azimuth) rho^3, rho^2 = 1 - z^2 on the sphere
    d_lobe_x, d_lobe_y = 6 * x * y, 3 * x * x - 3 * y * y
    r = 1.0 + LOBE_DEPTH * lobe - WAIST * np.cos(np.pi * z)
    grad = np.stack([LOBE_DEPTH * d_lobe_x, LOBE_DEPTH * d_lobe_y,
                     WAIST * np.pi * np.sin(np.pi * z)], axis=1)
    return r, grad


def gourd_points(u: np.ndarray, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3), metres, and unit outward normals (N, 3) of the gourd ``height_m`` tall
    at unit directions ``u`` (N, 3)."""
    u = np.asarray(u, dtype=np.float64)
    r, grad = _radius(u)
    scale = height_m / (2 * HALF_HEIGHT)
    stretch = np.array([1.0, 1.0, STRETCH_Z])
    points = u * r[:, None] * stretch * scale
    points[:, 2] += HALF_HEIGHT * scale
    # The surface is |y| = r(y / |y|) with y = u r: its gradient there is
    # u - (I - u u^T) grad r / r, and x = D y turns normals by D^-1.
    tangential = grad - np.einsum("ij,ij->i", grad, u)[:, None] * u
    normal = (u - tangential / r[:, None]) / stretch
    return points, normal / np.linalg.norm(normal, axis=1, keepdims=True)


def procedural_object(height_m: float, subdivisions: int) -> trimesh.Trimesh:
    """A watertight, smooth, non-convex mesh standing on z = 0, ``height_m`` tall.

    An icosphere (20 * 4**subdivisions faces) mapped onto the gourd, with the gourd's
    normals as its vertex normals: three lobes around the z axis and a waist, so concave
    grooves between the lobes receive cast shadows. Every subdivision level lies on the
    same surface.
    """
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    points, normals = gourd_points(np.asarray(sphere.vertices), height_m)
    return trimesh.Trimesh(points, sphere.faces, vertex_normals=normals, process=False)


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
