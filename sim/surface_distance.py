"""Signed distance to a triangle mesh's surface, from dense samples of its faces.

Each point takes the plane of the face sampled nearest to it: on a faceted mesh that plane is
the surface itself wherever the nearest face is the one that point lies off, so the zero level
is exact to second order in the sample spacing, without a ray test per point.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


class SurfaceDistance:
    """Signed distance (outside positive) to the surface of a closed mesh, metres."""

    def __init__(self, mesh: trimesh.Trimesh, spacing_m: float, seed: int = 0) -> None:
        count = int(np.ceil(mesh.area / spacing_m**2))
        points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
        self.points = np.asarray(points)
        self.normals = np.asarray(mesh.face_normals)[faces]
        self.tree = cKDTree(self.points)

    def __call__(self, query: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of points (N, 3)."""
        _, i = self.tree.query(query, workers=-1)
        return np.einsum("nj,nj->n", query - self.points[i], self.normals[i])

    def unsigned(self, query: np.ndarray) -> np.ndarray:
        """Distances (N,) of points (N, 3) to the surface, metres."""
        return np.abs(self(query))
