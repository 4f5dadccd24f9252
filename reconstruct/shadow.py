"""Cast shadows of a point light from a depth map rendered at the light's position."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from reconstruct.camera import look_at
from reconstruct.rasterize import Rasterizer


@dataclass(frozen=True)
class ShadowMap:
    """Linear depth seen from a light, with the pinhole that produced it.

    ``depth`` (N, N) camera z in metres (0: nothing), ``K`` 3x3, ``light_from_world`` 4x4,
    ``texel_m`` the size of a texel at unit distance (radians), ``bias_m`` a constant depth
    bias in metres.
    """

    depth: np.ndarray
    K: np.ndarray
    light_from_world: np.ndarray
    texel_rad: float
    bias_m: float

    @classmethod
    def render(
        cls, rasterizer: Rasterizer, light: np.ndarray, centre: np.ndarray, radius: float,
        size: int, bias_m: float, poses: list[np.ndarray] | None = None,
    ) -> ShadowMap:
        """Depth map from ``light`` (3,) covering the sphere (``centre``, ``radius``) in metres.

        The light must be outside that sphere (REFERENCE: no point-light shadow in pyrender).
        """
        dist = np.linalg.norm(centre - light)
        if dist <= radius:
            raise ValueError(f"light at {light} lies inside the shadow-casting sphere")
        half = np.arcsin(radius / dist) * 1.02
        f = (size / 2) / np.tan(half)
        K = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1.0]])
        up = np.array([0.0, 0.0, 1.0])
        if abs(np.dot((centre - light) / dist, up)) > 0.99:
            up = np.array([0.0, 1.0, 0.0])
        pose = look_at(light, centre, up)
        znear = max(dist - radius * 1.1, 1e-3)
        depth = rasterizer.depth(K, pose, size, size, poses, znear=znear, zfar=dist + radius * 2)
        return cls(depth, K, pose, 1.0 / f, bias_m)

    def visibility(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Fraction (S,) in [0, 1] of the light reaching ``points`` (S, 3), with 2x2 filtering.

        The depth bias grows with the slope of the surface as seen from the light, so lit
        surfaces do not shadow themselves. Points outside the map's cone count as lit.
        """
        points = np.ascontiguousarray(points, dtype=np.float64)
        normals = np.ascontiguousarray(normals, dtype=np.float64)
        lit = np.empty(len(points))
        _visibility(np.ascontiguousarray(self.depth, dtype=np.float32), self.K,
                    np.ascontiguousarray(self.light_from_world, dtype=np.float64),
                    float(self.texel_rad), float(self.bias_m), points, normals, lit)
        return lit


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _visibility(depth: np.ndarray, K: np.ndarray, pose: np.ndarray, texel_rad: float,
                bias_m: float, points: np.ndarray, normals: np.ndarray,
                lit: np.ndarray) -> None:
    size = depth.shape[0]
    for s in range(points.shape[0]):
        x, y, w = points[s, 0], points[s, 1], points[s, 2]
        px = pose[0, 0] * x + pose[0, 1] * y + pose[0, 2] * w + pose[0, 3]
        py = pose[1, 0] * x + pose[1, 1] * y + pose[1, 2] * w + pose[1, 3]
        z = pose[2, 0] * x + pose[2, 1] * y + pose[2, 2] * w + pose[2, 3]
        x, y, w = normals[s, 0], normals[s, 1], normals[s, 2]
        mx = pose[0, 0] * x + pose[0, 1] * y + pose[0, 2] * w
        my = pose[1, 0] * x + pose[1, 1] * y + pose[1, 2] * w
        mz = pose[2, 0] * x + pose[2, 1] * y + pose[2, 2] * w
        if not z > 0:
            lit[s] = 1.0  # behind the light: beyond the map's cone
            continue
        u = K[0, 0] * px / z + K[0, 2]
        v = K[1, 1] * py / z + K[1, 2]
        if u < 0 or v < 0 or u > size - 1 or v > size - 1:
            lit[s] = 1.0  # beyond the map's cone: nothing in the covered sphere occludes
            continue
        cos = abs(px * mx + py * my + z * mz) / np.sqrt(px * px + py * py + z * z)
        cos = min(max(cos, 0.05), 1.0)
        bias = bias_m + 2.0 * z * texel_rad * np.sqrt(1 - cos * cos) / cos
        u0, v0 = int(np.floor(u)), int(np.floor(v))
        fu, fv = u - u0, v - v0
        total = 0.0
        for du in range(2):
            for dv in range(2):
                uu, vv = min(u0 + du, size - 1), min(v0 + dv, size - 1)
                d = depth[vv, uu]
                if d == 0 or z <= d + bias:
                    total += (fu if du else 1 - fu) * (fv if dv else 1 - fv)
        lit[s] = total
