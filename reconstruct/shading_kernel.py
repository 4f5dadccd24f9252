"""Point-light shading geometry, compiled: one pass per sample, no temporaries.

The terms of the numpy form it replaced (differences, the norm as ``x*x + y*y + z*z``, the
directions divided by their lengths), its dot products summed in x, y, z order where
``np.einsum`` adds x and z first: a cosine can differ from that form's in its last bit (the
float32 radiance of the full-scale and bird scenes came out the same to the bit).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, error_model="numpy")
def light_terms(point: np.ndarray, normal: np.ndarray, eye: np.ndarray, light: np.ndarray,
                cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray,
                dist: np.ndarray) -> None:
    """Fill ``cos_i``, ``cos_o``, ``cos_io`` and ``dist`` (S,) for samples at ``point``
    (S, 3) with unit ``normal`` (S, 3), light at ``light`` (3,), viewer at ``eye`` (3,)."""
    for s in range(point.shape[0]):
        lx, ly, lz = light[0] - point[s, 0], light[1] - point[s, 1], light[2] - point[s, 2]
        d = np.sqrt(lx * lx + ly * ly + lz * lz)
        lx, ly, lz = lx / d, ly / d, lz / d
        ex, ey, ez = eye[0] - point[s, 0], eye[1] - point[s, 1], eye[2] - point[s, 2]
        e = np.sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ex / e, ey / e, ez / e
        nx, ny, nz = normal[s, 0], normal[s, 1], normal[s, 2]
        cos_i[s] = nx * lx + ny * ly + nz * lz
        cos_o[s] = nx * ex + ny * ey + nz * ez
        cos_io[s] = lx * ex + ly * ey + lz * ez
        dist[s] = d
