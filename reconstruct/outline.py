"""The exact outline of a triangle mesh seen through a pinhole: what registration fits.

A polyhedron's outline in a view runs along its silhouette edges (edges between a face that
faces the camera and one that faces away, and the open rims of a scan), but only along the
parts of them that no other face covers: a fold or a far contour behind the mesh projects
inside the silhouette. Each candidate edge is sampled at a few points; a point belongs to the
outline when no projected face but the edge's own two covers it. The test
runs in the undistorted image plane (``x/z``, ``y/z``), where the mesh's edges stay
straight, over a grid of cells that lists the faces whose box overlaps each
(:mod:`reconstruct.outline_kernel`).

A contour taken from smoothed vertex normals instead (one point on each edge it crosses)
lies inside the outline by the chord's sag: on the simulator's 3 mm facets that grew a
registered scan by 0.06% (``decisions/0017``).
"""

from __future__ import annotations

import numpy as np
import trimesh
from trimesh.grouping import group_rows

from reconstruct.outline_kernel import covered, signed_areas

SAMPLES = np.array([1 / 6, 1 / 2, 5 / 6])  # where along a candidate edge its points lie
CELLS = 128  # the coverage grid's cells per side over the candidates' box


class MeshOutline:
    """The candidate edges of one mesh (V vertices, F faces), for outlines in any view."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        pairs = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
        shared = np.asarray(mesh.face_adjacency_edges, dtype=np.int64).reshape(-1, 2)
        edges = np.asarray(mesh.edges_sorted, dtype=np.int64)
        rim = group_rows(edges, require_count=1)
        self.ends = np.r_[shared, edges[rim]].reshape(-1, 2)
        self.beside = np.r_[pairs, np.c_[np.asarray(mesh.edges_face)[rim],
                                         np.full(len(rim), -1)]].reshape(-1, 2)

    def points(self, cam_from_mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) of the mesh frame on the outline of the mesh placed in the camera
        frame by ``cam_from_mesh`` (4, 4), ``len(SAMPLES)`` on each edge's outline part, and
        the mesh's unit normals there (N, 3; the vertex normals interpolated)."""
        pc = self.vertices @ cam_from_mesh[:3, :3].T + cam_from_mesh[:3, 3]
        ahead = pc[:, 2] > 0
        xy = pc[:, :2] / np.where(ahead, pc[:, 2], 1.0)[:, None]
        area = signed_areas(xy, self.faces)
        one, two = self.beside[:, 0], self.beside[:, 1]
        turn_one = np.sign(area[one])
        turn_two = np.where(two >= 0, np.sign(area[np.maximum(two, 0)]), -turn_one)
        a, b = self.ends[:, 0], self.ends[:, 1]
        edge = np.nonzero((turn_one != turn_two) & ahead[a] & ahead[b])[0]
        if len(edge) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        a, b, one, two = a[edge], b[edge], one[edge], two[edge]
        of = np.repeat(np.arange(len(edge)), len(SAMPLES))
        t = np.tile(SAMPLES, len(edge))
        probe = (1 - t[:, None]) * xy[a[of]] + t[:, None] * xy[b[of]]
        free = ~covered(probe, xy, self.faces, area, one[of], two[of], CELLS)
        e, t = of[free], t[free, None]
        normals = (1 - t) * self.normals[a[e]] + t * self.normals[b[e]]
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        return (1 - t) * self.vertices[a[e]] + t * self.vertices[b[e]], normals
