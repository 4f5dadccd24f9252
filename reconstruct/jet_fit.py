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
thin part does not pull the fit. The Gaussian is as wide as the object's size asks for its
noise, except where the cubic cannot follow the surface over it (a figurine's grooves and
rims): a fit that leaves its neighbours well off the cubic narrows there for the next round.

The fit starts from each vertex's normal averaged over its mesh neighbourhood, not from its
own: noise folds a scan's fan here and there (0.1% of its faces face inwards), and a vertex
whose own normal points sideways or inwards would fit its height field over the wrong plane
and keep the wrong normal through every round (two such vertices of a registered scan, 88
and 147 deg off, gave its worst held-out lumitexels, 6x the exact mesh's worst). Averaging
along the mesh's edges outvotes a folded fan without reaching across a thin part.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from reconstruct.jet_kernel import fit_jets
from rig.cores import cores

RADIUS_EDGES = 3.0  # least Gaussian radius, in median edge lengths
RADIUS_SIZE = 0.115  # least Gaussian radius, in radii of the sphere of equal area (gourd: 4.6 mm)
MISFIT = 1.5  # a fit leaving its neighbours this many times the median residual off is too wide
SHRINK = 0.6  # ... and the next one at that vertex is this much narrower
REACH = 1.75  # neighbours are taken out to this many radii (weight exp(-3.1) = 0.05)
MIN_NEIGHBOURS = 30
SAME_SIDE_COS = 0.5
START_RINGS = 3  # edge rings the starting normals are averaged over
CHUNK_NEIGHBOURS = 1 << 22  # neighbour rows queried at once (16 bytes each)


def jet_smoothed(mesh: trimesh.Trimesh, rounds: int, misfit: float | None = None
                 ) -> trimesh.Trimesh:
    """``mesh`` (V vertices, metres or any unit) after ``rounds`` of jet fitting: vertices
    (V, 3) moved onto their fitted surface and unit vertex normals (V, 3) those of the fit,
    carried by the returned mesh (and by a PLY written from it). ``rounds`` 0 returns the
    mesh itself. The Gaussian's radius starts as :func:`jet_radius`'s; where a fit leaves its
    neighbours more than ``misfit`` (default ``MISFIT``) times the median vertex's residual
    off the cubic (a groove, a rim, a crease narrower than the fit: the cubic cannot follow
    it, while noise is the same everywhere), that vertex's radius shrinks by ``SHRINK`` for
    the next fit, down to ``RADIUS_EDGES`` median edges. A first fit, which moves nothing,
    judges the starting radius. The neighbours are those within ``REACH`` of the starting
    radius at the mesh's vertex density."""
    if rounds == 0:
        return mesh
    misfit = MISFIT if misfit is None else misfit
    v = np.array(mesh.vertices, dtype=np.float64)
    n = starting_normals(mesh, START_RINGS)
    radius = jet_radius(mesh)
    least = min(radius, RADIUS_EDGES * float(np.median(mesh.edges_unique_length)))
    radii = np.full(len(v), radius)
    k = neighbour_count(mesh, radius)
    rows = max(1, CHUNK_NEIGHBOURS // k)
    for step in range(rounds + 1):
        tree = cKDTree(v)
        moved, fitted, residual = v.copy(), n.copy(), np.empty(len(v))
        for lo in range(0, len(v), rows):
            at = np.arange(lo, min(lo + rows, len(v)))
            distance, idx = tree.query(v[at], k, workers=cores())
            shift, fitted[at], residual[at] = fit_jets(
                v, n, distance.reshape(len(at), k), idx.reshape(len(at), k), at, radii[at],
                SAME_SIDE_COS)
            moved[at] += shift[:, None] * n[at]
        if step > 0:
            v, n = moved, fitted
        poor = residual > misfit * float(np.median(residual))
        radii = np.where(poor, np.maximum(radii * SHRINK, least), radii)
    return trimesh.Trimesh(v, np.array(mesh.faces), vertex_normals=n, process=False)


def jet_radius(mesh: trimesh.Trimesh) -> float:
    """The jets' Gaussian radius (the mesh's unit): ``RADIUS_EDGES`` median edge lengths, or
    ``RADIUS_SIZE`` of the radius of the sphere with the mesh's area where that is larger.
    A scanner's noise per vertex does not shrink with its grid: a finer scan needs as wide a
    fit, in object terms, to average it out, and the object's size is known in any unit."""
    edges = RADIUS_EDGES * float(np.median(mesh.edges_unique_length))
    return max(edges, RADIUS_SIZE * math.sqrt(float(mesh.area) / (4.0 * math.pi)))


def neighbour_count(mesh: trimesh.Trimesh, radius: float) -> int:
    """How many nearest vertices lie within ``REACH`` radii on a surface of the mesh's
    vertex density (vertices per area), at least ``MIN_NEIGHBOURS``, at most all."""
    density = len(mesh.vertices) / max(float(mesh.area), 1e-300)
    wanted = math.ceil(math.pi * (REACH * radius) ** 2 * density)
    return int(min(len(mesh.vertices), max(MIN_NEIGHBOURS, wanted)))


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
