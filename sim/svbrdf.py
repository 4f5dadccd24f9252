"""The ground-truth SVBRDF of the object: material regions and smooth variation within them.

Everything is a closed-form function of the object-frame position ``p`` (metres), written into
the truth so that other tools can evaluate it (``docs/formats.md``, "materials"):

- wave field ``w(p) = mean_k sin(omega_k . p + phi_k)`` with ``omega_k`` in rad/m, in [-1, 1];
- region of ``p`` without layers: the number of ``region_thresholds`` below ``w_region(p)``
  (the thresholds are quantiles of ``w_region`` over the mesh vertices, so the M regions are
  bands of similar area; material 0 everywhere when M = 1);
- region of ``p`` with layers: material 0, then each layer in order paints its material where
  its value ``g(p)`` exceeds its ``threshold`` (chosen so that the pattern covers the layer's
  share of the surface's area): ``patches`` ``g = w(p)`` of the layer's own waves,
  ``stripes`` ``g = cos(omega . p + phi)``, ``spots`` ``g = -min_k |p - c_k|`` (islands
  round points ``c_k`` of the surface, spread apart), ``cap`` ``g = d . p``;
- diffuse albedo ``rho(p) = clip(rho * (1 + v * w_diffuse[m](p)), 0, 1)``;
- Lafortune exponents ``N(p) = N * (1 + v * w_specular[m](p))``, GGX roughness
  ``alpha(p) = alpha * (1 + v * w_specular[m](p))``; other parameters are constant,

with ``v`` the material's ``variation``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from reconstruct.ggx import Ggx
from reconstruct.lafortune import Lafortune
from sim.scene_config import Layer, Material

WAVES = 3
LAYER_STREAM = 7727  # the layers' random stream: the bands' draws stay those of earlier scenes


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
class PaintedLayer:
    """A layer of :class:`MaterialField`: material ``material`` where ``g(p) > threshold``.
    ``pattern`` picks ``g`` (module docstring); ``waves`` (patches), ``omega`` (3,) rad/m and
    ``phase`` rad (stripes), ``centres`` (K, 3) m (spots), ``direction`` (3,) (cap)."""

    material: int
    pattern: str
    threshold: float
    waves: Waves | None = None
    omega: np.ndarray | None = None
    phase: float = 0.0
    centres: np.ndarray | None = None
    direction: np.ndarray | None = None

    def value(self, p: np.ndarray) -> np.ndarray:
        """``g`` (S,) at points (S, 3)."""
        if self.pattern == "patches":
            return self.waves(p)
        if self.pattern == "stripes":
            return np.cos(p @ self.omega + self.phase)
        if self.pattern == "spots":
            from scipy.spatial import cKDTree

            return -cKDTree(self.centres).query(p)[0]
        return p @ self.direction

    @classmethod
    def make(cls, layer: Layer, points: np.ndarray, weights: np.ndarray, size: float,
             rng: np.random.Generator) -> PaintedLayer:
        """The painted form of config ``layer`` on a surface sampled at ``points`` (S, 3)
        with area ``weights`` (S,), ``size`` m across."""
        direction = _unit(rng.normal(size=3) if layer.direction is None else layer.direction)
        kwargs: dict = {}
        if layer.pattern == "patches":
            kwargs["waves"] = Waves.random(rng, size * 0.8)
        elif layer.pattern == "stripes":
            kwargs["omega"] = direction * 2 * np.pi / layer.wavelength_m
            kwargs["phase"] = float(rng.uniform(0, 2 * np.pi))
        elif layer.pattern == "spots":
            kwargs["centres"] = _spread(points, weights, layer.count, rng)
        else:
            kwargs["direction"] = direction
        shape = cls(layer.material, layer.pattern, 0.0, **kwargs)
        return replace(shape, threshold=_weighted_quantile(shape.value(points), weights,
                                                           1.0 - layer.area))

    def to_json(self) -> dict:
        """JSON form: ``material``, ``pattern``, ``threshold`` and the pattern's own keys
        (``waves``; ``omega_rad_per_m`` and ``phase_rad``; ``centres_m``; ``direction``)."""
        out: dict = {"material": self.material, "pattern": self.pattern,
                     "threshold": self.threshold}
        if self.waves is not None:
            out["waves"] = self.waves.to_json()
        if self.omega is not None:
            out.update(omega_rad_per_m=self.omega.tolist(), phase_rad=self.phase)
        if self.centres is not None:
            out["centres_m"] = self.centres.tolist()
        if self.direction is not None:
            out["direction"] = self.direction.tolist()
        return out

    @classmethod
    def from_json(cls, data: dict) -> PaintedLayer:
        """Inverse of :meth:`to_json`."""
        waves = data.get("waves")
        arr = {key: np.asarray(data[name]) for key, name in (
            ("omega", "omega_rad_per_m"), ("centres", "centres_m"), ("direction", "direction"))
            if name in data}
        return cls(int(data["material"]), str(data["pattern"]), float(data["threshold"]),
                   waves=None if waves is None else Waves(np.array(waves["omega_rad_per_m"]),
                                                          np.array(waves["phase_rad"])),
                   phase=float(data.get("phase_rad", 0.0)), **arr)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, q * cumulative[-1])])


def _spread(points: np.ndarray, weights: np.ndarray, count: int,
            rng: np.random.Generator) -> np.ndarray:
    """``count`` points (count, 3) of ``points``, each the farthest from those before it among
    a random area-weighted draw (the first one drawn at random)."""
    pool = points[rng.choice(len(points), size=min(len(points), 4096), p=weights / weights.sum())]
    chosen = [pool[0]]
    nearest = np.linalg.norm(pool - pool[0], axis=1)
    for _ in range(count - 1):
        chosen.append(pool[int(np.argmax(nearest))])
        nearest = np.minimum(nearest, np.linalg.norm(pool - chosen[-1], axis=1))
    return np.asarray(chosen)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each vertex's share (V,) of the area of its faces (a third of each), m^2."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    out = np.zeros(len(vertices))
    np.add.at(out, faces.ravel(), np.repeat(area / 3.0, 3))
    return out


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
    layers: tuple[PaintedLayer, ...] = ()

    @classmethod
    def random(cls, materials: list[Material], vertices: np.ndarray, seed: int,
               layers: list[Layer] | None = None, faces: np.ndarray | None = None
               ) -> MaterialField:
        """Seeded fields with features about the size of the object (``vertices`` (V, 3));
        with ``layers`` (which need the mesh's ``faces`` (F, 3) for their areas) the regions
        are painted, else bands."""
        rng = np.random.default_rng(seed)
        size = float(np.ptp(vertices, axis=0).max())
        region = Waves.random(rng, size * 1.2)
        painted: tuple[PaintedLayer, ...] = ()
        if layers:
            if faces is None:
                raise ValueError("painted layers need the mesh's faces")
            weights = vertex_areas(np.asarray(vertices, dtype=np.float64), np.asarray(faces))
            painted = tuple(
                PaintedLayer.make(layer, vertices, weights, size,
                                  np.random.default_rng([seed, LAYER_STREAM, k]))
                for k, layer in enumerate(layers))
            thresholds = []
        else:
            quantiles = np.arange(1, len(materials)) / len(materials)
            thresholds = np.quantile(region(vertices), quantiles).tolist()
        return cls(
            materials,
            region,
            thresholds,
            [Waves.random(rng, size * 0.6) for _ in materials],
            [Waves.random(rng, size * 0.6) for _ in materials],
            painted,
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
            tuple(PaintedLayer.from_json(layer) for layer in data.get("layers", [])),
        )

    def region(self, p: np.ndarray) -> np.ndarray:
        """Material index (S,) of object-frame points (S, 3)."""
        out = np.searchsorted(np.asarray(self.region_thresholds), self.region_waves(p))
        for layer in self.layers:
            out[layer.value(p) > layer.threshold] = layer.material
        return out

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
            "layers": [layer.to_json() for layer in self.layers],
        }
