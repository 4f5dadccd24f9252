"""Texture maps of a reconstruction: a UV atlas (xatlas), per-texel surface points, and the
maps of cluster membership, basis weights, diffuse albedo and lobe parameters.

Texel (row, col) of a ``size`` x ``size`` map covers u in [col, col + 1) / size and v in
[size - 1 - row, size - row) / size: row 0 is the top of the image (v = 1), as image files
and glTF have it. A texel takes the data of the nearest lumitexel on the surface; a texel
whose nearest lumitexel lies farther than ``GAP`` times the lumitexels' typical spacing (a
part of the mesh no view covered) is unknown: cluster -1, ``known`` 0, and magenta in the
base-colour image, never a silent black.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from reconstruct.lafortune import Lafortune
from reconstruct.picture import srgb8
from reconstruct.rasterize import Part, Rasterizer

GAP = 3.0
FILL = 0.5  # share of the map the charts take before their borders and packing
GUTTER_TEXELS = 2
UNKNOWN_RGB = (1.0, 0.0, 1.0)


@dataclass(frozen=True)
class Atlas:
    """A UV parametrization: ``vmapping`` (V',) original vertex of each atlas vertex,
    ``faces`` (F, 3) atlas vertex indices (same face order as the mesh), ``uv`` (V', 2) in
    [0, 1] (OpenGL convention: v up)."""

    vmapping: np.ndarray
    faces: np.ndarray
    uv: np.ndarray

    @classmethod
    def of(cls, mesh: trimesh.Trimesh, size: int) -> Atlas:
        """Charts and packing by xatlas, scaled for a ``size`` x ``size`` map: the charts
        take ``FILL`` of its texels. Left to itself xatlas scales by the mesh's unit (1024
        texels per metre here) and keeps a texel's border around every chart at that scale:
        on a 0.5 mm scan's 10 000 charts the borders took four fifths of the map. The charts
        are grown once, without xatlas's refining iteration: on the angels' 319 357 faces
        that halves its 33 s, for 12 666 charts against 12 603 and the same 82% of the
        atlas used (decision 0031)."""
        import xatlas

        atlas = xatlas.Atlas()
        atlas.add_mesh(np.asarray(mesh.vertices, dtype=np.float32),
                       np.asarray(mesh.faces, dtype=np.uint32))
        charts = xatlas.ChartOptions()
        charts.max_iterations = 0
        pack = xatlas.PackOptions()
        pack.texels_per_unit = float(np.sqrt(FILL * size**2 / max(float(mesh.area), 1e-300)))
        atlas.generate(chart_options=charts, pack_options=pack)
        vmapping, faces, uv = atlas[0]
        return cls(vmapping.astype(np.int64), faces.astype(np.int64), uv.astype(np.float64))


@dataclass(frozen=True)
class Texels:
    """The texels that lie on the mesh: flat ``index`` (N,) into the map (row * size +
    col), ``face`` (N,) and ``bary`` (N, 3) on the mesh, ``point`` (N, 3) object frame."""

    size: int
    index: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    point: np.ndarray


def texels(mesh: trimesh.Trimesh, atlas: Atlas, size: int) -> Texels:
    """Rasterize the atlas: which face (and where in it) each texel centre lies on."""
    uv = atlas.uv
    plane = np.c_[uv[:, 0] * size, (1.0 - uv[:, 1]) * size, np.ones(len(uv))]
    raster = Rasterizer([Part(plane, atlas.faces)])
    K = np.array([[1.0, 0, -0.5], [0, 1.0, -0.5], [0, 0, 1]])  # texel centres at integers
    ids = raster.face_ids(K, np.eye(4), size, size, znear=0.5, zfar=2.0).ravel()
    index = np.nonzero(ids >= 0)[0]
    face = ids[index]
    row, col = np.divmod(index, size)
    p = np.c_[col + 0.5, row + 0.5]
    tri = plane[atlas.faces[face]][:, :, :2]
    e1, e2, d = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], p - tri[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    det = np.where(np.abs(det) < 1e-15, 1e-15, det)
    b1 = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
    b2 = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
    bary = np.clip(np.c_[1 - b1 - b2, b1, b2], 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[face]]
    return Texels(size, index, face, bary, np.einsum("nk,nkj->nj", bary, corners))


def nearest_lumitexel(positions: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The nearest of lumitexels at ``positions`` (L, 3) to each point (N, 3), -1 where it
    is farther than ``GAP`` times their median spacing."""
    from scipy.spatial import cKDTree

    tree = cKDTree(positions)
    spacing = np.median(tree.query(positions[:: max(1, len(positions) // 20000)], k=2)[0][:, 1])
    dist, nearest = tree.query(points, k=1)
    return np.where(dist <= GAP * spacing, nearest, -1)


def _dilate(image: np.ndarray, known: np.ndarray, steps: int) -> np.ndarray:
    """Grow the values of ``known`` texels (H, W) by ``steps`` texels into unknown ones (a
    gutter, so that filtering at chart borders does not pull in the background)."""
    out, have = image.copy(), known.copy()
    for _ in range(steps):
        grown = have.copy()
        for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
            src = np.roll(have, shift, axis=axis)
            take = src & ~grown
            out[take] = np.roll(out, shift, axis=axis)[take]
            grown |= take
        have = grown
    return out


def texture_maps(t: Texels, lumitexel_of: np.ndarray, labels: np.ndarray,
                 weights: np.ndarray, bases: np.ndarray) -> dict[str, np.ndarray]:
    """Per texel maps (size, size[, k]): ``cluster`` (-1 unknown or off the mesh), ``known``,
    ``weights`` (B), ``diffuse`` (RGB albedo: sum_k t_k rho_k), ``cxy``, ``cz``, ``n``
    (RGB, the first lobe's parameters of the basis averaged with the weights: an
    approximation for viewers; the exact BRDF is the weighted sum in ``bases.json``)."""
    size = t.size
    lum = lumitexel_of
    cluster = np.where(lum >= 0, labels[np.maximum(lum, 0)], -1)
    known = cluster >= 0
    k = np.nonzero(known)[0]
    w = weights[lum[k]].astype(np.float64)
    basis = Lafortune.from_vector(bases[cluster[k]])  # fields (n, B, ...)
    total = np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    fields = {
        "diffuse": np.einsum("nb,nbc->nc", w, basis.rho_d),
        "cxy": np.einsum("nb,nbc->nc", w, basis.cxy[:, :, 0]) / total,
        "cz": np.einsum("nb,nbc->nc", w, basis.cz[:, :, 0]) / total,
        "n": np.einsum("nb,nbc->nc", w, basis.n[:, :, 0]) / total,
        "weights": w,
    }
    maps: dict[str, np.ndarray] = {}
    on_mesh = np.zeros(size * size, dtype=bool)
    on_mesh[t.index[k]] = True
    for name, values in fields.items():
        image = np.zeros((size * size, values.shape[1]))
        image[t.index[k]] = values
        maps[name] = _dilate(image.reshape(size, size, -1), on_mesh.reshape(size, size),
                             GUTTER_TEXELS).astype(np.float32)
    cl = np.full(size * size, -1.0)
    cl[t.index] = cluster
    maps["cluster"] = cl.reshape(size, size).astype(np.float32)
    kn = np.zeros(size * size)
    kn[t.index[k]] = 1.0
    maps["known"] = kn.reshape(size, size).astype(np.float32)
    unknown = np.zeros(size * size, dtype=bool)
    unknown[t.index[~known]] = True
    maps["unknown_on_mesh"] = unknown.reshape(size, size)
    return maps


def base_colour_image(maps: dict[str, np.ndarray]) -> np.ndarray:
    """An 8-bit sRGB image (size, size, 3) of the diffuse albedo, magenta where unknown."""
    image = srgb8(maps["diffuse"])
    image[maps["unknown_on_mesh"]] = np.round(np.array(UNKNOWN_RGB) * 255).astype(np.uint8)
    return image


def textured_mesh(mesh: trimesh.Trimesh, atlas: Atlas, image: np.ndarray,
                  extras: dict | None = None) -> trimesh.Trimesh:
    """The mesh split along the atlas seams, with UVs and the base-colour texture (H, W, 3)
    uint8; ``extras`` (JSON) goes into the glTF mesh's ``extras``."""
    from PIL import Image
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    material = PBRMaterial(name="lumirig", baseColorTexture=Image.fromarray(image),
                           metallicFactor=0.0, roughnessFactor=0.5)
    return trimesh.Trimesh(np.asarray(mesh.vertices)[atlas.vmapping], atlas.faces,
                           visual=TextureVisuals(uv=atlas.uv, material=material),
                           process=False, metadata=dict(extras or {}))
