"""Signed distance to a triangle mesh's surface, from dense samples of its faces.

Each point takes the plane of the face sampled nearest to it: on a faceted mesh that plane is
the surface itself wherever the nearest face is the one that point lies off, so the zero level
is exact to second order in the sample spacing, without a ray test per point. Points far from
the surface take a sparser set of samples (a tree search of dense samples around a point deep
inside a round object visits most of them).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

SPARSE = 10  # the far samples' spacing, in near spacings


class SurfaceDistance:
    """Signed distance (outside positive) to the surface of a closed mesh, metres."""

    def __init__(self, mesh: trimesh.Trimesh, spacing_m: float, seed: int = 0) -> None:
        self.levels = []
        for spacing in (spacing_m, SPARSE * spacing_m):
            count = int(np.ceil(mesh.area / spacing**2))
            points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
            points = np.asarray(points)
            self.levels.append((cKDTree(points, balanced_tree=False, compact_nodes=False),
                                points, np.asarray(mesh.face_normals)[faces]))
        self.near_m = 2 * SPARSE * spacing_m

    def __call__(self, query: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of points (N, 3)."""
        query = np.asarray(query, dtype=np.float64)
        (fine, fp, fn), (sparse, sp, sn) = self.levels
        d, i = fine.query(query, distance_upper_bound=self.near_m, workers=-1)
        out = np.empty(len(query))
        near = np.isfinite(d)
        out[near] = np.einsum("nj,nj->n", query[near] - fp[i[near]], fn[i[near]])
        if not near.all():
            _, j = sparse.query(query[~near], workers=-1)
            out[~near] = np.einsum("nj,nj->n", query[~near] - sp[j], sn[j])
        return out

    def unsigned(self, query: np.ndarray) -> np.ndarray:
        """Distances (N,) of points (N, 3) to the surface, metres."""
        return np.abs(self(query))
