"""The isotropic Lafortune BRDF with a diffuse term and K lobes, per RGB channel.

    f(u, v) = rho_d / pi + sum_k max(0, Cxy_k (u_x v_x + u_y v_y) + Cz_k u_z v_z) ^ N_k

with ``u`` the unit direction to the light and ``v`` to the viewer in the local frame whose z
is the surface normal. Isotropy (Cx = Cy) lets everything be written with the three cosines
``u_z``, ``v_z`` and ``u . v``, so no tangent frame is needed. ``rho_d`` is the diffuse albedo
(the seed's rho_d times pi). Units: 1/sr.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Lafortune:
    """Lafortune parameters, broadcastable over any leading shape ``...``.

    ``rho_d`` (..., 3) diffuse albedo, ``cxy`` and ``cz`` (..., K, 3) lobe coefficients,
    ``n`` (..., K) lobe exponents (shared by the channels).
    """

    rho_d: np.ndarray
    cxy: np.ndarray
    cz: np.ndarray
    n: np.ndarray

    def lobe_bases(self, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray) -> np.ndarray:
        """The lobe bases Cxy (u.v - uz vz) + Cz uz vz, shape (..., K, 3), before clamping."""
        zz = (cos_i * cos_o)[..., None, None]
        xy = cos_io[..., None, None] - zz
        return self.cxy * xy + self.cz * zz

    def eval(self, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray) -> np.ndarray:
        """BRDF value (..., 3) in 1/sr for cosines of shape (...)."""
        base = np.maximum(self.lobe_bases(cos_i, cos_o, cos_io), 0.0)
        lobes = base ** self.n[..., None]
        return self.rho_d / np.pi + lobes.sum(axis=-2)
