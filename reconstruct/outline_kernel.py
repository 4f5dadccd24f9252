"""The outline's coverage test, compiled: which probe points a projected face covers.

The faces are listed by the cells of a grid over the probes' box that their boxes overlap
(a counting sort, two passes over the faces); each probe then tests the faces of its own
cell and stops at the first that covers it. The edge functions are those of the numpy test
this replaces, term for term, so the outlines are the same to the bit (decision 0031).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _cell_of(x: float, lo: float, size: float) -> int:
    return int(np.floor((x - lo) / size))


@numba.njit(cache=True, nogil=True)
def signed_areas(xy: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Twice the signed area (F,) of each face ``faces`` (F, 3) of the projected vertices
    ``xy`` (V, 2): positive where its corners turn counter-clockwise."""
    out = np.empty(faces.shape[0])
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        out[f] = ((xy[b, 0] - xy[a, 0]) * (xy[c, 1] - xy[a, 1])
                  - (xy[b, 1] - xy[a, 1]) * (xy[c, 0] - xy[a, 0]))
    return out


@numba.njit(cache=True, nogil=True)
def covered(probe: np.ndarray, xy: np.ndarray, faces: np.ndarray, area: np.ndarray,
            own_one: np.ndarray, own_two: np.ndarray, cells: int) -> np.ndarray:
    """Whether each probe point (P, 2) lies in a face ``faces`` (F, 3) of the projected
    vertices ``xy`` (V, 2) (signed areas ``area`` (F,); a face of area 0 covers nothing)
    other than the two beside its edge (``own_one``, ``own_two`` (P,), -1 for none), over a
    ``cells`` x ``cells`` grid."""
    n_probe, n_face = probe.shape[0], faces.shape[0]
    out = np.zeros(n_probe, dtype=np.bool_)
    if n_probe == 0:
        return out
    lo0, lo1 = probe[:, 0].min() - 1e-9, probe[:, 1].min() - 1e-9
    size0 = (probe[:, 0].max() + 1e-9 - lo0) / cells
    size1 = (probe[:, 1].max() + 1e-9 - lo1) / cells
    box = np.full((n_face, 4), -1, dtype=np.int64)
    count = np.zeros(cells * cells + 1, dtype=np.int64)
    for f in range(n_face):
        if area[f] == 0:
            continue
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        a0 = min(min(xy[i, 0], xy[j, 0]), xy[k, 0])
        a1 = min(min(xy[i, 1], xy[j, 1]), xy[k, 1])
        b0 = max(max(xy[i, 0], xy[j, 0]), xy[k, 0])
        b1 = max(max(xy[i, 1], xy[j, 1]), xy[k, 1])
        x0, y0 = _cell_of(a0, lo0, size0), _cell_of(a1, lo1, size1)
        x1, y1 = _cell_of(b0, lo0, size0), _cell_of(b1, lo1, size1)
        if x1 < 0 or y1 < 0 or x0 >= cells or y0 >= cells:
            continue
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, cells - 1), min(y1, cells - 1)
        box[f, 0], box[f, 1], box[f, 2], box[f, 3] = x0, y0, x1, y1
        for cx in range(x0, x1 + 1):
            for cy in range(y0, y1 + 1):
                count[cx * cells + cy + 1] += 1
    starts = np.cumsum(count)
    fill = starts[:-1].copy()
    listed = np.empty(starts[-1], dtype=np.int64)
    for f in range(n_face):
        if box[f, 0] < 0:
            continue
        for cx in range(box[f, 0], box[f, 2] + 1):
            for cy in range(box[f, 1], box[f, 3] + 1):
                c = cx * cells + cy
                listed[fill[c]] = f
                fill[c] += 1
    for p in range(n_probe):
        q0, q1 = probe[p, 0], probe[p, 1]
        cx = min(max(_cell_of(q0, lo0, size0), 0), cells - 1)
        cy = min(max(_cell_of(q1, lo1, size1), 0), cells - 1)
        c = cx * cells + cy
        for k in range(starts[c], starts[c + 1]):
            f = listed[k]
            if f == own_one[p] or f == own_two[p]:
                continue
            turn = np.sign(area[f])
            inside = True
            for e in range(3):
                u, v = faces[f, e], faces[f, (e + 1) % 3]
                u0, u1 = xy[u, 0], xy[u, 1]
                v0, v1 = xy[v, 0], xy[v, 1]
                if turn * ((v0 - u0) * (q1 - u1) - (v1 - u1) * (q0 - u0)) < 0:
                    inside = False
                    break
            if inside:
                out[p] = True
                break
    return out
