"""Point-light shading geometry: cosines and inverse-square falloff per sample."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.shading_kernel import light_terms


@dataclass(frozen=True)
class LightGeometry:
    """Per-sample geometry of one point light and one viewer.

    ``cos_i`` (S,) cosine between normal and direction to the light, ``cos_o`` (S,) between
    normal and direction to the viewer, ``cos_io`` (S,) between the two directions, ``dist``
    (S,) light distance in metres.
    """

    cos_i: np.ndarray
    cos_o: np.ndarray
    cos_io: np.ndarray
    dist: np.ndarray

    @classmethod
    def of(
        cls, point: np.ndarray, normal: np.ndarray, eye: np.ndarray, light: np.ndarray
    ) -> LightGeometry:
        """Geometry of samples at ``point`` (S, 3) with unit ``normal`` (S, 3), viewer at
        ``eye`` (3,) and light at ``light`` (3,), all in metres."""
        s = len(point)
        cos_i, cos_o, cos_io, dist = (np.empty(s) for _ in range(4))
        light_terms(np.ascontiguousarray(point, dtype=np.float64),
                    np.ascontiguousarray(normal, dtype=np.float64),
                    np.asarray(eye, dtype=np.float64), np.asarray(light, dtype=np.float64),
                    cos_i, cos_o, cos_io, dist)
        return cls(cos_i, cos_o, cos_io, dist)

    def irradiance_factor(self) -> np.ndarray:
        """cos(theta_i) / d^2 (S,), clamped at 0 behind the surface; times W/sr gives W/m^2."""
        lit = (self.cos_i > 0) & (self.cos_o > 0)
        return np.where(lit, self.cos_i / self.dist**2, 0.0)
