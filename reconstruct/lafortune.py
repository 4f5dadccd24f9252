"""The isotropic Lafortune BRDF with a diffuse term and K lobes, per RGB channel.

    f(u, v) = rho_d / pi + sum_k max(0, Cxy_k (u_x v_x + u_y v_y) + Cz_k u_z v_z) ^ N_k

with ``u`` the unit direction to the light and ``v`` to the viewer in the local frame whose z
is the surface normal. Isotropy (Cx = Cy) lets everything be written with the three cosines
``u_z``, ``v_z`` and ``u . v``, so no tangent frame is needed. ``rho_d`` is the diffuse albedo
(the seed's rho_d times pi). Units: 1/sr.

A fitted BRDF is a parameter vector (:func:`n_params`): ``rho_d`` (3), then per lobe ``Cxy``
(3), ``Cz`` (3) and ``N`` (3): every parameter per channel, as in the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EXPONENT_FLOOR = 1.0  # below 1 a lobe's derivative is unbounded where its base reaches 0


def n_params(lobes: int) -> int:
    """Length of a parameter vector with ``lobes`` lobes."""
    return 3 + 9 * lobes


@dataclass(frozen=True)
class Lafortune:
    """Lafortune parameters, broadcastable over any leading shape ``...``.

    ``rho_d`` (..., 3) diffuse albedo, ``cxy`` and ``cz`` (..., K, 3) lobe coefficients,
    ``n`` the lobe exponents: (..., K) shared by the channels or (..., K, 3) per channel.
    """

    rho_d: np.ndarray
    cxy: np.ndarray
    cz: np.ndarray
    n: np.ndarray

    @classmethod
    def from_vector(cls, a: np.ndarray) -> Lafortune:
        """The BRDF(s) of parameter vectors ``a`` (..., 3 + 9K) (per-channel exponents)."""
        a = np.asarray(a, dtype=np.float64)
        lobes = (a.shape[-1] - 3) // 9
        if a.shape[-1] != n_params(lobes):
            raise ValueError(f"a Lafortune vector has 3 + 9K entries, found {a.shape[-1]}")
        per_lobe = a[..., 3:].reshape(*a.shape[:-1], lobes, 3, 3)
        return cls(a[..., :3], per_lobe[..., 0, :], per_lobe[..., 1, :], per_lobe[..., 2, :])

    def to_vector(self) -> np.ndarray:
        """Parameter vector(s) (..., 3 + 9K); shared exponents are repeated per channel."""
        n = self.n if self.n.ndim == self.cxy.ndim else np.repeat(self.n[..., None], 3, -1)
        lobes = np.stack(np.broadcast_arrays(self.cxy, self.cz, n), axis=-2)
        return np.concatenate([self.rho_d, lobes.reshape(*lobes.shape[:-3], -1)], axis=-1)

    def _exponents(self) -> np.ndarray:
        return self.n if self.n.ndim == self.cxy.ndim else self.n[..., None]

    def lobe_bases(self, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray) -> np.ndarray:
        """The lobe bases Cxy (u.v - uz vz) + Cz uz vz, shape (..., K, 3), before clamping."""
        zz = (cos_i * cos_o)[..., None, None]
        xy = cos_io[..., None, None] - zz
        return self.cxy * xy + self.cz * zz

    def eval(self, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray) -> np.ndarray:
        """BRDF value (..., 3) in 1/sr for cosines of shape (...)."""
        base = np.maximum(self.lobe_bases(cos_i, cos_o, cos_io), 0.0)
        lobes = base ** self._exponents()
        return self.rho_d / np.pi + lobes.sum(axis=-2)


def reflectance(a: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
                cos_io: np.ndarray) -> np.ndarray:
    """``f_r cos(theta_i)`` (S, 3) in 1/sr of one parameter vector ``a`` (P,) at cosines (S,).

    The plain evaluation, without derivatives: the baseline of ``bench/fit.py``.
    """
    lobes = (len(a) - 3) // 9
    zz = cos_i * cos_o
    xy = cos_io - zz
    out = np.broadcast_to(a[:3] / np.pi, (len(cos_i), 3)).copy()
    for k in range(lobes):
        cxy, cz, n = a[3 + 9 * k: 6 + 9 * k], a[6 + 9 * k: 9 + 9 * k], a[9 + 9 * k: 12 + 9 * k]
        base = np.multiply.outer(xy, cxy)
        base += np.multiply.outer(zz, cz)
        np.maximum(base, 0.0, out=base)
        out += base ** n
    out *= cos_i[:, None]
    return out


def reflectance_jacobian(a: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
                         cos_io: np.ndarray, jac: np.ndarray,
                         scale: np.ndarray | None = None) -> np.ndarray:
    """``f_r cos(theta_i)`` (S, 3) of ``a`` (P,), and its derivatives written into ``jac``.

    ``jac`` (S, 3, P) receives d value[s, c] / d a[p]; channel c depends only on its own
    entries of ``a``, so the other entries are set to zero. A lobe whose base is not positive
    contributes nothing and has zero derivatives (the clamp's subgradient). ``scale`` (S, 3)
    multiplies values and derivatives (residual weights).
    """
    s = len(cos_i)
    p = len(a)
    lobes = (p - 3) // 9
    zz = cos_i * cos_o
    xy = cos_io - zz
    flat = jac.reshape(s, 3 * p)
    flat[...] = 0.0

    def entries(first: int) -> np.ndarray:  # d channel c / d a[first + c], c = 0, 1, 2
        return flat[:, first: first + 2 * (p + 1) + 1: p + 1]

    wc = np.broadcast_to(cos_i[:, None], (s, 3)) if scale is None else scale * cos_i[:, None]
    out = np.broadcast_to(a[:3] / np.pi, (s, 3)).copy()
    entries(0)[...] = wc / np.pi
    for k in range(lobes):
        o = 3 + 9 * k
        cxy, cz, n = a[o: o + 3], a[o + 3: o + 6], a[o + 6: o + 9]
        base = np.multiply.outer(xy, cxy)
        base += np.multiply.outer(zz, cz)
        np.maximum(base, 1e-300, out=base)
        log_base = np.log(base)
        lobe = np.exp(log_base * n)
        out += lobe
        lobe *= wc
        np.multiply(lobe, log_base, out=entries(o + 6))
        lobe *= n
        lobe /= base
        np.multiply(lobe, xy[:, None], out=entries(o))
        np.multiply(lobe, zz[:, None], out=entries(o + 3))
    out *= wc
    return out
