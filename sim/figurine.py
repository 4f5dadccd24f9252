"""Figurines after the seed's objects: a bird, two angels side by side, a bust.

Each is an implicit surface ``F(p) = 0`` (outside ``F > 0``) built from a few smooth parts
(ellipsoids, round cones, rounded boxes) joined by a C2 smooth union and carved by a smooth
difference, in design units in which the figurine is about 1 tall and stands on z = 0. A mesh
is the zero level of ``F`` on a grid whose spacing gives the asked triangle count, its
vertices moved onto the surface by Newton steps along the gradient and carrying the
surface's own normals, so every tessellation lies on the same surface and a finer one is what
a scanner sees. Parts meet in grooves, wings and beaks are thin, and a face has sockets: the
figurines shadow and hide themselves as painted and glazed objects do.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import trimesh

Field = Callable[[np.ndarray], np.ndarray]

FIGURINES = ("bird", "angels", "bust")
SEED_TRIANGLES = {"bird": 14_000, "angels": 47_000, "bust": 50_000}
NEWTON_STEPS = 4
COUNT_TOLERANCE = 0.04  # relative: the grid spacing is refined until the count is this close


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def ellipsoid(centre, radii, rotation: np.ndarray | None = None) -> Field:
    """An ellipsoid; ``rotation`` (3, 3) turns its axes in the design frame. Its zero level is
    exact; away from it the value is a distance estimate."""
    c, r = np.asarray(centre, float), np.asarray(radii, float)
    rot = np.eye(3) if rotation is None else np.asarray(rotation, float)

    def f(p: np.ndarray) -> np.ndarray:
        q = (p - c) @ rot
        k0 = np.linalg.norm(q / r, axis=-1)
        k1 = np.linalg.norm(q / r**2, axis=-1)
        return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)

    return f


def round_cone(a, b, ra: float, rb: float) -> Field:
    """The exact distance to a cone between spheres of radius ``ra`` at ``a`` and ``rb`` at
    ``b`` (a capsule where they are equal)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr

    def f(p: np.ndarray) -> np.ndarray:
        pa = p - a
        y = pa @ ba
        z = y - l2
        x2 = np.sum((pa * l2 - y[..., None] * ba) ** 2, axis=-1)
        y2, z2 = y * y * l2, z * z * l2
        k = np.sign(rr) * rr * rr * x2
        side = (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - ra
        top = np.sqrt(x2 + z2) / l2 - rb
        bottom = np.sqrt(x2 + y2) / l2 - ra
        return np.where(np.sign(z) * a2 * z2 > k, top,
                        np.where(np.sign(y) * a2 * y2 < k, bottom, side))

    return f


def rounded_box(centre, half, radius: float) -> Field:
    """A box of half extents ``half`` whose edges are rounded by ``radius`` (inside them)."""
    c, h = np.asarray(centre, float), np.asarray(half, float) - radius

    def f(p: np.ndarray) -> np.ndarray:
        q = np.abs(p - c) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        return outside + np.minimum(q.max(axis=-1), 0.0) - radius

    return f


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """C2 smooth minimum of blend width ``k``."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h**3 * k / 6.0


def union(parts: list[tuple[Field, float]]) -> Field:
    """Parts joined in order, each blended into what came before by its width."""

    def f(p: np.ndarray) -> np.ndarray:
        out = parts[0][0](p)
        for part, k in parts[1:]:
            out = _smin(out, part(p), k)
        return out

    return f


def carve(body: Field, holes: list[tuple[Field, float]]) -> Field:
    """``body`` with each hole taken out, its rim blended by its width."""

    def f(p: np.ndarray) -> np.ndarray:
        out = body(p)
        for hole, k in holes:
            out = -_smin(-out, hole(p), k)
        return out

    return f


def _on_plate(f: Field) -> Field:
    """``f`` cut flat at z = 0: blends and round parts would otherwise reach below the plate."""
    return lambda p: np.maximum(f(p), -p[..., 2])


def _bird() -> Field:
    parts: list[tuple[Field, float]] = [
        (ellipsoid([0.0, 0.0, 0.47], [0.36, 0.23, 0.25], _rot("y", -12)), 0.0),
        (ellipsoid([0.30, 0.0, 0.78], [0.16, 0.15, 0.155]), 0.10),  # head
        (round_cone([0.42, 0.0, 0.80], [0.64, 0.0, 0.75], 0.055, 0.008), 0.03),  # beak
        (ellipsoid([-0.46, 0.0, 0.56], [0.26, 0.11, 0.045], _rot("y", 22)), 0.05),  # tail
        (ellipsoid([-0.04, 0.21, 0.55], [0.30, 0.05, 0.15], _rot("y", 10) @ _rot("x", 12)),
         0.03),
        (ellipsoid([-0.04, -0.21, 0.55], [0.30, 0.05, 0.15], _rot("y", 10) @ _rot("x", -12)),
         0.03),
    ]
    for y in (-0.09, 0.09):
        parts += [
            (round_cone([0.04, y, 0.30], [0.06, y, 0.05], 0.035, 0.03), 0.04),  # leg
            (round_cone([0.05, y, 0.03], [0.22, y * 1.6, 0.03], 0.03, 0.03), 0.03),  # toes
            (round_cone([0.05, y, 0.03], [0.22, y * 0.4, 0.03], 0.03, 0.03), 0.03),
            (round_cone([0.05, y, 0.03], [-0.08, y, 0.03], 0.03, 0.03), 0.03),
        ]
    return _on_plate(union(parts))


def _angel(x: float, lean: float) -> list[tuple[Field, float]]:
    robe = round_cone([x, 0.0, 0.18], [x, 0.0, 0.60], 0.15, 0.085)
    return [
        (robe, 0.04),
        (ellipsoid([x, -0.01, 0.76], [0.085, 0.09, 0.105]), 0.06),  # head
        (ellipsoid([x, 0.03, 0.80], [0.095, 0.10, 0.08]), 0.03),  # hair
        (round_cone([x - 0.08, -0.04, 0.56], [x, -0.13, 0.44], 0.032, 0.028), 0.03),  # arms
        (round_cone([x + 0.08, -0.04, 0.56], [x, -0.13, 0.44], 0.032, 0.028), 0.03),
        (ellipsoid([x - 0.13, 0.12, 0.62], [0.045, 0.17, 0.25],
                   _rot("z", -25) @ _rot("y", -lean - 15)), 0.03),  # wings
        (ellipsoid([x + 0.13, 0.12, 0.62], [0.045, 0.17, 0.25],
                   _rot("z", 25) @ _rot("y", lean + 15)), 0.03),
    ]


def _angels() -> Field:
    base = rounded_box([0.0, 0.0, 0.05], [0.55, 0.24, 0.05], 0.025)
    return _on_plate(union([(base, 0.0), *_angel(-0.26, 4.0), *_angel(0.26, -4.0)]))


def _bust() -> Field:
    body = union([
        (round_cone([0.0, 0.0, 0.05], [0.0, 0.0, 0.17], 0.17, 0.14), 0.0),  # pedestal
        (ellipsoid([0.0, 0.0, 0.35], [0.34, 0.19, 0.19]), 0.08),  # shoulders and chest
        (round_cone([0.0, 0.0, 0.40], [0.0, -0.02, 0.60], 0.085, 0.075), 0.05),  # neck
        (ellipsoid([0.0, -0.01, 0.77], [0.14, 0.165, 0.20]), 0.05),  # head
        (round_cone([0.0, -0.155, 0.80], [0.0, -0.215, 0.72], 0.03, 0.014), 0.03),  # nose
        (ellipsoid([0.0, -0.13, 0.63], [0.055, 0.04, 0.035]), 0.04),  # chin
        (ellipsoid([0.0, -0.14, 0.86], [0.11, 0.04, 0.03]), 0.03),  # brow
        (ellipsoid([0.145, 0.0, 0.77], [0.022, 0.05, 0.07]), 0.025),  # ears
        (ellipsoid([-0.145, 0.0, 0.77], [0.022, 0.05, 0.07]), 0.025),
        (ellipsoid([0.0, 0.05, 0.86], [0.15, 0.15, 0.14]), 0.04),  # hair
    ])
    holes = [(ellipsoid([s * 0.058, -0.175, 0.81], [0.035, 0.03, 0.022]), 0.02)
             for s in (-1, 1)] + [(ellipsoid([0.0, -0.168, 0.685], [0.04, 0.02, 0.009]), 0.015)]
    return _on_plate(carve(body, holes))


DESIGNS: dict[str, Callable[[], Field]] = {"bird": _bird, "angels": _angels, "bust": _bust}
BOUNDS = {  # design-unit boxes (lo, hi) holding each figurine with a margin
    "bird": ([-0.8, -0.45, -0.05], [0.75, 0.45, 1.02]),
    "angels": ([-0.62, -0.30, -0.05], [0.62, 0.40, 0.95]),
    "bust": ([-0.45, -0.30, -0.05], [0.45, 0.30, 1.05]),
}


def design(name: str) -> Field:
    """The implicit function of figurine ``name`` in design units (about 1 tall)."""
    if name not in DESIGNS:
        raise ValueError(f"unknown figurine {name!r}: one of {', '.join(FIGURINES)}")
    return DESIGNS[name]()


def _gradient(f: Field, p: np.ndarray, eps: float) -> np.ndarray:
    steps = np.eye(3) * eps
    return np.stack([(f(p + s) - f(p - s)) / (2 * eps) for s in steps], axis=-1)


def _surface(f: Field, lo: np.ndarray, hi: np.ndarray, h: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (V, 3) on ``F = 0``, faces (T, 3) wound outwards, unit normals (V, 3)."""
    from skimage.measure import marching_cubes

    axes = [np.arange(lo[k], hi[k] + h, h) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = f(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(h, h, h))
    mesh = trimesh.Trimesh(verts + lo, faces, process=True)
    p = np.asarray(mesh.vertices, dtype=np.float64)
    eps = h * 1e-3
    for _ in range(NEWTON_STEPS):
        g = _gradient(f, p, eps)
        p = p - (f(p) / np.maximum(np.sum(g * g, axis=1), 1e-12))[:, None] * g
    g = _gradient(f, p, eps)
    faces = np.asarray(mesh.faces)
    tri = p[faces]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                        g[faces].sum(axis=1))
    if np.sum(outward) < 0:
        faces = faces[:, ::-1]
    return p, faces, g / np.linalg.norm(g, axis=1, keepdims=True)


@lru_cache(maxsize=8)
def _design_mesh(name: str, triangles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = design(name)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in BOUNDS[name])
    h = 0.04
    for _ in range(4):
        p, faces, normals = _surface(f, lo, hi, h)
        ratio = len(faces) / triangles
        if abs(ratio - 1.0) <= COUNT_TOLERANCE:
            break
        h *= np.sqrt(ratio)
    for arr in (p, faces, normals):
        arr.setflags(write=False)
    return p, faces, normals


def figurine(name: str, height_m: float, triangles: int | None = None) -> trimesh.Trimesh:
    """Figurine ``name`` about ``height_m`` tall on z = 0, metres, with about ``triangles``
    faces (within 4%; None: the seed's count) and the surface's normals as vertex normals."""
    count = SEED_TRIANGLES[name] if triangles is None else int(triangles)
    p, faces, normals = _design_mesh(name, count)
    return trimesh.Trimesh(p * height_m, faces.copy(), vertex_normals=normals.copy(),
                           process=False)


def figurine_field(name: str, height_m: float) -> Field:
    """``F`` in metres-scaled form: zero on the figurine ``height_m`` tall, positive outside."""
    f = design(name)
    return lambda p: f(np.asarray(p, dtype=np.float64) / height_m) * height_m


def figurine_normals(name: str, height_m: float, points: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) of the figurine ``height_m`` tall (``grad F``) at ``points`` (N, 3),
    metres: the true surface's, for points on or near it."""
    g = _gradient(figurine_field(name, height_m), np.asarray(points, dtype=np.float64),
                  height_m * 1e-4)
    return g / np.linalg.norm(g, axis=1, keepdims=True)
