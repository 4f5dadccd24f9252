"""The ground-truth SVBRDF of the object: material regions and smooth variation within them.

Everything is a closed-form function of the object-frame position ``p`` (metres), written into
the truth so that other tools can evaluate it (``docs/formats.md``, "materials"):

- wave field ``w(p) = mean_k sin(omega_k . p + phi_k)`` with ``omega_k`` in rad/m, in [-1, 1];
- region of ``p``: the number of ``region_thresholds`` below ``w_region(p)`` (the thresholds
  are quantiles of ``w_region`` over the mesh vertices, so the M regions are bands of similar
  area; material 0 everywhere when M = 1);
- diffuse albedo ``rho(p) = clip(rho * (1 + v * w_diffuse[m](p)), 0, 1)``;
- Lafortune exponents ``N(p) = N * (1 + v * w_specular[m](p))``, GGX roughness
  ``alpha(p) = alpha * (1 + v * w_specular[m](p))``; other parameters are constant,

with ``v`` the material's ``variation``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.ggx import Ggx
from reconstruct.lafortune import Lafortune
from sim.scene_config import Material

WAVES = 3


@dataclass(frozen=True)
class Waves:
    """A smooth scalar field: ``omega`` (K, 3) in rad/m, ``phase`` (K,) in rad."""

    omega: np.ndarray
    phase: np.ndarray

    @classmethod
    def random(cls, rng: np.random.Generator, wavelength_m: float) -> Waves:
        """K waves of random direction with wavelengths around ``wavelength_m``."""
        direction = rng.normal(size=(WAVES, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        k = 2 * np.pi / (wavelength_m * rng.uniform(0.7, 1.4, size=(WAVES, 1)))
        return cls(direction * k, rng.uniform(0, 2 * np.pi, size=WAVES))

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """Field values (S,) in [-1, 1] at points (S, 3)."""
        return np.sin(p @ self.omega.T + self.phase).mean(axis=1)

    def to_json(self) -> dict:
        """JSON form: ``{"omega_rad_per_m": [[x, y, z], ...], "phase_rad": [...]}``."""
        return {"omega_rad_per_m": self.omega.tolist(), "phase_rad": self.phase.tolist()}


@dataclass(frozen=True)
class MaterialField:
    """Material regions and parameters at any point of the object: one wave field that cuts
    the surface into regions at ``region_thresholds``, and per material one field for its
    diffuse and one for its specular variation."""

    materials: list[Material]
    region_waves: Waves
    region_thresholds: list[float]
    diffuse_waves: list[Waves]
    specular_waves: list[Waves]

    @classmethod
    def random(cls, materials: list[Material], vertices: np.ndarray, seed: int) -> MaterialField:
        """Seeded fields with features about the size of the object (``vertices`` (V, 3))."""
        rng = np.random.default_rng(seed)
        size = float(np.ptp(vertices, axis=0).max())
        region = Waves.random(rng, size * 1.2)
        quantiles = np.arange(1, len(materials)) / len(materials)
        thresholds = np.quantile(region(vertices), quantiles).tolist()
        return cls(
            materials,
            region,
            thresholds,
            [Waves.random(rng, size * 0.6) for _ in materials],
            [Waves.random(rng, size * 0.6) for _ in materials],
        )

    @classmethod
    def from_json(cls, data: dict) -> MaterialField:
        """Inverse of :meth:`to_json`."""

        def waves(items: list[dict]) -> list[Waves]:
            return [Waves(np.array(w["omega_rad_per_m"]), np.array(w["phase_rad"]))
                    for w in items]

        return cls(
            [Material.model_validate(m) for m in data["materials"]],
            waves([data["region_waves"]])[0],
            list(data["region_thresholds"]),
            waves(data["diffuse_waves"]),
            waves(data["specular_waves"]),
        )

    def region(self, p: np.ndarray) -> np.ndarray:
        """Material index (S,) of object-frame points (S, 3)."""
        return np.searchsorted(np.asarray(self.region_thresholds), self.region_waves(p))

    def params(self, m: int, p: np.ndarray) -> Lafortune | Ggx:
        """The BRDF parameters of material ``m`` at points (S, 3)."""
        mat = self.materials[m]
        v = mat.variation
        rho = np.clip(np.asarray(mat.diffuse) * (1 + v * self.diffuse_waves[m](p))[:, None], 0, 1)
        spec = 1 + v * self.specular_waves[m](p)
        if mat.family == "lafortune":
            cxy = np.array([lobe.cxy for lobe in mat.lobes])
            cz = np.array([lobe.cz for lobe in mat.lobes])
            n = np.array([lobe.n for lobe in mat.lobes])
            s = len(p)
            return Lafortune(
                rho_d=rho,
                cxy=np.broadcast_to(cxy, (s, *cxy.shape)),
                cz=np.broadcast_to(cz, (s, *cz.shape)),
                n=n[None, :] * spec[:, None],
            )
        return Ggx(
            diffuse=rho,
            f0=np.broadcast_to(np.asarray(mat.specular), (len(p), 3)),
            alpha=mat.roughness * spec,
        )

    def brdf(
        self, p: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray
    ) -> np.ndarray:
        """BRDF values (S, 3) in 1/sr at points (S, 3) for the given cosines (S,)."""
        out = np.zeros((len(p), 3))
        region = self.region(p)
        for m in range(len(self.materials)):
            idx = np.nonzero(region == m)[0]
            if len(idx):
                out[idx] = self.params(m, p[idx]).eval(cos_i[idx], cos_o[idx], cos_io[idx])
        return out

    def to_json(self) -> dict:
        """Everything needed to evaluate the field, as in the module docstring."""
        return {
            "materials": [m.model_dump(mode="json") for m in self.materials],
            "region_waves": self.region_waves.to_json(),
            "region_thresholds": list(self.region_thresholds),
            "diffuse_waves": [w.to_json() for w in self.diffuse_waves],
            "specular_waves": [w.to_json() for w in self.specular_waves],
        }
