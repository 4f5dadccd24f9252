"""The G-buffer's per-ray search, compiled: which face each supersample ray sees, and where.

One pass per ray, no temporaries, split over the cores (numba, nogil). The search is the one
:func:`reconstruct.gbuffer.render_gbuffer` documents: the face the id image shows at the ray's
texel; where that misses or the texel lies on an occlusion edge, the faces of the 8 texels
around it, nearest hit first; then the mesh neighbours of those faces that belong to another
surface; last, for a ray still without a hit, the mesh neighbours of its own face. The
intersection is :func:`reconstruct.raycast.intersect`'s Moeller-Trumbore, term for term.
"""

from __future__ import annotations

import numba
import numpy as np

from reconstruct.raycast import EDGE_TOLERANCE
from reconstruct.threads import core_ranges, thread_map

PARALLEL_MIN = 100_000  # rays below which one thread is faster
_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)


@numba.njit(cache=True, nogil=True, inline="always")
def _hit(o: np.ndarray, d: np.ndarray, triangles: np.ndarray, f: int,
         out: np.ndarray) -> bool:
    """Intersect the ray ``o + t d`` with face ``f``; ``out`` gets (t, b0, b1, b2)."""
    a = triangles[f, 0]
    e10, e11, e12 = triangles[f, 1, 0] - a[0], triangles[f, 1, 1] - a[1], triangles[f, 1, 2] - a[2]
    e20, e21, e22 = triangles[f, 2, 0] - a[0], triangles[f, 2, 1] - a[1], triangles[f, 2, 2] - a[2]
    p0 = d[1] * e22 - d[2] * e21
    p1 = d[2] * e20 - d[0] * e22
    p2 = d[0] * e21 - d[1] * e20
    det = e10 * p0 + e11 * p1 + e12 * p2
    safe = 1e-300 if abs(det) < 1e-300 else det
    s0, s1, s2 = o[0] - a[0], o[1] - a[1], o[2] - a[2]
    b1 = (s0 * p0 + s1 * p1 + s2 * p2) / safe
    q0 = s1 * e12 - s2 * e11
    q1 = s2 * e10 - s0 * e12
    q2 = s0 * e11 - s1 * e10
    b2 = (d[0] * q0 + d[1] * q1 + d[2] * q2) / safe
    t = (e20 * q0 + e21 * q1 + e22 * q2) / safe
    b0 = 1.0 - b1 - b2
    out[0], out[1], out[2], out[3] = t, b0, b1, b2
    return abs(det) > 1e-300 and min(b0, b1, b2) >= -EDGE_TOLERANCE and t > 0


@numba.njit(cache=True, nogil=True)
def _trace(lo: int, hi: int, texel: np.ndarray, dirs: np.ndarray, rot: np.ndarray,
           origin: np.ndarray, ids: np.ndarray, width: int, height: int,
           near_face: np.ndarray, edge: np.ndarray, triangles: np.ndarray,
           component: np.ndarray, neighbours: np.ndarray, corner_normals: np.ndarray,
           index: np.ndarray, face: np.ndarray, depth: np.ndarray, bary: np.ndarray,
           point: np.ndarray, normal: np.ndarray) -> int:
    """Rays ``lo:hi``: the hits' ray indices and fields (see :func:`trace_rays`) written
    in ray order from slot 0 on; returns how many."""
    d = np.empty(3)
    cand = np.empty(4)
    seen = np.empty(9, dtype=np.int64)
    slot_out = 0
    for i in range(lo, hi):
        tx = texel[i]
        if not near_face[tx]:
            continue
        for j in range(3):
            d[j] = dirs[i, 0] * rot[j, 0] + dirs[i, 1] * rot[j, 1] + dirs[i, 2] * rot[j, 2]
        own_face = ids[tx]
        f = own_face
        hit = own_face >= 0 and _hit(origin, d, triangles, max(own_face, 0), cand)
        best = np.inf
        tt, c0, c1, c2 = 0.0, 0.0, 0.0, 0.0
        if hit:
            best, tt, c0, c1, c2 = cand[0], cand[0], cand[1], cand[2], cand[3]
        if not hit or edge[tx]:
            row0, col0 = tx // width, tx % width
            seen[0] = own_face
            for k in range(8):
                row = min(max(row0 + _DY[k], 0), height - 1)
                col = min(max(col0 + _DX[k], 0), width - 1)
                alt = ids[row * width + col]
                seen[k + 1] = alt
                if alt >= 0 and _hit(origin, d, triangles, alt, cand) and cand[0] < best:
                    f, hit = alt, True
                    best, tt, c0, c1, c2 = cand[0], cand[0], cand[1], cand[2], cand[3]
            # The face a grazing ray meets may be shown by no texel: the mesh neighbours of
            # the faces around it that belong to another surface than its hit so far.
            own = component[f] if hit else -1
            for k in range(9):
                around = seen[k]
                if around < 0 or component[around] == own:
                    continue
                for slot in range(neighbours.shape[1]):
                    alt = neighbours[around, slot]
                    if alt >= 0 and _hit(origin, d, triangles, alt, cand) and cand[0] < best:
                        f, hit = alt, True
                        best, tt, c0, c1, c2 = cand[0], cand[0], cand[1], cand[2], cand[3]
        if not hit and f >= 0:
            for slot in range(neighbours.shape[1]):
                alt = neighbours[f, slot]
                if alt >= 0 and _hit(origin, d, triangles, alt, cand):
                    f, hit = alt, True
                    tt, c0, c1, c2 = cand[0], cand[1], cand[2], cand[3]
                    break
        if not hit:
            continue
        o = slot_out
        slot_out += 1
        index[o], face[o], depth[o] = i, f, tt
        bary[o, 0], bary[o, 1], bary[o, 2] = c0, c1, c2
        norm = 0.0
        for j in range(3):
            point[o, j] = origin[j] + tt * d[j]
            cand[j] = (np.float64(bary[o, 0]) * corner_normals[f, 0, j]
                       + np.float64(bary[o, 1]) * corner_normals[f, 1, j]
                       + np.float64(bary[o, 2]) * corner_normals[f, 2, j])
            norm += cand[j] * cand[j]
        norm = np.sqrt(norm)
        for j in range(3):
            normal[o, j] = cand[j] / norm
    return slot_out


def trace_rays(texel: np.ndarray, dirs: np.ndarray, world_from_cam: np.ndarray,
               ids: np.ndarray, width: int, height: int, near_face: np.ndarray,
               edge: np.ndarray, triangles: np.ndarray, component: np.ndarray,
               neighbours: np.ndarray, corner_normals: np.ndarray) -> tuple[np.ndarray, ...]:
    """The hits of rays (n,) through id-image texels ``texel`` (n,) along camera-frame
    ``dirs`` (n, 3) (z = 1), the camera at ``world_from_cam`` (4, 4), in ray order: for the
    rays that hit (H of them) ``index`` (H,) int32 the ray's, ``face`` (H,) int32, ``bary``
    (H, 3) float32, ``point`` (H, 3) world metres, ``normal`` (H, 3) float32 unit,
    interpolated from ``corner_normals`` (F, 3, 3), and ``depth`` (H,) float32 camera z.
    ``ids`` the flat id image (width * height,), -1 background; ``near_face`` and ``edge``
    per texel; ``triangles`` (F, 3, 3) world corners, ``component`` (F,) surface of each
    face, ``neighbours`` (F, K) faces sharing a vertex, -1 padded.

    Each core fills buffers of its own rays' length with its hits, which are then copied
    into outputs of the hits' length and the buffers let go: nothing beyond the hits stays
    resident while the G-buffer is used (most rays see nothing), and the hits are not
    gathered from per-ray arrays.
    """
    rot = np.ascontiguousarray(world_from_cam[:3, :3], dtype=np.float64)
    origin = np.ascontiguousarray(world_from_cam[:3, 3], dtype=np.float64)
    args = (texel, dirs, rot, origin, ids, width, height, near_face, edge, triangles,
            component, neighbours, corner_normals)

    def run(r: tuple[int, int]) -> tuple[np.ndarray, ...]:
        m = r[1] - r[0]
        index, face = np.empty(m, dtype=np.int32), np.empty(m, dtype=np.int32)
        depth, bary = np.empty(m, dtype=np.float32), np.empty((m, 3), dtype=np.float32)
        point, normal = np.empty((m, 3)), np.empty((m, 3), dtype=np.float32)
        count = _trace(r[0], r[1], *args, index, face, depth, bary, point, normal)
        return tuple(c[:count] for c in (index, face, bary, point, normal, depth))

    pieces = thread_map(run, core_ranges(len(texel), PARALLEL_MIN))
    if len(pieces) == 1:
        return pieces[0]
    return tuple(np.concatenate(columns) for columns in zip(*pieces, strict=True))


@numba.njit(cache=True, nogil=True)
def _hit_range(lo: int, hi: int, origin: np.ndarray, dirs: np.ndarray, triangles: np.ndarray,
               faces: np.ndarray, t: np.ndarray, bary: np.ndarray, ok: np.ndarray) -> None:
    cand = np.empty(4)
    for i in range(lo, hi):
        ok[i] = _hit(origin, dirs[i], triangles, faces[i], cand)
        t[i], bary[i, 0], bary[i, 1], bary[i, 2] = cand[0], cand[1], cand[2], cand[3]


def hit_faces(origin: np.ndarray, dirs: np.ndarray, triangles: np.ndarray,
              faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`reconstruct.raycast.intersect` compiled and on the cores, to the bit: rays
    from ``origin`` (3,) along ``dirs`` (S, 3) against one face each, ``faces`` (S,) of
    ``triangles`` (F, 3, 3). Returns ``t`` (S,), barycentric weights (S, 3) and the mask
    (S,) of rays that pass inside their face (t > 0)."""
    n = len(faces)
    t, bary, ok = np.empty(n), np.empty((n, 3)), np.empty(n, dtype=np.bool_)
    args = (np.ascontiguousarray(origin, dtype=np.float64),
            np.ascontiguousarray(dirs, dtype=np.float64),
            np.ascontiguousarray(triangles, dtype=np.float64),
            np.ascontiguousarray(faces, dtype=np.int64), t, bary, ok)
    thread_map(lambda r: _hit_range(r[0], r[1], *args), core_ranges(n, PARALLEL_MIN))
    return t, bary, ok


@numba.njit(cache=True, nogil=True)
def _decode_rows(lo: int, hi: int, rgb: np.ndarray, component: np.ndarray, ids: np.ndarray,
                 surface: np.ndarray) -> None:
    w = rgb.shape[1]
    for r in range(lo, hi):
        for c in range(w):
            f = ((np.int32(rgb[r, c, 0]) << 16) | (np.int32(rgb[r, c, 1]) << 8)
                 | np.int32(rgb[r, c, 2])) - 1
            ids[r * w + c] = f
            surface[r, c] = component[f] if f >= 0 else -1


@numba.njit(cache=True, nogil=True)
def _neighbourhood_rows(lo: int, hi: int, surface: np.ndarray, near: np.ndarray,
                        edge: np.ndarray) -> None:
    h, w = surface.shape
    rows = np.empty(3, dtype=np.int64)
    cols = np.empty(3, dtype=np.int64)
    row_in = np.empty(3, dtype=np.bool_)
    col_in = np.empty(3, dtype=np.bool_)
    for r in range(lo, hi):
        # The edge test wraps around the borders, as the rolled images it replaced did; the
        # face mask's dilation does not.
        rows[0], rows[1], rows[2] = (r - 1) % h, r, (r + 1) % h
        row_in[0], row_in[1], row_in[2] = r > 0, True, r < h - 1
        for c in range(w):
            cols[0] = c - 1 if c > 0 else w - 1
            cols[1] = c
            cols[2] = c + 1 if c < w - 1 else 0
            col_in[0], col_in[1], col_in[2] = c > 0, True, c < w - 1
            s = surface[r, c]
            lit = False
            differs = False
            for i in range(3):
                for j in range(3):
                    v = surface[rows[i], cols[j]]
                    differs |= v != s
                    lit |= v >= 0 and row_in[i] and col_in[j]
            near[r * w + c] = lit
            edge[r * w + c] = differs


def id_maps(rgb: np.ndarray, component: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """The id image's maps for :func:`trace_rays`, in two passes on the cores: from the
    encoded ids ``rgb`` (H, W, 3) uint8 (:func:`reconstruct.rasterize.encode_ids`) and each
    face's surface ``component`` (F,), the flat face ids (H*W,) int32 (-1: background; the
    encoding holds 24 bits), ``near_face`` (H*W,) bool (a face within the texel's 3x3
    neighbourhood) and ``edge`` (H*W,) bool (the neighbourhood sees more than one surface,
    background included; it wraps around the image's borders)."""
    h, w = rgb.shape[:2]
    ids = np.empty(h * w, dtype=np.int32)
    surface = np.empty((h, w), dtype=np.int32)
    near = np.empty(h * w, dtype=np.bool_)
    edge = np.empty(h * w, dtype=np.bool_)
    rgb = np.ascontiguousarray(rgb)
    component = np.ascontiguousarray(component, dtype=np.int32)
    ranges = core_ranges(h, 64)
    thread_map(lambda r: _decode_rows(r[0], r[1], rgb, component, ids, surface), ranges)
    thread_map(lambda r: _neighbourhood_rows(r[0], r[1], surface, near, edge), ranges)
    return ids, near, edge
