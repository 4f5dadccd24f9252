"""Exact ray-triangle intersection with given candidate faces (Moeller-Trumbore, vectorized)."""

from __future__ import annotations

import numpy as np

EDGE_TOLERANCE = 1e-7


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (twice as fast as ``np.cross`` here)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product (N,) of (N, 3) arrays, summed in x, y, z order as the compiled
    ray tests sum it (``np.einsum`` adds x and z first, so its last bit can differ)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def intersect(
    origin: np.ndarray, dirs: np.ndarray, triangles: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersect rays from ``origin`` (3,) along ``dirs`` (S, 3) with faces ``faces`` (S,).

    ``triangles`` (F, 3, 3) holds the corner positions of every face. Returns the ray
    parameter ``t`` (S,) (hit = origin + t * dir), barycentric weights (S, 3) of the corners
    and a mask (S,) of rays that really pass inside their candidate face (t > 0).
    """
    tri = triangles[faces]
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = cross(dirs, e2)
    det = dot(e1, p)
    safe = np.where(np.abs(det) < 1e-300, 1e-300, det)
    s = origin - tri[:, 0]
    b1 = dot(s, p) / safe
    q = cross(s, e1)
    b2 = dot(dirs, q) / safe
    t = dot(e2, q) / safe
    b0 = 1.0 - b1 - b2
    bary = np.stack([b0, b1, b2], axis=1)
    # The smallest weight from the columns: numpy reduces a length-3 axis slowly.
    ok = (np.abs(det) > 1e-300) & (np.minimum(np.minimum(b0, b1), b2) >= -EDGE_TOLERANCE) \
        & (t > 0)
    return t, bary, ok


def vertex_neighbours(faces: np.ndarray, width: int = 24) -> np.ndarray:
    """Faces sharing a vertex with each face, (F, width) face ids padded with -1.

    Used to find the face a ray really hits when the rasterizer showed a neighbour: thin
    faces seen edge-on may cover no pixel centre at all.
    """
    n_faces = len(faces)
    vert = faces.ravel()
    owner = np.repeat(np.arange(n_faces), 3)
    order = np.argsort(vert, kind="stable")
    vert, owner = vert[order], owner[order]
    starts = np.searchsorted(vert, np.arange(vert.max() + 2))
    per_vertex = np.full((vert.max() + 1, width // 3 + 4), -1, dtype=np.int64)
    rank = np.arange(len(vert)) - starts[vert]
    keep = rank < per_vertex.shape[1]
    per_vertex[vert[keep], rank[keep]] = owner[keep]
    table = per_vertex[faces].reshape(n_faces, -1)
    table = np.where(table == np.arange(n_faces)[:, None], -1, table)
    table.sort(axis=1)
    dup = np.zeros_like(table, dtype=bool)
    dup[:, 1:] = table[:, 1:] == table[:, :-1]
    table[dup] = -1
    table = -np.sort(-table, axis=1)
    return table[:, :width]
