"""Point-light shading geometry: directions, cosines and inverse-square falloff per sample."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.rows import row_norms


@dataclass(frozen=True)
class LightGeometry:
    """Per-sample geometry of one point light and one viewer.

    ``cos_i`` (S,) cosine between normal and direction to the light, ``cos_o`` (S,) between
    normal and direction to the viewer, ``cos_io`` (S,) between the two directions, ``dist``
    (S,) light distance in metres, ``to_light`` and ``to_eye`` (S, 3) unit directions.
    """

    cos_i: np.ndarray
    cos_o: np.ndarray
    cos_io: np.ndarray
    dist: np.ndarray
    to_light: np.ndarray
    to_eye: np.ndarray

    @classmethod
    def of(
        cls, point: np.ndarray, normal: np.ndarray, eye: np.ndarray, light: np.ndarray
    ) -> LightGeometry:
        """Geometry of samples at ``point`` (S, 3) with unit ``normal`` (S, 3)."""
        to_light = light - point
        dist = row_norms(to_light)
        to_light /= dist[:, None]
        to_eye = eye - point
        to_eye /= row_norms(to_eye)[:, None]
        return cls(
            cos_i=np.einsum("ij,ij->i", normal, to_light),
            cos_o=np.einsum("ij,ij->i", normal, to_eye),
            cos_io=np.einsum("ij,ij->i", to_light, to_eye),
            dist=dist,
            to_light=to_light,
            to_eye=to_eye,
        )

    def irradiance_factor(self) -> np.ndarray:
        """cos(theta_i) / d^2 (S,), clamped at 0 behind the surface; times W/sr gives W/m^2."""
        lit = (self.cos_i > 0) & (self.cos_o > 0)
        return np.where(lit, self.cos_i / self.dist**2, 0.0)
