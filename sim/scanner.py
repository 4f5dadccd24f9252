"""A simulated structured-light scanner: the scene's object as such a scanner delivers it.

A fused scan is the zero level of a distance field sampled on the scanner's own grid (its
triangles have nothing to do with the simulator's), with noise along the surface normal,
nothing where the scanner cannot look (the underside the object stands on), a few stray
triangles from spurious depth readings, in the scanner's frame and in millimetres. Where the
scan sits relative to the object is truth: it goes into a truth file, never into the scan.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from sim.surface_distance import SurfaceDistance

MM_PER_M = 1000.0


@dataclass(frozen=True)
class ScannerSettings:
    """``voxel_mm`` the scanner's grid, ``noise_mm`` the standard deviation along the normal,
    ``underside_deg`` faces whose normal lies within this angle of straight down are missing,
    ``strays`` how many stray triangles float near the object, ``offset_mm`` how far the scan's
    origin may lie from the object (its frame is the scanner's own)."""

    voxel_mm: float = 0.5
    noise_mm: float = 0.05
    underside_deg: float = 30.0
    strays: int = 5
    offset_mm: float = 200.0


@dataclass(frozen=True)
class Scan:
    """The delivered mesh (millimetres, scanner frame) and the truth: ``scanner_from_object``
    (4, 4: scan vertex in mm = its rotation and translation applied to the object-frame point
    in metres, times 1000) and the settings."""

    mesh: trimesh.Trimesh
    scanner_from_object: np.ndarray
    settings: ScannerSettings

    def truth(self) -> dict[str, Any]:
        """The truth file's contents (``docs/formats.md``)."""
        return {"format_version": 1, "scanner_from_object": self.scanner_from_object.tolist(),
                "units": "scan in millimetres; scanner_from_object maps object-frame metres "
                         "to scanner millimetres (scale 1000 included)",
                "settings": asdict(self.settings), "faces": len(self.mesh.faces)}


def scan_object(mesh: trimesh.Trimesh, settings: ScannerSettings, seed: int) -> Scan:
    """Scan ``mesh`` (object frame, metres, closed) with ``settings``; seeded."""
    from skimage.measure import marching_cubes

    rng = np.random.default_rng([seed, 4099])
    h = settings.voxel_mm / MM_PER_M
    distance = SurfaceDistance(mesh, h / 8, seed=seed)
    lo = mesh.bounds[0] - 2 * h + rng.uniform(0, h, 3)
    axes = [np.arange(lo[k], mesh.bounds[1][k] + 2 * h, h) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    field = distance(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    verts, faces, normals, _ = marching_cubes(-field, level=0.0, spacing=(h, h, h))
    scan = trimesh.Trimesh(verts + lo, faces, process=True)
    if scan.volume < 0:
        scan.invert()
    normals = np.asarray(scan.vertex_normals)
    noisy = scan.vertices + normals * rng.normal(0, settings.noise_mm / MM_PER_M,
                                                 (len(normals), 1))
    down = np.asarray(scan.face_normals)[:, 2] < -np.cos(np.radians(settings.underside_deg))
    kept = trimesh.Trimesh(noisy, scan.faces[~down], process=False)
    kept.remove_unreferenced_vertices()
    vertices, faces = _with_strays(np.asarray(kept.vertices), np.asarray(kept.faces),
                                   settings.strays, mesh.bounds, rng)
    rotation = Rotation.random(random_state=np.random.RandomState(seed)).as_matrix()
    offset = rng.uniform(-settings.offset_mm, settings.offset_mm, 3)
    scanner_from_object = np.eye(4)
    scanner_from_object[:3, :3] = MM_PER_M * rotation
    scanner_from_object[:3, 3] = offset
    out = trimesh.Trimesh(vertices @ scanner_from_object[:3, :3].T + offset, faces,
                          process=False)
    return Scan(out, scanner_from_object, settings)


def _with_strays(vertices: np.ndarray, faces: np.ndarray, count: int, bounds: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` small triangles (1-3 mm) at random places near the object's box added."""
    if count == 0:
        return vertices, faces
    centre = rng.uniform(bounds[0] - 0.01, bounds[1] + 0.01, (count, 3))
    corners = centre[:, None, :] + rng.normal(0, 0.002, (count, 3, 3))
    new = np.arange(3 * count).reshape(count, 3) + len(vertices)
    return np.r_[vertices, corners.reshape(-1, 3)], np.r_[faces, new]
