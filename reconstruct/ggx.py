"""A microfacet BRDF: GGX distribution, separable Smith shadowing, Schlick Fresnel.

    f(u, v) = diffuse / pi + D(h) G1(u) G1(v) F(u . h) / (4 u_z v_z)

``u`` is the unit direction to the light, ``v`` to the viewer, ``h`` their half vector; all are
expressed through the cosines ``u_z``, ``v_z`` and ``u . v`` (the model is isotropic).
The reconstruction does not fit this model: it exists for model-mismatch tests. Units: 1/sr.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Ggx:
    """GGX parameters broadcastable over ``...``: ``diffuse`` (..., 3) albedo,
    ``f0`` (..., 3) Fresnel reflectance at normal incidence, ``alpha`` (...) roughness."""

    diffuse: np.ndarray
    f0: np.ndarray
    alpha: np.ndarray

    def eval(self, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray) -> np.ndarray:
        """BRDF value (..., 3) in 1/sr for cosines of shape (...); 0 below the horizon."""
        a2 = self.alpha**2
        half_len = np.sqrt(np.maximum(2.0 + 2.0 * cos_io, 1e-12))
        cos_h = (cos_i + cos_o) / half_len
        cos_d = half_len / 2.0
        d = a2 / (np.pi * (cos_h**2 * (a2 - 1.0) + 1.0) ** 2)

        def g1(c: np.ndarray) -> np.ndarray:
            c = np.maximum(c, 1e-12)
            return 2.0 * c / (c + np.sqrt(a2 + (1.0 - a2) * c**2))

        fresnel = self.f0 + (1.0 - self.f0) * ((1.0 - cos_d) ** 5)[..., None]
        above = (cos_i > 0) & (cos_o > 0)
        denom = 4.0 * np.maximum(cos_i * cos_o, 1e-12)
        spec = np.where(above, d * g1(cos_i) * g1(cos_o) / denom, 0.0)
        return self.diffuse / np.pi + fresnel * spec[..., None]
