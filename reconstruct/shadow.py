"""Cast shadows of a point light from a depth map rendered at the light's position."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.camera import look_at, transform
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
        p = transform(self.light_from_world, points)
        z = p[:, 2]
        u = self.K[0, 0] * p[:, 0] / z + self.K[0, 2]
        v = self.K[1, 1] * p[:, 1] / z + self.K[1, 2]
        to_light = -p / np.linalg.norm(p, axis=1, keepdims=True)
        n_light = normals @ self.light_from_world[:3, :3].T
        cos = np.clip(np.abs(np.einsum("ij,ij->i", to_light, n_light)), 0.05, 1.0)
        bias = self.bias_m + 2.0 * z * self.texel_rad * np.sqrt(1 - cos**2) / cos
        size = self.depth.shape[0]
        u0, v0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        fu, fv = u - u0, v - v0
        outside = (u < 0) | (v < 0) | (u > size - 1) | (v > size - 1) | (z <= 0)
        lit = np.zeros(len(points))
        for du, dv, w in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)),
                          (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
            uu, vv = np.clip(u0 + du, 0, size - 1), np.clip(v0 + dv, 0, size - 1)
            d = self.depth[vv, uu]
            lit += w * ((d == 0) | (z <= d + bias))
        lit[outside] = 1.0  # beyond the map's cone: nothing in the covered sphere occludes
        return lit
