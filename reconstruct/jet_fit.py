"""A scan's surface and normals from local polynomial fits (jets) instead of its facets.

Reconstruction reads the shading normal of every lumitexel from its mesh; a highlight of a
Lafortune lobe of exponent 60 moves by twice any normal error, and a scanner's triangles
(marching cubes on its grid, noise along the normal) give normals off by tenths of a degree
to tens of degrees. Around each vertex the surface is fitted as a height field over the
vertex's tangent plane, a cubic ``z = c0 + c1 x + c2 y + ... + c9 y^3``, by least squares
over its nearest vertices with Gaussian weights; the vertex moves to the fitted surface
(``c0`` along the normal) and takes the fitted normal, and the fit is repeated from there.
A quadric is not enough where the curvature changes: its slope absorbs the cubic terms
(``<x^4> / <x^2>`` times them), which on the default gourd turned exact vertices' normals
0.4 deg off (0.01 deg with the cubic, ``tests/test_jet_fit.py``).
Neighbours whose normal turns more than 60 degrees away are left out, so the far side of a
thin part does not pull the fit.

The fit starts from each vertex's normal averaged over its mesh neighbourhood, not from its
own: noise folds a scan's fan here and there (0.1% of its faces face inwards), and a vertex
whose own normal points sideways or inwards would fit its height field over the wrong plane
and keep the wrong normal through every round (two such vertices of a registered scan, 88
and 147 deg off, gave its worst held-out lumitexels, 6x the exact mesh's worst). Averaging
along the mesh's edges outvotes a folded fan without reaching across a thin part.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

NEIGHBOURS = 100
RADIUS_EDGES = 3.0  # Gaussian radius in median edge lengths: 4.5 mm for a 1.5 mm scanner grid
SAME_SIDE_COS = 0.5
START_RINGS = 3  # edge rings the starting normals are averaged over
CHUNK = 4096  # vertices fitted at once (NEIGHBOURS x 10 x 10 floats each)


def jet_smoothed(mesh: trimesh.Trimesh, rounds: int) -> trimesh.Trimesh:
    """``mesh`` (V vertices, metres or any unit) after ``rounds`` of jet fitting: vertices
    (V, 3) moved onto their fitted surface and unit vertex normals (V, 3) those of the fit,
    carried by the returned mesh (and by a PLY written from it). ``rounds`` 0 returns the
    mesh itself."""
    if rounds == 0:
        return mesh
    v = np.array(mesh.vertices, dtype=np.float64)
    n = starting_normals(mesh, START_RINGS)
    radius = RADIUS_EDGES * float(np.median(mesh.edges_unique_length))
    k = min(NEIGHBOURS, len(v))
    for _ in range(rounds):
        distance, idx = cKDTree(v).query(v, k)
        moved, fitted = v.copy(), n.copy()
        for lo in range(0, len(v), CHUNK):
            sl = slice(lo, lo + CHUNK)
            shift, fitted[sl] = _fit(v, n, distance[sl], idx[sl], np.arange(len(v))[sl],
                                     radius)
            moved[sl] += shift
        v, n = moved, fitted
    return trimesh.Trimesh(v, np.array(mesh.faces), vertex_normals=n, process=False)


def starting_normals(mesh: trimesh.Trimesh, rings: int) -> np.ndarray:
    """Unit vertex normals (V, 3): the mesh's area-weighted vertex normals averaged with their
    neighbours' along the edges, ``rings`` times over."""
    import scipy.sparse

    n = np.array(mesh.vertex_normals, dtype=np.float64)
    edges = np.asarray(mesh.edges_unique)
    size = len(n)
    adjacency = scipy.sparse.coo_matrix(
        (np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())),
        shape=(size, size)).tocsr() + scipy.sparse.identity(size, format="csr")
    for _ in range(rings):
        n = adjacency @ n
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.where(length > 0, n / np.maximum(length, 1e-300), mesh.vertex_normals)
    return n


def _fit(v: np.ndarray, n: np.ndarray, distance: np.ndarray, idx: np.ndarray,
         at: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """For vertices ``at`` (c,) with neighbours ``idx`` (c, k) at ``distance`` (c, k): the
    move onto the fitted surface (c, 3) and the fitted unit normal (c, 3)."""
    normal = n[at]
    t, b = _tangents(normal)
    p = v[idx] - v[at][:, None, :]
    x = np.einsum("ckj,cj->ck", p, t) / radius
    y = np.einsum("ckj,cj->ck", p, b) / radius
    z = np.einsum("ckj,cj->ck", p, normal)
    w = np.exp(-((distance / radius) ** 2))
    w *= np.einsum("ckj,cj->ck", n[idx], normal) > SAME_SIDE_COS
    a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y,
                  x**3, x * x * y, x * y * y, y**3], axis=-1)
    ata = np.einsum("cki,ck,ckj->cij", a, w, a) + 1e-9 * np.eye(a.shape[-1])
    atz = np.einsum("cki,ck,ck->ci", a, w, z)
    c = np.linalg.solve(ata, atz[..., None])[..., 0]
    local = np.stack([-c[:, 1] / radius, -c[:, 2] / radius, np.ones(len(c))], axis=1)
    local /= np.linalg.norm(local, axis=1, keepdims=True)
    fitted = local[:, :1] * t + local[:, 1:2] * b + local[:, 2:] * normal
    return c[:, :1] * normal, fitted


def _tangents(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (c, 3) orthogonal to each other and to ``normal`` (c, 3)."""
    ref = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t = np.cross(normal, ref)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return t, np.cross(normal, t)
